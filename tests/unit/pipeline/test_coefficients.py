"""Band regressions against the simulator's coefficient tables."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import PchipInterpolator

from cevkf.pipeline.recorded.coefficients import Flight, aero_coefficients, mach_bands, read_flight
from cevkf.shot.io import read_shot
from cevkf.shot.model import Shot

pytestmark = pytest.mark.slow

SAMPLE = Path(__file__).resolve().parents[3] / "data" / "sample_shot"


@pytest.fixture(scope="module")
def sample() -> Shot:
    return read_shot(SAMPLE)


def _truth_flight(shot: Shot) -> Flight:
    assert shot.truth is not None
    tr = shot.truth.table
    zero = np.zeros(tr.shape[0])
    return Flight(
        tr["t_s"].to_numpy(),
        tr["mach"].to_numpy(),
        np.radians(tr["alpha_deg"].to_numpy()),
        np.radians(tr["beta_deg"].to_numpy()),
        zero,
        zero,
        "truth",
    )


def test_true_flight_recovers_the_tables_within_sigma(sample: Shot) -> None:
    coef = aero_coefficients(sample, _truth_flight(sample), mach_edges=(0.9, 1.1))
    aero = sample.meta.simulation["config"]["aero"]
    m = np.asarray(aero["mach"])
    tables = {
        "cn_alpha_per_rad": PchipInterpolator(m, aero["cn_alpha_per_rad"]),
        "cm_alpha_per_rad": PchipInterpolator(m, aero["cm_alpha_per_rad"]),
        "ca0": PchipInterpolator(m, aero["ca0"]),
    }
    inst = coef.instants
    for _, row in coef.derivatives.iterrows():
        sel = (inst["mach"] >= row["mach_lo"]) & (inst["mach"] < row["mach_hi"])
        for key, table in tables.items():
            truth = float(np.mean(table(inst["mach"][sel])))
            err = row[key] - truth
            # CA0 varies across a band by more than its sigma: allow the band's spread
            spread = float(np.ptp(table(inst["mach"][sel]))) / 2 if key == "ca0" else 0.0
            assert abs(err) < 3 * row[f"{key}_sigma"] + spread + 0.01 * abs(truth), (key, row)
    assert coef.summary["preprocessing"]["options"]["running_mean_s"] > 0
    assert len(coef.summary["accel_lateral_bias_m_s2"]) == 2


def test_estimates_file_is_read_and_checked(tmp_path: Path, sample: Shot) -> None:
    f = _truth_flight(sample)
    p = tmp_path / "estimates.csv"
    rows = ["t_s,mach,alpha_deg,beta_deg,valid"]
    for k in range(0, f.t_s.shape[0], 5):
        rows.append(f"{f.t_s[k]},{f.mach[k]},{np.degrees(f.alpha_rad[k])},0.0,true")
    p.write_text("\n".join(rows) + "\n")
    got = read_flight(p)
    assert got.t_s.shape[0] == len(rows) - 1
    p.write_text("t_s,mach,alpha_deg\n0.3,1.0,2.0\n")
    from cevkf.errors import InputError

    with pytest.raises(InputError, match="beta_deg"):
        read_flight(p)


def test_bands_cover_the_flight() -> None:
    bands = mach_bands((0.9, 1.1, 3.0), np.array([0.7, 1.0, 1.3]))
    assert [b.name for b in bands] == ["0.70-0.90", "0.90-1.10", "1.10-1.30"]
