"""``cevkf smooth`` and ``cevkf check`` as a user drives them: simulate, estimate, compare.

A short full-rate shot with table truth (no model error) and white pressure
noise (no static error curve) is simulated once;
the smoother's estimates are compared with the truth, with ``cevkf batch`` on
the same shot (same rows, and better), and the consistency checks must pass
there and fail where the noise model is wrong.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tests.helpers import run_cevkf

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def shot_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # Consistent with the estimators' assumptions: no static error curve, so the taps
    # carry the white noise their layout declares (1379 Pa), and the table's pressures.
    base = tmp_path_factory.mktemp("smooth")
    cfg = base / "white.toml"
    cfg.write_text("[pressure]\nstatic_error = false\n")
    d = base / "shot"
    out = run_cevkf("simulate", "-o", str(d), "--seed", "31", "--duration", "0.15", "--start",
                    "0.1", "--pressure-truth", "table", "--config", str(cfg), "-q")  # fmt: skip
    assert out.returncode == 0, out.stderr
    return d


def test_smooth_writes_the_result_set_and_beats_batch(shot_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "smooth"
    res = run_cevkf("smooth", str(shot_dir), "-o", str(out))
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in out.iterdir()) == [
        "estimates.csv", "filtered.csv", "imu.csv", "model.csv", "nis.csv", "residuals.csv",
        "summary.json", "taps.csv",
    ]  # fmt: skip
    est = pd.read_csv(out / "estimates.csv")
    truth = pd.read_csv(shot_dir / "truth.csv")
    # Same instants as batch, row for row.
    bat = tmp_path / "batch"
    assert run_cevkf("batch", str(shot_dir), "-o", str(bat)).returncode == 0
    best = pd.read_csv(bat / "estimates.csv")
    np.testing.assert_array_equal(est["t_s"], best["t_s"])
    np.testing.assert_array_equal(est["frame"], best["frame"])
    tr = {
        c: np.interp(est["t_s"], truth["t_s"], truth[c]) for c in ("mach", "alpha_deg", "beta_deg")
    }
    tb = {c: np.interp(best["t_s"], truth["t_s"], truth[c]) for c in tr}
    for col, sig in (("alpha_deg", "alpha_sigma_deg"), ("beta_deg", "beta_sigma_deg")):
        e = est[col] - tr[col]
        assert np.mean(np.abs(e) <= 3 * est[sig]) >= 0.95, col
        rms_s = float(np.sqrt(np.mean(e**2)))
        rms_b = float(np.sqrt(np.mean((best[col] - tb[col]) ** 2)))
        assert rms_s < rms_b / 3, (col, rms_s, rms_b)  # IMU-aided: several times better
    summary = json.loads((out / "summary.json").read_text())
    assert summary["process_model"] == "imu" and summary["engine"] == "compiled"
    lo, hi = summary["nis"]["nis_per_dof_95_interval"]
    assert 0.9 * lo <= summary["nis"]["nis_per_dof"] <= 1.1 * hi
    # A white noise of 1379 Pa dithers the 337-Pa steps of the converter: no allowance.
    assert summary["model_error"]["noise_factor"] == 1.0
    taps = pd.read_csv(out / "taps.csv")
    true_taps = pd.read_csv(shot_dir / "truth_taps.csv").set_index("tap").loc[taps["tap"]]
    z = np.concatenate([
        (taps["scale"].to_numpy() - true_taps["scale"].to_numpy()) / taps["scale_sigma"],
        (taps["bias_pa"].to_numpy() - true_taps["bias_pa"].to_numpy()) / taps["bias_sigma_pa"],
    ])  # fmt: skip
    assert np.all(np.abs(z) < 4.5)


def test_smooth_refuses_to_clobber_and_replaces_as_a_whole(shot_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "o"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    res = run_cevkf("smooth", str(shot_dir), "-o", str(out), "--no-imu", "-q")
    assert res.returncode == 3 and "not empty" in res.stderr
    assert (out / "mine.txt").read_text() == "keep"
    inside = shot_dir / "results"
    res = run_cevkf("smooth", str(shot_dir), "-o", str(inside), "-q")
    assert res.returncode == 3 and not inside.exists()
    first = tmp_path / "first"
    assert run_cevkf("smooth", str(shot_dir), "-o", str(first), "--no-imu", "-q").returncode == 0
    before = (first / "estimates.csv").read_text()
    assert not (first / "imu.csv").exists()  # pressure-only: no IMU states
    assert run_cevkf("smooth", str(shot_dir), "-o", str(first), "-q").returncode == 3
    assert (first / "estimates.csv").read_text() == before
    assert run_cevkf("smooth", str(shot_dir), "-o", str(first), "--force", "-q").returncode == 0
    # Replaced as a whole: the IMU-aided set, with its imu.csv, and nothing left over.
    assert json.loads((first / "summary.json").read_text())["process_model"] == "imu"
    assert (first / "imu.csv").exists()
    assert (first / "estimates.csv").read_text() != before
    assert not list(tmp_path.glob(".first.*"))


def test_smooth_needs_an_imu_for_imu(shot_dir: Path, tmp_path: Path) -> None:
    bare = tmp_path / "bare"
    shutil.copytree(shot_dir, bare)
    meta = json.loads((bare / "shot.json").read_text())
    meta["channels"] = [c for c in meta["channels"] if c["kind"] not in ("gyro", "accel")]
    (bare / "shot.json").write_text(json.dumps(meta))
    res = run_cevkf("smooth", str(bare), "-o", str(tmp_path / "x"), "--imu", "-q")
    assert res.returncode == 3 and "gyro" in res.stderr
    res = run_cevkf("smooth", str(bare), "-o", str(tmp_path / "y"), "-q")
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "y" / "summary.json").read_text())["process_model"] == "ncr"


def _no_constant(name: str) -> None:
    raise AssertionError(f"{name} is not a JSON number")


def test_check_passes_on_a_consistent_shot_and_fails_a_wrong_noise_model(
    shot_dir: Path, tmp_path: Path
) -> None:
    res = run_cevkf("check", str(shot_dir), "--epochs", "400", "--json", "-q")
    doc = json.loads(res.stdout, parse_constant=_no_constant)  # strict JSON: no NaN
    # Every check's figures are JSON numbers (null only where a check has no limit).
    for c in doc["checks"]:
        assert type(c["measured"]) in (int, float), c
        assert c["limit"] is None or type(c["limit"]) in (int, float), c
        assert type(c["passed"]) is bool, c
    assert sum(c["limit"] is not None for c in doc["checks"]) >= len(doc["checks"]) - 1
    assert res.returncode == 0, res.stdout + res.stderr
    assert doc["passed"] and len(doc["checks"]) >= 10
    # The same shot with the taps' noise sigma understated threefold: NIS fails, exit 5.
    wrong = tmp_path / "wrong"
    shutil.copytree(shot_dir, wrong)
    meta = json.loads((wrong / "shot.json").read_text())
    for tap in meta["layout"]["taps"]:
        tap["noise_sigma_pa"] /= 3.0
    (wrong / "shot.json").write_text(json.dumps(meta))
    res = run_cevkf("check", str(wrong), "--epochs", "200", "-q")
    assert res.returncode == 5
    failed = [ln for ln in res.stdout.splitlines() if ln.endswith("FAIL")]
    assert any("NIS" in ln for ln in failed), res.stdout


# --- issue 20: --engine filterpy ----------------------------------------------------------------

_NO_FILTERPY = (
    "import sys\n"
    "sys.modules['filterpy'] = None  # as if not installed: importing it fails\n"
    "from cevkf.cli import main\n"
    "sys.exit(main(sys.argv[1:]))\n"
)


def test_filterpy_engine_without_filterpy_is_a_usage_error(shot_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "x"
    argv = ["smooth", str(shot_dir), "-o", str(out), "--engine", "filterpy", "-q"]
    res = subprocess.run([sys.executable, "-c", _NO_FILTERPY, *argv], capture_output=True,
                         text=True, timeout=120)  # fmt: skip
    assert res.returncode == 2, res.stderr
    assert "pip install filterpy==2.0.0" in res.stderr and "--engine filterpy" in res.stderr
    assert "internal error" not in res.stderr and "Traceback" not in res.stderr
    assert list(tmp_path.iterdir()) == []
    # The default engine does not need it.
    res = subprocess.run([sys.executable, "-c", _NO_FILTERPY, *argv[:-3], "--no-consider", "-q"],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr


def test_filterpy_engine_runs_the_one_pass_it_supports(shot_dir: Path, tmp_path: Path) -> None:
    pytest.importorskip("filterpy")
    res = run_cevkf("smooth", str(shot_dir), "-o", str(tmp_path / "x"), "--engine", "filterpy",
                    "--iterations", "3", "-q")  # fmt: skip
    assert res.returncode == 2 and "supports --iterations 1 only, got 3" in res.stderr
    assert "internal error" not in res.stderr and list(tmp_path.iterdir()) == []
    fp = tmp_path / "filterpy"
    res = run_cevkf("smooth", str(shot_dir), "-o", str(fp), "--engine", "filterpy",
                    "--no-consider", "-q")  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "note: --engine filterpy runs one filter and smoother pass (--iterations 1)" in (
        res.stderr
    )
    summary = json.loads((fp / "summary.json").read_text())
    assert summary["engine"] == "filterpy" and summary["settings"]["iterations"] == 1
    assert summary["smoother_iterations"] == 1
    # The same single pass as the compiled engine's.
    co = tmp_path / "compiled"
    res = run_cevkf("smooth", str(shot_dir), "-o", str(co), "--iterations", "1", "--no-consider",
                    "-q")  # fmt: skip
    assert res.returncode == 0, res.stderr
    a, b = pd.read_csv(fp / "estimates.csv"), pd.read_csv(co / "estimates.csv")
    for col in ("mach", "alpha_deg", "beta_deg", "mach_sigma", "alpha_sigma_deg"):
        np.testing.assert_allclose(a[col], b[col], rtol=1e-6, atol=1e-9, err_msg=col)
