"""A short full-rate shot with radio-link faults, shared by the live-stream tests."""

from __future__ import annotations

import dataclasses

import pytest

from cevkf.layouts import load_layout
from cevkf.shot.model import Shot
from cevkf.sim.config import SimConfig
from cevkf.sim.simulate import simulate_shot


@pytest.fixture(scope="session")
def faulty_shot() -> Shot:
    """60 ms of full-rate 9-tap telemetry with lost frames and bit errors (IMU spikes)."""
    cfg = SimConfig()
    tel = dataclasses.replace(
        cfg.telemetry,
        duration_s=0.06,
        record_start_s=0.1,
        dropout_rate_per_s=60.0,
        bit_error_probability=2e-3,
    )
    shot = simulate_shot(
        load_layout("9tap"), dataclasses.replace(cfg, telemetry=tel), 3, pressure_truth="table"
    ).shot
    assert shot.meta.telemetry["frames_lost"] > 10
    return shot


def with_lever_arm(shot: Shot) -> Shot:
    """The same shot with its IMU said to sit off the centre of gravity."""
    vehicle = {**shot.meta.vehicle, "imu_position_m": [0.012, -0.004, 0.02]}
    return dataclasses.replace(shot, meta=dataclasses.replace(shot.meta, vehicle=vehicle))
