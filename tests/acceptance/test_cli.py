"""The command line as a user drives it: subprocesses, exit codes, output formats."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import chi2

from cevkf.core.flow import stagnation_pressure_ratio
from tests.helpers import run_cevkf


def test_version_and_help() -> None:
    out = run_cevkf("--version")
    assert out.returncode == 0 and out.stdout.startswith("cevkf ")
    out = run_cevkf("--help")
    assert out.returncode == 0 and "pressure" in out.stdout


def test_pressure_csv_nose_matches_pitot() -> None:
    out = run_cevkf("pressure", "--mach", "2.0", "--p-inf-pa", "50000", "--model", "newtonian")
    assert out.returncode == 0, out.stderr
    df = pd.read_csv(io.StringIO(out.stdout))
    assert list(df.columns) == ["tap", "cone_deg", "clock_deg", "cp", "p_pa"]
    assert len(df) == 9
    # Newtonian nose tap at zero incidence reads the Rayleigh pitot pressure.
    assert np.isclose(df.p_pa[0], 50000 * float(stagnation_pressure_ratio(2.0)), rtol=1e-9)


def test_pressure_json_and_altitude() -> None:
    out = run_cevkf(
        "pressure",
        "--mach",
        "0.8",
        "--alpha-deg",
        "12",
        "--beta-deg",
        "-3",
        "--layout",
        "5tap",
        "--altitude-m",
        "1000",
        "--json",
    )
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert len(doc["taps"]) == 5
    assert np.isclose(doc["p_inf_pa"], 89876.3, rtol=1e-5)
    assert doc["taps"][2]["p_pa"] > doc["taps"][4]["p_pa"]  # +z windward at alpha > 0


def test_bad_input_exit_codes(tmp_path: Path) -> None:
    out = run_cevkf("pressure", "--mach", "9")
    assert out.returncode == 3 and "--mach" in out.stderr
    bad = tmp_path / "lay.csv"
    bad.write_text("tap,cone_deg,clock_deg,full_scale_pa\nP0,0,0,1e6\n")
    out = run_cevkf("pressure", "--mach", "2", "--layout", str(bad))
    assert out.returncode == 3
    assert str(bad) in out.stderr and "noise_sigma_pa" in out.stderr
    out = run_cevkf("pressure")
    assert out.returncode == 2


def test_anchor_command(tmp_path: Path) -> None:
    wt = tmp_path / "wt.csv"
    rows = ["mach,cone_deg,alpha_t_deg,clock_deg,cp"]
    for at in (0, 10, 20, 30):
        for clock in (0, 90, 180):
            cp = 1.6 - 0.3 * np.radians(at) ** 2 + 0.4 * np.radians(at) * np.cos(np.radians(clock))
            rows.append(f"1.5,12,{at},{clock},{cp}")
    wt.write_text("\n".join(rows) + "\n")
    # Points in the seven-term series' span: the anchored series passes through them.
    out_db = tmp_path / "anchored.csv"
    out = run_cevkf("anchor", str(wt), "-o", str(out_db), "--database", "series")
    assert out.returncode == 0, out.stderr
    assert out_db.is_file()
    table = pd.read_csv(io.StringIO(out.stdout))
    assert float(table.rms_after.iloc[0]) < 1e-10
    # The default harmonic table: three clock angles cannot determine h9 (reported);
    # aT and aT^2 are not in its span, so a small residual is left.
    out = run_cevkf("anchor", str(wt), "-o", str(tmp_path / "h.csv"))
    assert out.returncode == 0, out.stderr
    table = pd.read_csv(io.StringIO(out.stdout))
    assert table.uncorrected.iloc[0] == "h9" and "dh10" in table.columns
    assert float(table.rms_after.iloc[0]) < 1e-3 * float(table.rms_before.iloc[0])
    assert "# form: harmonic" in (tmp_path / "h.csv").read_text()


@pytest.mark.slow
def test_simulate_is_deterministic_and_show_reads_it(tmp_path: Path) -> None:
    args = ["simulate", "--layout", "5tap", "--seed", "4", "--duration", "0.01", "-q"]
    a = run_cevkf(*args, "-o", str(tmp_path / "a"))
    assert a.returncode == 0, a.stderr
    b = run_cevkf(*args, "-o", str(tmp_path / "b"), "--format", "parquet")
    assert b.returncode == 0, b.stderr
    c = run_cevkf(*args, "-o", str(tmp_path / "c"))
    assert c.returncode == 0, c.stderr
    assert (tmp_path / "a" / "telemetry.csv").read_bytes() == (
        tmp_path / "c" / "telemetry.csv"
    ).read_bytes()
    show = run_cevkf("show", str(tmp_path / "b"), "-o", str(tmp_path / "fig.png"))
    assert show.returncode == 0, show.stderr
    assert "P4" in show.stdout and "supercom" not in show.stderr
    assert (tmp_path / "fig.png").stat().st_size > 10000
    again = run_cevkf(*args, "-o", str(tmp_path / "a"))
    assert again.returncode == 3 and "not empty" in again.stderr


@pytest.mark.slow
def test_show_reports_damage_with_exit_code(tmp_path: Path) -> None:
    out = run_cevkf(
        "simulate", "--layout", "5tap", "--duration", "0.01", "-q", "-o", str(tmp_path / "s")
    )
    assert out.returncode == 0
    (tmp_path / "s" / "telemetry.csv").write_text("")
    out = run_cevkf("show", str(tmp_path / "s"), "--no-figure")
    assert out.returncode == 3
    assert "telemetry.csv" in out.stderr and "empty" in out.stderr


def test_bundled_sample_shot_reads() -> None:
    from cevkf.resources import data_path
    from cevkf.shot.io import read_shot

    shot = read_shot(data_path("sample_shot"))
    assert shot.truth is not None and shot.meta.layout.n_taps == 9


def test_batch_on_the_sample_shot(tmp_path: Path) -> None:
    from cevkf.resources import data_path

    out = run_cevkf("batch", str(data_path("sample_shot")), "-o", str(tmp_path / "out"))
    assert out.returncode == 0, out.stderr
    est = pd.read_csv(tmp_path / "out" / "estimates.csv")
    assert list(est.columns[:7]) == [
        "t_s",
        "mach",
        "alpha_deg",
        "beta_deg",
        "mach_sigma",
        "alpha_sigma_deg",
        "beta_sigma_deg",
    ]
    taps = pd.read_csv(tmp_path / "out" / "taps.csv")
    assert list(taps.columns[:5]) == ["tap", "scale", "scale_sigma", "bias_pa", "bias_sigma_pa"]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["converged"] and summary["iterations"] >= 1
    truth = pd.read_csv(data_path("sample_shot") / "truth.csv")
    # Mach, alpha and beta: the truth within +-3 sigma at (almost) every instant.
    for col, sig in (
        ("mach", "mach_sigma"),
        ("alpha_deg", "alpha_sigma_deg"),
        ("beta_deg", "beta_sigma_deg"),
    ):
        true = np.interp(est.t_s, truth.t_s, truth[col])
        assert np.mean(np.abs(est[col] - true) < 3 * est[sig]) > 0.97, col
    # Scale and bias of every tap within +-3 sigma of the true calibration.
    true_taps = pd.read_csv(data_path("sample_shot") / "truth_taps.csv")
    assert list(true_taps.tap) == list(taps.tap)
    z_s = (taps.scale - true_taps.scale) / taps.scale_sigma
    z_b = (taps.bias_pa - true_taps.bias_pa) / taps.bias_sigma_pa
    assert np.all(np.abs(z_s) < 3) and np.all(np.abs(z_b) < 3)
    res = pd.read_csv(tmp_path / "out" / "residuals.csv")
    assert "P8_residual_pa" in res.columns


def _calibration_nees(out: Path, shot: Path) -> float:
    """Joint NEES of the 2n calibration parameters with the full covariance of summary.json."""
    taps = pd.read_csv(out / "taps.csv")
    true = pd.read_csv(shot / "truth_taps.csv")
    cov = np.array(
        json.loads((out / "summary.json").read_text())["calibration_covariance"]["matrix"]
    )
    e = np.concatenate([taps.scale - true.scale, taps.bias_pa - true.bias_pa])
    return float(e @ np.linalg.solve(cov, e))


@pytest.mark.slow
@pytest.mark.parametrize("truth", ["table", "newtonian"])
def test_batch_calibration_nees_without_flight_model_error(tmp_path: Path, truth: str) -> None:
    # The sample shot's settings with true pressures from the estimator's table (no
    # model error) or exact Newtonian theory (the table's 1-5 % fit error only).
    shot = tmp_path / "shot"
    sim = run_cevkf(
        "simulate",
        "-o",
        str(shot),
        "--seed",
        "2026",
        "--rate",
        "2300",
        "--pressure-truth",
        truth,
        "-q",
    )
    assert sim.returncode == 0, sim.stderr
    out = run_cevkf("batch", str(shot), "-o", str(tmp_path / "out"))
    assert out.returncode == 0, out.stderr
    assert _calibration_nees(tmp_path / "out", shot) < chi2.ppf(0.999, 18)


def _flow_angle_coverage(out: Path, shot: Path) -> float:
    """Fraction of instants with alpha and beta both within 3 sigma of the truth."""
    est = pd.read_csv(out / "estimates.csv")
    truth = pd.read_csv(shot / "truth.csv")
    inside = np.ones(len(est), dtype=bool)
    for col in ("alpha_deg", "beta_deg"):
        true = np.interp(est.t_s, truth.t_s, truth[col])
        inside &= np.abs(est[col] - true) <= 3.0 * est[col.replace("_deg", "_sigma_deg")]
    return float(np.mean(inside))


@pytest.mark.parametrize(
    ("flags", "consistent"),
    [((), True), (("--no-model-cal",), True), (("--no-model-cal", "--no-consider"), False)],
    ids=["calibrated", "considered", "model-taken-as-exact"],
)
def test_batch_uncertainty_on_the_sample_shot(
    tmp_path: Path, flags: tuple[str, ...], consistent: bool
) -> None:
    # FADS truth with the Kulite static error: the table lacks the truth's epsilon.
    # Estimating epsilon, or carrying its uncertainty (and the static error's curvature)
    # as consider covariance, keeps the truth within 3 sigma; taking the table as exact
    # biases alpha and beta by more than their sigma on most instants. The calibration
    # NEES (against the transducers' own lines) stays within its bound in every mode:
    # the static error's shift of the local lines dominates those sigmas.
    from cevkf.resources import data_path

    shot = data_path("sample_shot")
    out = run_cevkf("batch", str(shot), "-o", str(tmp_path / "out"), *flags)
    assert out.returncode == 0, out.stderr
    nees = _calibration_nees(tmp_path / "out", shot)
    assert nees < chi2.ppf(0.999, 18), nees
    coverage = _flow_angle_coverage(tmp_path / "out", shot)
    assert (coverage >= 0.95) == consistent, coverage


@pytest.mark.parametrize("flags", [(), ("--no-model-cal",)], ids=["calibrated", "considered"])
def test_smooth_uncertainty_on_the_sample_shot(tmp_path: Path, flags: tuple[str, ...]) -> None:
    # The smoother's calibration sigmas are finite and honest in both modes (with the
    # model's uncertainty considered they once came out NaN: its consider covariance
    # exceeds the calibration's a priori, and the quantisation's widening subtracted).
    from cevkf.resources import data_path

    shot = data_path("sample_shot")
    out = run_cevkf("smooth", str(shot), "-o", str(tmp_path / "out"), *flags)
    assert out.returncode == 0, out.stderr
    taps = pd.read_csv(tmp_path / "out" / "taps.csv")
    true = pd.read_csv(shot / "truth_taps.csv")
    for col, sig in (("scale", "scale_sigma"), ("bias_pa", "bias_sigma_pa")):
        assert np.all(np.isfinite(taps[sig]) & (taps[sig] > 0)), taps[sig]
        z = (taps[col] - true[col]) / taps[sig]
        assert np.all(np.abs(z) < 4.0), z  # 18 parameters: |z| > 4 has odds 1e-3
    assert _flow_angle_coverage(tmp_path / "out", shot) >= 0.95


def test_batch_bad_prior_file(tmp_path: Path) -> None:
    from cevkf.resources import data_path

    prior = tmp_path / "prior.json"
    prior.write_text('{"mach_sigma": -1}')
    out = run_cevkf(
        "batch", str(data_path("sample_shot")), "-o", str(tmp_path / "o"), "--prior", str(prior)
    )
    assert out.returncode == 3
    assert "prior.json" in out.stderr and "mach_sigma" in out.stderr
    prior.write_text('{"taps": {"P0": {"scale_sigma": 0.02}, "P77": {"scale": 1}}}')
    out = run_cevkf(
        "batch", str(data_path("sample_shot")), "-o", str(tmp_path / "o"), "--prior", str(prior)
    )
    assert out.returncode == 3 and "P77" in out.stderr


@pytest.mark.slow
def test_layout_study_command(tmp_path: Path) -> None:
    out = run_cevkf(
        "layout-study", "--sweep-cone-deg", "12:20:4", "--figure", str(tmp_path / "s.png")
    )
    assert out.returncode == 0, out.stderr
    assert "9tap" in out.stdout and "5tap" in out.stdout
    assert (tmp_path / "s.png").is_file()
    out = run_cevkf("layout-study", "--sweep-layout", "5tap", "--sweep-ring", "2")
    assert out.returncode == 3 and "no ring 2" in out.stderr
