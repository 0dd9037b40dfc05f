"""``cevkf replay`` as a user drives it: streamed estimates, the report, the output rules.

No assertion here is about time: the report's figures are printed, and
checked only for being there; throughput is measured by tools/bench_replay.py.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tests.helpers import cevkf_command, run_cevkf
from tests.white_shot import white_sample_shot

WARN_ENV = {"PYTHONWARNINGS": "error::RuntimeWarning", "CEVKF_NO_PROGRESS": "1"}
ENV = {**os.environ, **WARN_ENV}


_run = partial(run_cevkf, env=WARN_ENV, timeout=900.0)  # against a hang only


@pytest.fixture(scope="module")
def replayed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    d = tmp_path_factory.mktemp("replay")
    res = _run(
        "replay",
        white_sample_shot(),
        "--asap",
        "--rate",
        "0",
        "-o",
        str(d / "est.csv"),
        "--report",
        str(d / "report.json"),
    )
    assert res.returncode == 0, res.stderr
    return d, res.stderr


def test_the_stream_has_every_frame_and_its_calibration(replayed) -> None:  # type: ignore[no-untyped-def]
    d, stderr = replayed
    est = pd.read_csv(d / "est.csv")
    assert len(est) == 1150  # every frame of the sample shot (--rate 0)
    for col in (
        "t_s",
        "frame",
        "mach",
        "mach_sigma",
        "alpha_deg",
        "alpha_sigma_deg",
        "beta_deg",
        "beta_sigma_deg",
        "taps_used",
        "frame_step",
        "latency_ms",
        "scale_P0",
        "scale_P0_sigma",
        "bias_P8_pa",
        "bias_P8_sigma_pa",
    ):
        assert col in est.columns, col
    assert np.all(np.diff(est["t_s"]) > 0) and est["frame"].is_unique
    assert (est["mach_sigma"] > 0).all() and (est["alpha_sigma_deg"] > 0).all()
    assert est["age_ms"].isna().all()  # as fast as possible: no clock to age against
    rep = json.loads((d / "report.json").read_text())
    assert rep["pressure_samples"] == 10350 and rep["samples_skipped"] == 0
    assert rep["epochs_processed"] == 1150 and rep["rows_written"] == 1150
    assert "samples/s" in stderr and "x real time" in stderr and "latency" in stderr


@pytest.mark.slow
def test_the_causal_estimates_agree_with_the_offline_filter(replayed, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """Only the causal choices differ (IMU noise from the first samples, radar extrapolated):
    the two estimates agree within their sigmas combined. (Against the offline sigma alone
    the bound was looser than it reads: that Mach sigma carried the nose level's full a
    priori, 0.012 median on this shot against an error of 0.003; now 0.0048, the live
    filter's 0.0046, so the combined bound is 0.0067, tighter than the old 0.012.)"""
    d, _ = replayed
    assert _run("smooth", white_sample_shot(), "-o", str(tmp_path / "sm"), "-q").returncode == 0
    filt = pd.read_csv(tmp_path / "sm" / "filtered.csv")
    est = pd.read_csv(d / "est.csv")
    m = filt.merge(est, on="frame", suffixes=("_f", "_r"))
    assert len(m) == 1150
    for q, s in (
        ("mach", "mach_sigma"),
        ("alpha_deg", "alpha_sigma_deg"),
        ("beta_deg", "beta_sigma_deg"),
    ):
        z = np.abs(m[f"{q}_r"] - m[f"{q}_f"]) / np.hypot(m[f"{s}_f"], m[f"{s}_r"])
        assert z.max() < 1.0, (q, z.max())


@pytest.mark.slow
def test_the_in_flight_model_calibration_makes_the_sigmas_honest(replayed, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """The sample shot's pressures are FADS epsilon-Newtonian, the table plain Newtonian:
    estimating epsilon in flight (the default) brings the errors against truth to their sigma;
    taking the table as exact (``--no-model-cal``) leaves them several sigma off."""
    d, stderr = replayed
    assert "pressure model estimated in flight" in stderr
    rep = json.loads((d / "report.json").read_text())
    assert rep["model_error"]["parameters"][0] == "fads_epsilon_0"
    off = tmp_path / "off.csv"
    rep_off = str(tmp_path / "off.json")
    args = ["--asap", "--rate", "0", "-o", str(off), "--no-model-cal", "--report", rep_off]
    res_off = _run("replay", white_sample_shot(), *args)
    assert res_off.returncode == 0
    assert json.loads((tmp_path / "off.json").read_text())["model_error"] is None
    truth = pd.read_csv(Path(white_sample_shot()) / "truth.csv")
    z_rms = {}
    for name, path in (("cal", d / "est.csv"), ("off", off)):
        est = pd.read_csv(path)
        est = est[est["t_s"] > est["t_s"].iloc[0] + 0.05]  # past the start's transient
        for q, s in (("mach", "mach_sigma"), ("alpha_deg", "alpha_sigma_deg"),
                     ("beta_deg", "beta_sigma_deg")):  # fmt: skip
            err = est[q] - np.interp(est["t_s"], truth["t_s"], truth[q])
            z_rms[name, q] = float(np.sqrt(np.mean((err / est[s]) ** 2)))
    for q in ("mach", "alpha_deg", "beta_deg"):
        assert z_rms["cal", q] < 1.5, z_rms
        assert z_rms["cal", q] < z_rms["off", q], z_rms
    # The report scores every line against the truth, as computed here from the lines
    # written, and the user is told when too few are within 3 sigma (issue 19.7).
    for path, report, stderr_run in ((d / "est.csv", d / "report.json", stderr),
                                     (off, tmp_path / "off.json", res_off.stderr)):  # fmt: skip
        est = pd.read_csv(path)
        est = est[(est.t_s >= truth.t_s.iloc[0]) & (est.t_s <= truth.t_s.iloc[-1])]
        tr = json.loads(report.read_text())["truth"]
        assert tr["instants"] == len(est)
        low = []
        for q, s, key in (("mach", "mach_sigma", "mach"), ("alpha_deg", "alpha_sigma_deg", "alpha"),
                          ("beta_deg", "beta_sigma_deg", "beta")):  # fmt: skip
            err = est[q] - np.interp(est["t_s"], truth["t_s"], truth[q])
            share = float(np.mean(np.abs(err) <= 3.0 * est[s]))
            assert tr["within_3sigma"][key] == pytest.approx(share, abs=1e-12)
            if share < 0.9:
                low.append(key)
        assert ("within 3 sigma only for" in stderr_run) == bool(low), (low, stderr_run)
        # And against the radar: the mean over the fixes inside the lines' span of the line
        # Mach (interpolated) minus radar speed over the standard atmosphere's sound speed.
        radar = pd.read_csv(Path(white_sample_shot()) / "radar.csv")
        ag = json.loads(report.read_text())["radar_mach"]
        est = pd.read_csv(path)
        inside = radar[(radar.t_s >= est.t_s.min()) & (radar.t_s <= est.t_s.max())]
        speed = np.linalg.norm(inside[["vx_m_s", "vy_m_s", "vz_m_s"]].to_numpy(), axis=1)
        alt = json.loads((Path(white_sample_shot()) / "shot.json").read_text())["launch"]
        a = np.sqrt(
            1.4
            * 287.05287
            * (288.15 - 0.0065 * (alt.get("altitude_m", 0.0) + inside["y_m"].to_numpy()))
        )
        diff = np.interp(inside.t_s, est.t_s, est.mach) - speed / a
        assert ag["fixes"] == len(inside) >= 3
        assert ag["mean_difference"] == pytest.approx(float(np.mean(diff)), abs=1e-5)
        assert ("Mach differs from the radar's" in stderr_run) == (abs(ag["z"]) > ag["z_limit"])


@pytest.mark.slow
def test_json_lines_by_default_and_decimated(tmp_path: Path) -> None:
    # The UKF through the command line; without the shape terms, whose twelve states
    # cost it 24 more sigma points an epoch (test_realtime runs it with them).
    res = _run(
        "replay", white_sample_shot(), "--asap", "--rate", "100", "--filter", "ukf",
        "--model-shapes", "0", "-o", "-",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    rows = [json.loads(line) for line in res.stdout.splitlines()]
    assert 45 <= len(rows) <= 51  # 0.5 s at 100 per second
    assert all(r["frame_step"] == 1 for r in rows)
    bins = np.floor(np.array([r["t_s"] for r in rows]) * 100)
    assert np.all(np.diff(bins) >= 1)
    out = tmp_path / "e.ndjson"
    assert (
        _run(
            "replay", white_sample_shot(), "--asap", "-o", str(out), "--frame-step", "4"
        ).returncode
        == 0
    )
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert all(r["frame"] % 4 == 0 and r["frame_step"] == 4 for r in rows)


@pytest.mark.slow
def test_a_paced_replay_reports_whether_it_kept_up(tmp_path: Path) -> None:
    res = _run("replay", white_sample_shot(), "--speed", "4", "-o", str(tmp_path / "e.csv"))
    assert res.returncode == 0, res.stderr
    assert "kept up" in res.stderr or "did NOT keep up" in res.stderr
    assert "age (sample time -> estimate)" in res.stderr
    est = pd.read_csv(tmp_path / "e.csv")
    assert est["age_ms"].notna().all() and (est["age_ms"] > 0).all()


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["-o", "{shot}/e.csv"], 3, "inside"),
        (["-o", "{tmp}/e.txt"], 2, "--format"),
        (["--send", "udp://127.0.0.1:9", "--asap"], 2, "needs a pace"),
        (["--send", "tcp://127.0.0.1:9"], 2, "udp://HOST:PORT"),
        (["--send", "udp://127.0.0.1:9", "-o", "{tmp}/x.csv"], 2, "does not estimate"),
        (["--send", "udp://127.0.0.1:9", "--loss", "0.7", "--duplicate", "0.6"], 2, "add up"),
        (["--send", "udp://127.0.0.1:9", "--packet-bytes", "100"], 2, "needs datagrams"),
        (["--loss", "1.5"], 2, "must lie in"),
        (["--speed", "0"], 2, "positive"),
        (["--speed", "2", "--asap"], 2, "not allowed"),
        (["--rate", "-1"], 2, ">= 0"),
        (["--frame-step", "0"], 2, ">= 1"),
    ],
)
def test_bad_arguments(args: list[str], code: int, message: str, tmp_path: Path) -> None:
    argv = [a.format(shot=white_sample_shot(), tmp=tmp_path) for a in args]
    res = _run("replay", white_sample_shot(), *argv)
    assert res.returncode == code, res.stderr
    assert message in res.stderr


