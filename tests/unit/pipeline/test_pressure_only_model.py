"""Pressure-only, the smoothing job holds the pressure model at the table and considers it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cevkf.layouts import load_layout
from cevkf.pipeline.evaluation.scoring import score_smoother
from cevkf.pipeline.models.model_error import ModelErrorOptions
from cevkf.pipeline.offline.smooth_job import PRESSURE_ONLY_NOTE, run_smooth
from cevkf.sim.config import SimConfig
from cevkf.sim.simulate import simulate_shot


def _shot(seed: int, duration_s: float):  # type: ignore[no-untyped-def]
    cfg = SimConfig()
    tel = dataclasses.replace(cfg.telemetry, duration_s=duration_s, frame_rate_hz=2300.0,
                              dropout_rate_per_s=0.0, bit_error_probability=0.0)  # fmt: skip
    return simulate_shot(load_layout("9tap"), dataclasses.replace(cfg, telemetry=tel), seed,
                         pressure_truth="fads").shot  # fmt: skip


def test_pressure_only_is_the_no_model_cal_run_and_says_so() -> None:
    shot = _shot(4, 0.05)
    run = run_smooth(shot, imu=False)
    same = run_smooth(shot, imu=False, model_error=ModelErrorOptions(calibrate=False))
    assert PRESSURE_ONLY_NOTE in run.notes  # what the job chose of its own accord
    assert PRESSURE_ONLY_NOTE not in same.notes  # what it was told
    assert np.array_equal(run.smoothed.x, same.smoothed.x)
    assert run.model_calibration.outcome == same.model_calibration.outcome
    # --no-consider stays as the user said (the table then taken as exact).
    exact = run_smooth(shot, imu=False, model_error=ModelErrorOptions(consider=False))
    told = run_smooth(shot, imu=False,
                      model_error=ModelErrorOptions(calibrate=False, consider=False))  # fmt: skip
    assert np.array_equal(exact.smoothed.x, told.smoothed.x)
    assert np.array_equal(exact.smoothed_flight.cov, told.smoothed_flight.cov)
    imu = run_smooth(shot)  # IMU-aided: calibrated in flight, no such note
    assert PRESSURE_ONLY_NOTE not in imu.notes


@pytest.mark.slow
@pytest.mark.parametrize("seed", [2])
def test_pressure_only_smoother_is_honest_on_fads_truth(seed: int) -> None:
    """Seed 2 is the shot where the pressure-only smoother with the model calibrated in
    flight had alpha within 3 sigma on 65 % of the instants (beta 75 %, mean NEES 11.7);
    held at the table and considered: every instant (measured)."""
    shot = _shot(seed, 0.5)
    sc = score_smoother(run_smooth(shot, imu=False), shot).flight
    assert np.all(sc.within_3sigma >= 0.95), sc.within_3sigma
