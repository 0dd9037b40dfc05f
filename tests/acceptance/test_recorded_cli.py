"""``cevkf angles`` and ``cevkf coefficients`` as a user drives them, on the bundled shot."""

from __future__ import annotations

import json
import os
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tests.helpers import run_cevkf

pytestmark = pytest.mark.slow

SAMPLE = Path(__file__).resolve().parents[2] / "data" / "sample_shot"


# PYTHONWARNINGS from the environment, if set, wins over this default.
_run = partial(
    run_cevkf, env={"PYTHONWARNINGS": os.environ.get("PYTHONWARNINGS", "error::RuntimeWarning")}
)


def test_angles_writes_its_result_set_and_tracks_truth(tmp_path: Path) -> None:
    out = tmp_path / "angles"
    res = _run("angles", str(SAMPLE), "-o", str(out), "--draws", "20")
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in out.iterdir()) == ["angles.csv", "summary.json"]
    ang = pd.read_csv(out / "angles.csv")
    truth = pd.read_csv(SAMPLE / "truth.csv")
    err = ang["alpha_deg"] - np.interp(ang["t_s"], truth["t_s"], truth["alpha_deg"])
    assert np.sqrt(np.mean(err**2)) < 3 * ang["alpha_sigma_deg"].median()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["preprocessing"]["options"]["running_mean_s"] == pytest.approx(0.01)
    assert summary["uncertainty"]["draws"] == 20
    # an existing result set is refused without --force, replaced with it
    again = _run("angles", str(SAMPLE), "-o", str(out), "--draws", "5")
    assert again.returncode == 3 and "--force" in again.stderr
    assert _run("angles", str(SAMPLE), "-o", str(out), "--draws", "5", "--force").returncode == 0
    # results never go into the shot
    inside = _run("angles", str(SAMPLE), "-o", str(SAMPLE / "angles"))
    assert inside.returncode == 3


def test_angles_without_radar_names_the_field(tmp_path: Path) -> None:
    import shutil

    shot = tmp_path / "shot"
    shutil.copytree(SAMPLE, shot)
    meta = json.loads((shot / "shot.json").read_text())
    meta["tables"].pop("radar")
    meta.pop("radar")
    (shot / "shot.json").write_text(json.dumps(meta))
    res = _run("angles", str(shot), "-o", str(tmp_path / "out"))
    assert res.returncode == 3 and "radar" in res.stderr
    assert not (tmp_path / "out").exists()


def test_coefficients_from_the_imu_and_from_a_batch_estimate(tmp_path: Path) -> None:
    out = tmp_path / "coef"
    res = _run("coefficients", str(SAMPLE), "-o", str(out), "--mach-bands", "none")
    assert res.returncode == 0, res.stderr
    d = pd.read_csv(out / "derivatives.csv")
    assert d.shape[0] == 1
    assert abs(d["cn_alpha_per_rad"][0] - 0.20) < 3 * d["cn_alpha_per_rad_sigma"][0] + 0.01
    inst = pd.read_csv(out / "coefficients.csv")
    for col in ("t_s", "ca", "cn", "cl_lift", "cd_drag", "cl_roll", "cm_pitch", "cn_yaw"):
        assert col in inst.columns
    bat = tmp_path / "batch"
    assert _run("batch", str(SAMPLE), "-o", str(bat), "--no-consider").returncode == 0
    out2 = tmp_path / "coef2"
    res = _run(
        "coefficients", str(SAMPLE), "-o", str(out2), "--flight", str(bat / "estimates.csv"),
        "--dynamic-pressure", "mach",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads((out2 / "summary.json").read_text())
    assert summary["flight"].startswith("estimates") and summary["dynamic_pressure"] == "mach"
    bad = _run("coefficients", str(SAMPLE), "-o", str(tmp_path / "x"), "--mach-bands", "1,0.5")
    assert bad.returncode == 2


def test_simulated_calibration_record_to_a_prior_batch_reads(tmp_path: Path) -> None:
    rec = tmp_path / "record.csv"
    res = _run("simulate", "--seed", "2026", "--calibration-record", str(rec), "-q")
    assert res.returncode == 0, res.stderr
    assert not (tmp_path / "shot").exists()
    prior = tmp_path / "prior.json"
    res = _run("calibrate", str(rec), "-o", str(prior), "--bias-allowance-pa", "500")
    assert res.returncode == 0, res.stderr
    doc = json.loads(prior.read_text())
    # Issue 20: the table prints the sigmas the file carries, the fit's own in brackets.
    rows = {ln.split()[0]: ln.split() for ln in res.stdout.splitlines()[1:11]}
    fit = doc["calibration"]["transducers"]
    assert sorted(rows) == sorted(fit)
    for name, cols in rows.items():
        # name, scale, +-, sigma, (fit sigma), bias, +-, sigma, (fit sigma), noise, nonlin
        assert cols[4] == f"({fit[name]['scale_sigma_fit']:.6f})"
        assert float(cols[8].strip("()")) == round(fit[name]["bias_sigma_fit_pa"])
        if name not in doc["taps"]:
            assert cols[3] == cols[7] == "-"
            continue
        e = doc["taps"][name]
        assert cols[1] == f"{e['scale']:.6f}" and cols[3] == f"{e['scale_sigma']:.6f}"
        assert float(cols[5]) == round(e["bias_pa"])
        assert float(cols[7]) == round(e["bias_sigma_pa"])
        assert e["scale_sigma"] > fit[name]["scale_sigma_fit"]  # the two differ
    assert "not written to the prior file: blind" in res.stdout
    truth = pd.read_csv(SAMPLE / "truth_taps.csv")  # the sample shot is seed 2026
    for _, row in truth.iterrows():
        e = doc["taps"][row["tap"]]
        assert abs(e["scale"] - row["scale"]) < 4 * e["scale_sigma"]
        assert abs(e["bias_pa"] - row["bias_pa"]) < 4 * e["bias_sigma_pa"]
    assert _run("calibrate", str(rec), "-o", str(prior)).returncode == 3  # exists
    out = tmp_path / "batch"
    res = _run("batch", str(SAMPLE), "-o", str(out), "--prior", str(prior), "--no-consider")
    assert res.returncode == 0, res.stderr
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,P0_pa\n0,1\n")
    res = _run("calibrate", str(bad), "-o", str(tmp_path / "p2.json"))
    assert res.returncode == 3 and "p_ref_pa" in res.stderr
