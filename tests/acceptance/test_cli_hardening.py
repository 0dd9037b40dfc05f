"""Issue 7 through the command line: exit codes, no clobbering, bad input explained.

Every test drives ``cevkf`` as a user does (a subprocess) and checks the exit
code, that the message names the file/field/tap, and that nothing was left
behind or lost.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cevkf.resources import data_path
from tests.helpers import cevkf_command, run_cevkf

SAMPLE = data_path("sample_shot")


def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {
        str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in sorted(root.rglob("*"))
    }


def _shot_copy(tmp_path: Path, name: str = "shot") -> Path:
    d = tmp_path / name
    shutil.copytree(SAMPLE, d)
    return d


def _meta(shot: Path, fn) -> None:  # type: ignore[no-untyped-def]
    doc = json.loads((shot / "shot.json").read_text())
    fn(doc)
    (shot / "shot.json").write_text(json.dumps(doc))


# --- item 8: usage errors are exit 2, before any work ------------------------------------------


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["batch", SAMPLE, "-o", "x", "--max-iter", "0"], "--max-iter: must be >= 1"),
        (["batch", SAMPLE, "-o", "x", "--tol", "0"], "--tol: must be positive"),
        (["batch", SAMPLE, "-o", "x", "--outlier-sigma", "-3"], "--outlier-sigma"),
        (["batch", SAMPLE], "-o/--output"),
        (["pressure", "--mach", "nan"], "--mach: expected a finite number"),
        (["pressure", "--mach", "2", "--alpha-deg", "200"], "--alpha-deg"),
        (["layout-study", "--sweep-cone-deg", "8:24"], "--sweep-cone-deg"),
        (["layout-study", "--sweep-cone-deg", "8:30:2"], "--sweep-cone-deg"),
        (["simulate", "--duration", "0.01"], "-o/--output is required"),
        (["simulate", "-o", "x", "--duration", "-1"], "--duration: must be positive"),
        (["anchor", "points.csv"], "-o/--output"),
        (["show", SAMPLE, "-o", "fig.txt"], "must end in .png"),
    ],
    ids=lambda v: " ".join(map(str, v)) if isinstance(v, list) else "",
)
def test_usage_errors_exit_2_before_any_work(
    tmp_path: Path, args: list[object], expect: str
) -> None:
    t0 = time.perf_counter()
    out = run_cevkf(*args, cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    assert expect in out.stderr
    assert "Traceback" not in out.stderr and out.stdout == ""
    assert list(tmp_path.iterdir()) == []
    assert time.perf_counter() - t0 < 10.0


# --- item 6: no clobbering, never into the shot, replaced only as a whole -----------------------


@pytest.mark.slow
def test_least_squares_that_cannot_converge_is_exit_4_not_an_internal_error(
    tmp_path: Path,
) -> None:
    # Scale and bias not separable without a prior on this short shot: the solve stops
    # unconverged, and the static error's consider responses on it (a singular normal
    # matrix) once ended in "internal error: LinAlgError" instead of saying so.
    shot = tmp_path / "short"
    r = run_cevkf("simulate", "-o", shot, "--duration", "0.15", "--rate", "2300", "--seed", "0",
                  "--pressure-truth", "fads", "-q")  # fmt: skip
    assert r.returncode == 0, r.stderr
    r = run_cevkf("batch", shot, "-o", tmp_path / "out", "--method", "ls")
    assert r.returncode == 4, r.stderr
    assert "did not converge" in r.stderr and "internal error" not in r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_batch_refuses_clobbering_and_replaces_only_as_a_whole(tmp_path: Path) -> None:
    shot = _shot_copy(tmp_path)
    shot_before = _snapshot(shot)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "notes.txt").write_text("mine")
    r = run_cevkf("batch", shot, "-o", out_dir)
    assert r.returncode == 3 and str(out_dir) in r.stderr and "--force" in r.stderr
    r = run_cevkf("batch", shot, "-o", out_dir, "--force")
    assert r.returncode == 3 and "not a batch result set" in r.stderr
    assert (out_dir / "notes.txt").read_text() == "mine"
    shutil.rmtree(out_dir)
    r = run_cevkf("batch", shot, "-o", out_dir)
    assert r.returncode == 0, r.stderr
    first = _snapshot(out_dir)
    summary = (out_dir / "summary.json").read_text()
    # A run that does not converge (exit 4) leaves the earlier set exactly as it was.
    r = run_cevkf("batch", shot, "-o", out_dir, "--force", "--max-iter", "1")
    assert r.returncode == 4, r.stderr
    assert "nothing was written" in r.stderr
    assert _snapshot(out_dir) == first and (out_dir / "summary.json").read_text() == summary
    # A successful --force run replaces the whole set.
    r = run_cevkf("batch", shot, "-o", out_dir, "--force", "--method", "ls", "--no-scale-bias")
    assert r.returncode == 0, r.stderr
    assert json.loads((out_dir / "summary.json").read_text())["method"] == "ls"
    # Never into the shot, nor over it.
    for target in (shot / "results", shot):
        r = run_cevkf("batch", shot, "-o", target, "--force")
        assert r.returncode == 3 and str(shot) in r.stderr
    assert _snapshot(shot) == shot_before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "shot"]  # no staging left


@pytest.mark.slow
def test_interrupted_batch_keeps_earlier_results(tmp_path: Path) -> None:
    # A full-rate 2-s shot takes about 3 s to read and solve (1 s for the imports and
    # reading alone): terminated after 1.2 s, it is mid-run on any machine this fast or slower.
    shot = tmp_path / "long"
    r = run_cevkf("simulate", "-o", shot, "--duration", "2.0", "-q")
    assert r.returncode == 0, r.stderr
    out_dir = tmp_path / "out"
    assert run_cevkf("batch", SAMPLE, "-o", out_dir).returncode == 0
    before = _snapshot(out_dir)
    proc = subprocess.Popen(
        cevkf_command("batch", shot, "-o", out_dir, "--force"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(1.2)
    proc.terminate()
    _, err = proc.communicate(timeout=60)
    # SIGTERM unwinds like an interrupt (exit 143); during start-up it simply kills (-15).
    assert proc.returncode in (143, -15), err
    assert _snapshot(out_dir) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long", "out"]


# --- issue 20: a run killed with SIGKILL leaves staging the next run removes ------------------


def _staged(parent: Path, name: str) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(f".{name}."))


@pytest.mark.slow
def test_run_killed_with_sigkill_leaves_staging_the_next_run_removes(tmp_path: Path) -> None:
    shot = tmp_path / "shot"
    r = run_cevkf("simulate", "-o", shot, "--seed", "5", "--duration", "0.12", "--rate", "1500",
                  "-q")  # fmt: skip
    assert r.returncode == 0, r.stderr
    out_dir = tmp_path / "runs" / "run"
    proc = subprocess.Popen(cevkf_command("run", shot, "-o", out_dir, "-q"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        # Wait for the staging (batch and smoother done, their results being written).
        t_end = time.monotonic() + 300
        while proc.poll() is None and time.monotonic() < t_end:
            if out_dir.parent.is_dir() and any(out_dir.parent.glob(".run.*.tmp")):
                break
            time.sleep(0.005)
        assert proc.poll() is None, "the run ended before it could be killed mid-write"
    finally:
        proc.kill()  # SIGKILL: nothing runs in the process any more
        proc.wait(timeout=60)
    assert proc.returncode == -9
    left = _staged(out_dir.parent, "run")
    assert not out_dir.exists() and any(n.endswith(".tmp") for n in left), left
    assert any(n.endswith(".lock") for n in left), left
    r = run_cevkf("run", shot, "-o", out_dir, "-q")
    assert r.returncode == 0, r.stderr
    assert _staged(out_dir.parent, "run") == []  # the dead run's staging is gone
    for f in ("run.json", "report.html", "batch/summary.json", "smooth/summary.json"):
        assert (out_dir / f).is_file(), f


# --- issue 20: a full disk names what was being written, and the old results stay -----------

# pyarrow's CSV writer (every table of a result set) pointed at /dev/full: the kernel's own
# ENOSPC, as pyarrow reports it (an OSError naming no file).
_FULL_DISK = (
    "import sys\n"
    "import pyarrow.csv as pacsv\n"
    "real = pacsv.write_csv\n"
    "pacsv.write_csv = lambda table, path, **kw: real(table, '/dev/full', **kw)\n"
    "from cevkf.cli import main\n"
    "sys.exit(main(sys.argv[1:]))\n"
)


@pytest.mark.slow
@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full")
def test_a_full_disk_is_exit_3_naming_the_output(tmp_path: Path) -> None:
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "summary.json").write_text('{"previous": true}')
    (out_dir / "estimates.csv").write_text("t_s\n0\n")
    before = _snapshot(out_dir)
    res = subprocess.run([sys.executable, "-c", _FULL_DISK, "batch", str(SAMPLE), "-o",
                          str(out_dir), "--force", "-q"], capture_output=True, text=True,
                         timeout=600)  # fmt: skip
    assert res.returncode == 3, res.stderr
    assert (
        f"cevkf batch: error: {out_dir}: cannot write estimates.csv (No space left on device)"
        in res.stderr
    ), res.stderr
    assert "internal error" not in res.stderr and "Traceback" not in res.stderr
    assert _snapshot(out_dir) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging, no lock left


# --- item 7: show never writes into the shot ----------------------------------------------------


@pytest.mark.slow
def test_show_writes_its_figure_outside_the_shot(tmp_path: Path) -> None:
    shot = _shot_copy(tmp_path)
    before = _snapshot(shot)
    work = tmp_path / "work"
    work.mkdir()
    r = run_cevkf("show", shot, cwd=work)
    assert r.returncode == 0, r.stderr
    assert (work / "shot-overview.png").stat().st_size > 10000
    assert _snapshot(shot) == before
    r = run_cevkf("show", shot, cwd=work)  # the default figure exists now
    assert r.returncode == 3 and "--force" in r.stderr and r.stdout == ""
    assert run_cevkf("show", shot, "--force", cwd=work).returncode == 0
    r = run_cevkf("show", shot, "-o", shot / "fig.png")
    assert r.returncode == 3 and "inside the input" in r.stderr
    r = run_cevkf("show", shot, cwd=shot)  # the default would land inside the shot
    assert r.returncode == 3
    assert run_cevkf("show", shot, "--no-figure", cwd=shot).returncode == 0
    assert _snapshot(shot) == before


# --- item 8: OS errors and bad input are exit 3 with the path ----------------------------------


@pytest.mark.slow
def test_unwritable_outputs_exit_3_naming_the_path(tmp_path: Path) -> None:
    afile = tmp_path / "afile"
    afile.write_text("x")
    adir = tmp_path / "adir"
    adir.mkdir()
    wt = tmp_path / "wt.csv"
    wt.write_text(
        "mach,cone_deg,alpha_t_deg,clock_deg,cp\n"
        + "".join(f"1.5,12,{a},{c},1.5\n" for a in (0, 10, 20, 30) for c in (0, 90, 180))
    )
    cases = [
        (["batch", SAMPLE, "-o", afile], afile, "not a directory"),
        (["batch", SAMPLE, "-o", "/sys/cevkf-out"], "/sys/cevkf-out", "cannot write"),
        (["anchor", wt, "-o", adir], adir, "is a directory"),
        (["anchor", wt, "-o", afile], afile, "file exists"),
        (["show", SAMPLE, "-o", adir], adir, "is a directory"),
        (["simulate", "-o", "/sys/cevkf-sim", "--duration", "0.01"], "/sys/cevkf-sim", "write"),
    ]
    for args, path, expect in cases:
        r = run_cevkf(*args, cwd=tmp_path)
        assert r.returncode == 3, (args, r.stderr)
        assert str(path) in r.stderr and expect in r.stderr, r.stderr
        assert "internal error" not in r.stderr and "Traceback" not in r.stderr
    assert afile.read_text() == "x" and list(adir.iterdir()) == []


@pytest.mark.slow
def test_altitude_outside_the_atmosphere_and_a_flight_that_ends_early(tmp_path: Path) -> None:
    cfg = tmp_path / "alt.toml"
    cfg.write_text("[launch]\naltitude_m = 90000\n")
    r = run_cevkf("simulate", "-o", tmp_path / "s", "--config", cfg, "--duration", "0.01")
    assert r.returncode == 3 and "launch.altitude_m" in r.stderr
    shot = _shot_copy(tmp_path)
    _meta(shot, lambda d: d["launch"].update(altitude_m=90000))
    r = run_cevkf("batch", shot, "-o", tmp_path / "o")
    assert r.returncode == 3 and "launch.altitude_m" in r.stderr and "atmosphere" in r.stderr
    t0 = time.perf_counter()
    r = run_cevkf("simulate", "-o", tmp_path / "long", "--duration", "100", "--rate", "100")
    assert r.returncode == 3 and "telemetry.duration_s" in r.stderr and "ground" in r.stderr
    assert time.perf_counter() - t0 < 10.0  # refused before integrating a 100 s flight
    assert sorted(p.name for p in tmp_path.iterdir()) == ["alt.toml", "shot"]


# --- item 9: check before working -------------------------------------------------------------


@pytest.mark.slow
def test_arguments_are_checked_before_anything_is_printed_or_flown(tmp_path: Path) -> None:
    existing = _shot_copy(tmp_path, "existing")
    t0 = time.perf_counter()
    r = run_cevkf("simulate", "-o", existing, "--duration", "0.2")
    assert r.returncode == 3 and "not empty" in r.stderr
    assert time.perf_counter() - t0 < 5.0
    r = run_cevkf("layout-study", "--sweep-layout", "5tap", "--sweep-ring", "2")
    assert r.returncode == 3 and "no ring 2" in r.stderr and r.stdout == ""
    r = run_cevkf("layout-study", "--layout", tmp_path / "nolayout.csv")
    assert r.returncode == 3 and "nolayout.csv" in r.stderr and r.stdout == ""
    fig = tmp_path / "fig.png"
    fig.write_bytes(b"old")
    r = run_cevkf("layout-study", "--figure", fig)
    assert r.returncode == 3 and "file exists" in r.stderr and r.stdout == ""
    r = run_cevkf("show", existing, "-o", fig)
    assert r.returncode == 3 and r.stdout == ""
    anchored = tmp_path / "anchored.csv"
    anchored.write_text("old")
    r = run_cevkf("anchor", tmp_path / "points.csv", "-o", anchored)
    assert r.returncode == 3 and "file exists" in r.stderr and r.stdout == ""
    assert fig.read_bytes() == b"old" and anchored.read_text() == "old"


# --- item 10: impossible values refused, taps named, plain numbers, no numpy warnings -------------


@pytest.mark.slow
def test_impossible_values_are_refused(tmp_path: Path) -> None:
    # The seven-term series far outside its fit range goes below vacuum at the nose.
    r = run_cevkf("pressure", "--mach", "2", "--alpha-deg", "90", "--p-inf-pa", "1e5",
                  "--database", "series")  # fmt: skip
    assert r.returncode == 3 and r.stdout == ""
    assert "non-positive absolute pressure" in r.stderr and "P0" in r.stderr
    r = run_cevkf("pressure", "--mach", "2", "--alpha-deg", "90", "--model", "newtonian")
    assert r.returncode == 0
    assert pd.read_csv(__import__("io").StringIO(r.stdout)).p_pa.min() > 0
    hot = tmp_path / "hot.toml"
    hot.write_text("[atmosphere]\ndelta_t_k = 500\n")
    r = run_cevkf("simulate", "-o", tmp_path / "s", "--config", hot, "--duration", "0.01")
    assert r.returncode == 3 and "atmosphere.delta_t_k" in r.stderr and "hot.toml" in r.stderr
    for field, value in (("atmosphere", {"delta_t_k": 500}), ("vehicle", {"mass_kg": "1.3 kg"})):
        shot = tmp_path / f"shot-{field}"
        shutil.copytree(SAMPLE, shot)
        _meta(shot, lambda d, f=field, v=value: d[f].update(v))
        r = run_cevkf("show", shot, "--no-figure")
        key = next(iter(value))
        assert r.returncode == 3 and f"{field}.{key}" in r.stderr and "shot.json" in r.stderr


def test_messages_print_plain_numbers(tmp_path: Path) -> None:
    shot = _shot_copy(tmp_path)
    df = pd.read_csv(shot / "telemetry.csv")
    df.loc[[5, 6], "t_P3_s"] = df.loc[[6, 5], "t_P3_s"].to_numpy()
    df.to_csv(shot / "telemetry.csv", index=False, float_format="%.17g")
    r = run_cevkf("show", shot, "--no-figure")
    assert r.returncode == 3 and "row 7" in r.stderr and "t_P3_s" in r.stderr
    assert "np.float64" not in r.stderr and "np.int64" not in r.stderr


def test_dead_tap_is_named_and_no_numpy_warning_leaks(tmp_path: Path) -> None:
    shot = _shot_copy(tmp_path)
    df = pd.read_csv(shot / "telemetry.csv")
    df["P3_pa"] = 0.0  # at the low rail throughout
    df.to_csv(shot / "telemetry.csv", index=False, float_format="%.17g")
    r = run_cevkf(
        "batch", shot, "-o", tmp_path / "o", env={"PYTHONWARNINGS": "error::RuntimeWarning"}
    )
    assert r.returncode == 0, r.stderr
    assert "tap P3 has no usable sample" in r.stderr and "channel P3" in r.stderr
    assert "Warning" not in r.stderr.replace("warning:", "") and "All-NaN" not in r.stderr
    taps = pd.read_csv(tmp_path / "o" / "taps.csv").set_index("tap")
    assert not taps.loc["P3", "estimated"] and taps.loc["P3", "samples_used"] == 0
    assert taps.loc["P3", "scale_sigma"] > 0  # the prior's, not a false zero


# --- items 4, 5: truncated tables, out-of-range samples, implausible levels ----------------------


@pytest.mark.slow
def test_truncated_table_is_an_error_or_a_warning(tmp_path: Path) -> None:
    cut = _shot_copy(tmp_path, "cut")
    raw = (cut / "telemetry.csv").read_bytes()
    (cut / "telemetry.csv").write_bytes(raw[: len(raw) // 2 + 7])
    for cmd in (["show", cut, "--no-figure"], ["batch", cut, "-o", tmp_path / "o1"]):
        r = run_cevkf(*cmd)
        assert r.returncode == 3, r.stderr
        assert "telemetry.csv" in r.stderr and "row " in r.stderr and "truncated" in r.stderr
    # Cut at a line end the file is valid CSV, but shot.json says the record is twice as long.
    half = _shot_copy(tmp_path, "half")
    lines = (half / "telemetry.csv").read_text().splitlines(keepends=True)
    (half / "telemetry.csv").write_text("".join(lines[: len(lines) // 2]))
    r = run_cevkf("show", half, "--no-figure")
    assert r.returncode == 0 and "table 'telemetry' ends at" in r.stderr and "50 %" in r.stderr
    r = run_cevkf("batch", half, "-o", tmp_path / "o2")
    assert r.returncode == 0, r.stderr
    assert "table 'telemetry' ends at" in r.stderr
    summary = json.loads((tmp_path / "o2" / "summary.json").read_text())
    assert any("table 'telemetry' ends at" in w for w in summary["warnings"])


def test_out_of_range_samples_are_bad_data_not_saturation(tmp_path: Path) -> None:
    shot = _shot_copy(tmp_path)
    df = pd.read_csv(shot / "telemetry.csv")
    df.loc[100, "P3_pa"] = 1e300
    df.loc[[200, 201], "P5_pa"] = -5e6
    df.to_csv(shot / "telemetry.csv", index=False, float_format="%.17g")
    r = run_cevkf("show", shot, "--no-figure")
    assert r.returncode == 0, r.stderr
    assert "channel P3: 1 sample beyond" in r.stderr and "channel P5: 2 samples beyond" in r.stderr
    table = r.stdout.splitlines()
    header = next(line for line in table if line.split()[:1] == ["channel"]).split()
    row = next(line for line in table if line.split()[:1] == ["P5"]).split()
    assert row[header.index("out_of_range")] == "2" and row[header.index("saturated")] == "0"
    r = run_cevkf("batch", shot, "-o", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert any("channel P5: 2 samples beyond" in w for w in summary["warnings"])
    res = pd.read_csv(tmp_path / "o" / "residuals.csv")
    assert np.isnan(res.P5_residual_pa[200]) and np.isnan(res.P3_residual_pa[100])


def test_a_table_in_kpa_labelled_pa_is_called_implausible(tmp_path: Path) -> None:
    shot = _shot_copy(tmp_path)
    df = pd.read_csv(shot / "telemetry.csv")
    for c in [c for c in df.columns if c.endswith("_pa") and not c.startswith("t_")]:
        df[c] = df[c] / 1000.0
    df.to_csv(shot / "telemetry.csv", index=False, float_format="%.17g")
    r = run_cevkf("show", shot, "--no-figure")
    assert r.returncode == 0
    assert "channel P0: median level" in r.stderr and "implausible for unit Pa" in r.stderr
    assert "kPa" in r.stderr


# --- items 1, 3: honest priors ----------------------------------------------------------------


@pytest.mark.slow
def test_nose_mach_prior_is_refused_and_no_prior_is_honest(tmp_path: Path) -> None:
    prior = tmp_path / "nose.json"
    prior.write_text('{"mach_source": "nose"}')
    r = run_cevkf("batch", SAMPLE, "-o", tmp_path / "o", "--prior", prior)
    assert r.returncode == 3 and "mach_source" in r.stderr and "nose.json" in r.stderr
    assert not (tmp_path / "o").exists()
    # Without a Mach prior the nose tap is only the starting point: the result is honest.
    prior.write_text('{"mach_source": "none"}')
    r = run_cevkf("batch", SAMPLE, "-o", tmp_path / "o", "--prior", prior)
    assert r.returncode == 0, r.stderr
    est = pd.read_csv(tmp_path / "o" / "estimates.csv")
    truth = pd.read_csv(SAMPLE / "truth.csv")
    for col, sig in (("mach", "mach_sigma"), ("alpha_deg", "alpha_sigma_deg")):
        err = est[col] - np.interp(est.t_s, truth.t_s, truth[col])
        assert np.mean(np.abs(err) < 3 * est[sig]) > 0.95
        # The errors share the calibration's error (Mach and the common scale trade), so
        # their mean is one draw of that common error: within 3 sigma, not ~0.
        assert abs(err.mean()) < 3 * np.median(est[sig])


def test_no_scale_bias_writes_the_prior_sigma(tmp_path: Path) -> None:
    r = run_cevkf("batch", SAMPLE, "-o", tmp_path / "o", "--no-scale-bias")
    assert r.returncode == 0, r.stderr
    taps = pd.read_csv(tmp_path / "o" / "taps.csv")
    meta = pd.DataFrame(json.loads((SAMPLE / "shot.json").read_text())["layout"]["taps"])
    np.testing.assert_array_equal(taps.scale_sigma, meta.scale_sigma)
    np.testing.assert_array_equal(taps.bias_sigma_pa, meta.bias_sigma_pa)
    np.testing.assert_array_equal(taps.scale, meta.scale_prior)
    assert not taps.estimated.any()
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["scale_bias_estimated"] is False


# --- item 12: which instant a row is -----------------------------------------------------------


def test_estimates_say_which_instant_and_join_truth(tmp_path: Path) -> None:
    from cevkf.pipeline.offline.batch_job import truth_at_estimates

    r = run_cevkf("batch", SAMPLE, "-o", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    est = pd.read_csv(tmp_path / "o" / "estimates.csv")
    truth = pd.read_csv(SAMPLE / "truth.csv")
    meta = json.loads((SAMPLE / "shot.json").read_text())
    tel = meta["telemetry"]
    # Independently: frame k starts at record_start + k / rate; the taps are words
    # slots[tap] of n_words, so their mean sample time is that much later.
    rate, n_words = tel["frame_rate_hz"], tel["n_words"]
    taps = [t["tap"] for t in meta["layout"]["taps"]]
    mean_offset = np.mean([tel["word_slots"][t][0] for t in taps]) / (rate * n_words)
    np.testing.assert_allclose(est.t_s - est.t_frame_s, mean_offset, atol=1e-12)
    np.testing.assert_allclose(est.t_frame_s, tel["record_start_s"] + est.frame / rate, atol=0)
    # Joining on t_frame_s matches truth rows exactly, one for one.
    joined = est.merge(truth, left_on="t_frame_s", right_on="t_s", suffixes=("", "_truth"))
    assert len(joined) == len(est)
    assert (joined.index == est.index).all()
    # The helper interpolates truth to the estimate's own instant instead.
    at = truth_at_estimates(est, truth)
    k = 37
    i = int(np.searchsorted(truth.t_s, est.t_s[k]))
    w = (est.t_s[k] - truth.t_s[i - 1]) / (truth.t_s[i] - truth.t_s[i - 1])
    assert at.mach[k] == pytest.approx((1 - w) * truth.mach[i - 1] + w * truth.mach[i], rel=1e-12)
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert "mean of the taps' sample times" in summary["instant_time"]
