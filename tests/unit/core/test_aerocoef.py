"""Coefficients from motion against the simulator's force and moment model (closed forms)."""

from __future__ import annotations

import numpy as np

from cevkf.core import aerocoef as ac
from cevkf.core.angles import total_angle_of_attack, velocity_direction
from cevkf.sim.aero import AeroModel
from cevkf.sim.config import AeroConfig, VehicleConfig


def _motion(n: int, seed: int):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    veh = VehicleConfig()
    model = AeroModel.from_config(AeroConfig(), veh)
    alpha = rng.uniform(-0.35, 0.35, n)
    beta = rng.uniform(-0.3, 0.3, n)
    speed = rng.uniform(250.0, 450.0, n)
    v = velocity_direction(alpha, beta) * speed[:, None]
    omega = rng.normal(0.0, [20.0, 15.0, 15.0], (n, 3))
    rho, a = np.full(n, 1.2), np.full(n, 340.0)
    force, moment = model.force_moment(v, omega, rho, a)
    inertia = np.array([veh.ix_kg_m2, veh.it_kg_m2, veh.it_kg_m2])
    omega_dot = (moment - np.cross(omega, omega * inertia)) / inertia
    q_inf = 0.5 * rho * speed**2
    return veh, model, alpha, beta, speed / a, omega, omega_dot, force / veh.mass_kg, q_inf


def test_force_and_moment_coefficients_invert_the_model() -> None:
    veh, model, alpha, beta, mach, omega, omega_dot, f, q_inf = _motion(200, 1)
    area = np.pi * veh.diameter_m**2 / 4
    ca, cn = ac.force_coefficients(f, alpha, beta, q_inf, veh.mass_kg, area)
    at = total_angle_of_attack(alpha, beta)
    np.testing.assert_allclose(ca, model.ca0(mach) * (1 - 0.6 * at**2), rtol=1e-10)
    np.testing.assert_allclose(cn, model.cn_alpha(mach) * at, rtol=1e-10)
    cl, cd = ac.lift_drag(ca, cn, at)
    np.testing.assert_allclose(cl**2 + cd**2, ca**2 + cn**2, rtol=1e-12)  # a rotation
    mom = ac.moment_coefficients(
        omega, omega_dot, q_inf, veh.ix_kg_m2, veh.it_kg_m2, area, veh.diameter_m
    )
    speed = mach * 340.0
    hd = veh.diameter_m / (2 * speed)
    g = at / np.sin(at)
    np.testing.assert_allclose(
        mom[:, 1],
        model.cm_alpha(mach) * g * np.sin(alpha) * np.cos(beta)
        + model.cmq(mach) * omega[:, 1] * hd,
        rtol=1e-9,
    )
    np.testing.assert_allclose(mom[:, 0], model.clp * omega[:, 0] * hd, rtol=1e-9)


def test_lever_arm_is_the_rigid_body_acceleration_difference() -> None:
    rng = np.random.default_rng(2)
    w = rng.normal(size=(5, 3))
    wd = rng.normal(size=(5, 3))
    r = np.array([0.01, -0.02, 0.005])
    # a(t) at a body point: finite differences of w x r rotated back (closed form check)
    expected = np.cross(wd, r) + np.cross(w, np.cross(w, r))
    np.testing.assert_allclose(ac.lever_arm_acceleration(w, wd, r), expected)


def test_least_squares_covariance_matches_the_normal_equations() -> None:
    rng = np.random.default_rng(3)
    a = rng.normal(size=(50, 4))
    y = a @ np.array([1.0, -2.0, 0.5, 3.0]) + rng.normal(0, 0.1, 50)
    x, cov, s2 = ac.lstsq_with_covariance(a, y, inflate=2.0)
    ref = np.linalg.lstsq(a, y, rcond=None)[0]
    np.testing.assert_allclose(x, ref, rtol=1e-10)
    r = y - a @ ref
    np.testing.assert_allclose(s2, r @ r / 46)
    np.testing.assert_allclose(cov, 2.0 * s2 * np.linalg.inv(a.T @ a), rtol=1e-9)
    white = rng.normal(size=10000)
    assert abs(ac.correlation_inflation(white) - 1.0) < 0.05
    walk = np.cumsum(white)
    assert ac.correlation_inflation(walk) > 100
