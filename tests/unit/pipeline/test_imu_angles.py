"""IMU/radar flight angles (thesis 3.1) against the simulator's truth."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cevkf.core import attitude as att
from cevkf.errors import InputError
from cevkf.layouts import load_layout
from cevkf.pipeline.recorded.imu_angles import AnglesOptions, imu_radar_angles, range_to_mag
from cevkf.pipeline.recorded.preprocess import PreprocessOptions
from cevkf.shot.model import Shot
from cevkf.sim.config import SimConfig
from cevkf.sim.simulate import simulate_shot

pytestmark = pytest.mark.slow


def _cfg(ideal: bool) -> SimConfig:
    cfg = SimConfig()
    cfg = dataclasses.replace(
        cfg, telemetry=dataclasses.replace(cfg.telemetry, frame_rate_hz=2300.0, duration_s=0.3)
    )
    if not ideal:
        return cfg
    return dataclasses.replace(
        cfg,
        magnetometer=dataclasses.replace(
            cfg.magnetometer, bias_sigma_ut=0.0, scale_sigma=0.0, noise_density_ut_per_rthz=0.0
        ),
        gyro=dataclasses.replace(
            cfg.gyro, bias_sigma_deg_s=0.0, bias_walk_deg_s_per_rts=0.0, scale_sigma=0.0
        ),
        radar=dataclasses.replace(cfg.radar, position_sigma_m=0.0, velocity_sigma_m_s=0.0),
    )


@pytest.fixture(scope="module")
def ideal_shot() -> Shot:
    return simulate_shot(load_layout("5tap"), _cfg(True), 1).shot


@pytest.fixture(scope="module")
def noisy_shot() -> Shot:
    return simulate_shot(load_layout("5tap"), _cfg(False), 1).shot


def _errors_deg(shot: Shot, res) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    assert shot.truth is not None
    tr = shot.truth.table
    ea = np.degrees(res.alpha_rad) - np.interp(res.t_s, tr["t_s"], tr["alpha_deg"])
    eb = np.degrees(res.beta_rad) - np.interp(res.t_s, tr["t_s"], tr["beta_deg"])
    return ea, eb


def test_exact_sensors_give_the_true_attitude_and_angles(ideal_shot: Shot) -> None:
    # a short running mean: the default 10 ms one bends the spinning field by ~0.4 deg
    res = imu_radar_angles(
        ideal_shot, AnglesOptions(draws=4), PreprocessOptions(running_mean_s=2e-3)
    )
    assert ideal_shot.truth is not None
    tr = ideal_shot.truth.table
    quat = np.stack([np.interp(res.t_s, tr["t_s"], tr[c]) for c in ("qx", "qy", "qz", "qw")], -1)
    body_to_range = Rotation.from_quat(quat).as_matrix()
    mag_to_body = np.einsum("nji,kj->nik", body_to_range, range_to_mag(ideal_shot))
    psi, theta, _phi = att.euler_from_dcm(mag_to_body)
    wrap = np.angle(np.exp(1j * (res.psi_rad - psi)))
    assert np.degrees(np.abs(wrap)).max() < 0.3  # psi0 found, psi integrated
    assert np.degrees(np.abs(res.theta_rad - theta)).max() < 0.3
    ea, eb = _errors_deg(ideal_shot, res)
    assert np.sqrt(np.mean(ea**2)) < 0.3 and np.sqrt(np.mean(eb**2)) < 0.3
    tm = np.interp(res.t_s, tr["t_s"], tr["mach"])
    assert np.abs(res.mach - tm).max() < 0.005


@pytest.mark.parametrize("criterion", ["torque", "force"])
def test_sensor_errors_stay_within_the_reported_sigma(noisy_shot: Shot, criterion: str) -> None:
    res = imu_radar_angles(noisy_shot, AnglesOptions(psi0=criterion, draws=40, seed=3))
    ea, eb = _errors_deg(noisy_shot, res)
    sig = np.degrees(np.median(res.sigma[:, 1:3], axis=0))
    rms = np.array([np.sqrt(np.mean(ea**2)), np.sqrt(np.mean(eb**2))])
    assert (sig < 3.0).all()
    assert (rms < 2.5 * sig).all() and (rms > 0.2 * sig).all()
    assert res.summary["uncertainty"]["seed"] == 3
    assert res.summary["preprocessing"]["options"]["running_mean_s"] > 0


def test_no_radar_is_an_input_error(noisy_shot: Shot) -> None:
    with pytest.raises(InputError, match="radar"):
        imu_radar_angles(dataclasses.replace(noisy_shot, radar=None))