@pytest.mark.slow
def test_outputs_are_never_clobbered(tmp_path: Path) -> None:
    out = tmp_path / "e.jsonl"
    out.write_text("precious\n")
    res = _run("replay", white_sample_shot(), "--asap", "-o", str(out))
    assert res.returncode == 3 and "exists" in res.stderr
    assert out.read_text() == "precious\n"
    res = _run("replay", white_sample_shot(), "--asap", "-o", str(out), "--force")
    assert res.returncode == 0 and out.read_text() != "precious\n"


def test_a_bad_shot_is_bad_input(tmp_path: Path) -> None:
    res = _run("replay", str(tmp_path / "nothing"), "--asap")
    assert res.returncode == 3 and "shot directory not found" in res.stderr


@pytest.mark.slow
def test_an_interrupted_replay_keeps_complete_lines_and_reports(tmp_path: Path) -> None:
    out = tmp_path / "e.jsonl"
    proc = subprocess.Popen(
        cevkf_command(
            "replay",
            white_sample_shot(),
            "--speed",
            "0.25",
            "-o",
            str(out),
        ),
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        deadline = time.monotonic() + 900  # against a hang; a cold cache compiles first
        while time.monotonic() < deadline and (not out.exists() or out.stat().st_size < 2000):
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "samples/s" in err
    lines = out.read_text().splitlines()
    assert 0 < len(lines) < 100
    for line in lines:
        json.loads(line)  # every line written is whole


def test_the_sigmas_say_they_are_a_lower_bound(replayed) -> None:  # type: ignore[no-untyped-def]
    """Every line, the report and the command line say the live sigmas are a lower bound,
    and why: the white shot has no static error, so only the single pass's linearisation."""
    d, stderr = replayed
    est = pd.read_csv(d / "est.csv")
    assert (est["sigma_lower_bound"] == 1).all()
    reasons = json.loads((d / "report.json").read_text())["sigma_lower_bound"]
    assert len(reasons) == 1 and "linearisation" in reasons[0]
    assert "the sigmas are a lower bound" in stderr


def test_a_dead_gyro_does_not_stall_the_replay(tmp_path: Path) -> None:
    """The z gyro of the white sample shot sends only values beyond its physical limit
    (bad data) from t = 0.4 s on: declared dead 50 ms later, held, and the estimates go on
    to the end of the record as they came (not all at the end): every line after says so,
    the report lists it with its time and the command warns."""
    import shutil

    shot = tmp_path / "shot"
    shutil.copytree(white_sample_shot(), shot)
    tel = pd.read_csv(shot / "telemetry.csv")
    late = tel["t_gz_s"] > 0.4
    tel.loc[late, "gz_deg_s"] = 1e9
    tel.to_csv(shot / "telemetry.csv", index=False, float_format="%.17g")
    out, report = tmp_path / "est.csv", tmp_path / "report.json"
    res = _run("replay", str(shot), "--speed", "1", "--rate", "0", "-o", str(out),
               "--report", str(report))  # fmt: skip
    assert res.returncode == 0, res.stderr
    rep = json.loads(report.read_text())
    (dead,) = rep["imu_inputs_dead"]
    assert dead["input"] == "gz" and 0.44 < dead["from_t_s"] < 0.46 and dead["to_t_s"] is None
    assert "gz silent from" in res.stderr
    est = pd.read_csv(out)
    assert est["t_s"].max() > float(tel["t_P0_s"].iloc[-1]) - 0.01
    assert ((est["imu_inputs_dead"] == 1) == (est["t_s"] >= dead["from_t_s"])).all()
    # Paced at real time, the estimates after the death came as the data did: the
    # latency of the epochs after it is that of the ones before, not the record's rest.
    after = est["t_s"] > dead["from_t_s"] + 0.01
    assert est.loc[after, "latency_ms"].median() < 100.0
    # From the death on the filter is pressure-only (restarted from the taps), and honest:
    # held, the dead rate made it wrong by degrees with sigmas of tenths (NEES 1e3).
    (change,) = rep["process_model_changes"]
    assert change["to"] == "ncr" and change["t_s"] == dead["from_t_s"]
    assert "goes on pressure-only" in res.stderr
    truth = pd.read_csv(shot / "truth.csv")
    for q, s in (("mach", "mach_sigma"), ("alpha_deg", "alpha_sigma_deg"),
                 ("beta_deg", "beta_sigma_deg")):  # fmt: skip
        err = est[q] - np.interp(est["t_s"], truth["t_s"], truth[q])
        within = (np.abs(err) <= 3 * est[s])[after]
        assert within.mean() >= 0.9, (q, within.mean())
