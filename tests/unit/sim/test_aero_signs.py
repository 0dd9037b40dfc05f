"""Aerodynamic signs against independent physics: normal force, trim, pitch damping.

A sign error in any of them still flies a plausible-looking shot, so each is
checked against a computation that does not use the simulator's own helpers:
the normal force against Newtonian pressure integrated over the heat shield,
the trim against the moment balance written out from the configuration, the
damping against the growth rate of linear theory in a 6-DOF flight.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import brentq

from cevkf.atmosphere import StandardAtmosphere
from cevkf.sim.aero import AeroModel
from cevkf.sim.config import DESIGN_TRIM_CG_OFFSET_Z_M, LaunchConfig, SimConfig, VehicleConfig
from cevkf.sim.flight import FlightModel, fly, initial_state


def _v_body(alpha_deg: float, beta_deg: float, speed: float = 500.0) -> np.ndarray:
    a, b = np.radians(alpha_deg), np.radians(beta_deg)
    return speed * np.array([np.cos(a) * np.cos(b), np.sin(b), np.sin(a) * np.cos(b)])


def _newtonian_force_direction(alpha_deg: float, beta_deg: float) -> np.ndarray:
    """-sum(Cp n dA) over the spherical heat shield (R = 1.2 D, to 24.6 deg), Newtonian."""
    v = _v_body(alpha_deg, beta_deg, 1.0)
    lam = np.radians(np.linspace(0.0, 24.6, 200))
    phi = np.linspace(0.0, 2 * np.pi, 360, endpoint=False)
    L, P = np.meshgrid(lam, phi, indexing="ij")
    n = np.stack([np.cos(L), np.sin(L) * np.cos(P), np.sin(L) * np.sin(P)], axis=-1)
    cos_eta = np.clip(n @ v, 0.0, None)  # the air strikes faces turned towards the motion
    da = np.sin(L)  # sphere area element per unit R^2, dlambda dphi
    force = -np.einsum("ij,ijk->k", cos_eta**2 * da, n)
    return force / np.linalg.norm(force)


def _aero(**changes: object) -> AeroModel:
    cfg = SimConfig()
    return AeroModel.from_config(cfg.aero, dataclasses.replace(cfg.vehicle, **changes))


@pytest.mark.parametrize(("alpha", "beta"), [(10.0, 0.0), (0.0, 10.0), (-8.0, 5.0)])
def test_normal_force_points_as_newtonian_pressure_pushes(alpha: float, beta: float) -> None:
    aero = _aero(cg_offset_z_m=0.0)
    force, _ = aero.force_moment(_v_body(alpha, beta), np.zeros(3), 1.2, 340.0)
    expect = _newtonian_force_direction(alpha, beta)
    # Axial force is drag (against +x, the direction of flight at zero incidence) ...
    assert force[0] < 0 and expect[0] < 0
    # ... and the normal force points the same way as the integrated pressure: away
    # from the windward side (alpha > 0: -z; beta > 0: -y).
    cross = force[1:] / np.linalg.norm(force[1:])
    cross_expect = expect[1:] / np.linalg.norm(expect[1:])
    assert cross @ cross_expect > 0.999
    if alpha > 0 and beta == 0:
        assert force[2] < 0
    if beta > 0 and alpha == 0:
        assert force[1] < 0


def test_trim_is_on_the_cg_offset_side_at_the_balance_angle() -> None:
    cfg = SimConfig()
    cfg = dataclasses.replace(
        cfg, vehicle=dataclasses.replace(cfg.vehicle, cg_offset_z_m=DESIGN_TRIM_CG_OFFSET_Z_M)
    )
    aero = _aero(cg_offset_z_m=DESIGN_TRIM_CG_OFFSET_Z_M)
    mach = 2.5
    a_sound = 340.0
    speed = mach * a_sound

    def pitch_moment(alpha_rad: float) -> float:
        v = _v_body(float(np.degrees(alpha_rad)), 0.0, speed)
        return float(aero.force_moment(v, np.zeros(3), 1.2, a_sound)[1][1])

    trim = brentq(pitch_moment, np.radians(1.0), np.radians(40.0))
    # The moment balance about the CG written out from the configuration:
    # Cm_alpha aT + (z_cg / d) CA0 (1 - k aT^2) = 0 at this Mach (table values at 2.5).
    v = cfg.vehicle
    i = cfg.aero.mach.index(2.5)
    ca0, cma, k = cfg.aero.ca0[i], cfg.aero.cm_alpha_per_rad[i], cfg.aero.ca_alpha2_per_rad2
    zd = v.cg_offset_z_m / v.diameter_m
    closed = brentq(lambda at: cma * at + zd * ca0 * (1 - k * at * at), 1e-6, 1.0)
    assert trim == pytest.approx(closed, rel=1e-6)
    # A +z CG offset trims the wind on the +z side (alpha > 0 at beta = 0); the design
    # offset gives the CEV-PTM design trim, 21.46 deg at Mach 2.5 (thesis line 1231).
    assert np.degrees(trim) == pytest.approx(21.46, abs=0.5)
    # Statically stable: above trim the moment pushes alpha back down. With the
    # inertial velocity fixed, a positive pitch rate q raises alpha (dw/dt = q u), so a
    # restoring moment about +y is negative above trim and positive below it.
    assert pitch_moment(trim + 0.05) < 0 < pitch_moment(trim - 0.05)
    # Mirror: a -z offset trims at alpha < 0.
    mirror = _aero(cg_offset_z_m=-v.cg_offset_z_m)

    def pitch_moment_mirror(alpha_rad: float) -> float:
        vb = _v_body(float(np.degrees(alpha_rad)), 0.0, speed)
        return float(mirror.force_moment(vb, np.zeros(3), 1.2, a_sound)[1][1])

    assert brentq(pitch_moment_mirror, np.radians(-40.0), np.radians(-1.0)) == pytest.approx(
        -trim, rel=1e-9
    )


def test_default_vehicle_has_no_trim_and_an_offset_one_trims_on_plus_z() -> None:
    # The flown article had no mass offset (thesis line 467): no static trim by default.
    assert SimConfig().vehicle.cg_offset_z_m == 0.0
    assert _aero().trim_alpha_t(2.5) == 0.0
    # With the design offset configured, a flight started at zero incidence and no
    # tip-off oscillates about the trim with the wind on the +z side (clock 90 deg).
    cfg = SimConfig()
    cfg = dataclasses.replace(
        cfg,
        vehicle=dataclasses.replace(cfg.vehicle, cg_offset_z_m=DESIGN_TRIM_CG_OFFSET_Z_M),
        launch=dataclasses.replace(
            cfg.launch,
            alpha_t_deg=0.0,
            tip_off_angle_deg=0.0,
            tip_off_angle_sigma_deg=0.0,
            tip_off_rate_deg_s=0.0,
            tip_off_rate_sigma_deg_s=0.0,
            roll_rate_sigma_deg_s=0.0,
        ),
    )
    aero = AeroModel.from_config(cfg.aero, cfg.vehicle)
    atm = StandardAtmosphere()
    model = FlightModel.from_config(cfg.vehicle, aero, cfg.launch, atm)
    speed = cfg.launch.mach * float(atm.at(cfg.launch.altitude_m).a_m_s)
    traj = fly(model, initial_state(cfg.launch, speed), 0.1)
    d = traj.air_data(np.linspace(0.02, 0.1, 400))
    a, b = d["alpha_rad"], d["beta_rad"]
    clock = np.arctan2(np.sin(a) * np.cos(b), np.sin(b))
    mean_clock = np.degrees(np.arctan2(np.mean(np.sin(clock)), np.mean(np.cos(clock))))
    assert 60.0 < mean_clock < 120.0  # the CG offset is along body +z (clock 90 deg)
    assert np.degrees(np.mean(a)) > 5.0


def _oscillation_growth_rate(mach: float) -> tuple[float, float]:
    """Measured and linear-theory growth rate (1/s) of a planar pitch oscillation.

    Static moment and pitch damping from the default tables only: no drag, normal
    force, CG offset, spin or gravity, so speed and flight path stay constant and
    the amplitude changes through Cmq alone:
    ``It a'' = qSd Cma a + qSd (d/2V) Cmq a'``, amplitude ~ exp(qSd^2 Cmq / (4 V It) t).
    """
    base = SimConfig()
    n = len(base.aero.mach)
    aero_cfg = dataclasses.replace(
        base.aero, ca0=(0.0,) * n, cn_alpha_per_rad=(0.0,) * n, ca_alpha2_per_rad2=0.0
    )
    veh = VehicleConfig(cg_offset_z_m=0.0)
    aero = AeroModel.from_config(aero_cfg, veh)
    launch = LaunchConfig(
        mach=mach,
        elevation_deg=0.0,
        alpha_t_deg=2.0,
        wind_clock_deg=90.0,
        roll_rate_deg_s=0.0,
        pitch_rate_deg_s=0.0,
        yaw_rate_deg_s=0.0,
    )
    atm = StandardAtmosphere()
    model = dataclasses.replace(FlightModel.from_config(veh, aero, launch, atm), gravity_m_s2=0.0)
    amb = atm.at(launch.altitude_m)
    speed = mach * float(amb.a_m_s)
    t_end = 0.6
    traj = fly(model, initial_state(launch, speed), t_end, rtol=1e-10, atol=1e-12)
    t = np.linspace(0.0, t_end, 60001)
    alpha = traj.air_data(t)["alpha_rad"]
    peaks = np.flatnonzero((alpha[1:-1] > alpha[:-2]) & (alpha[1:-1] >= alpha[2:])) + 1
    assert peaks.size > 5
    slope = np.polyfit(t[peaks], np.log(alpha[peaks]), 1)[0]
    qbar = 0.5 * float(amb.rho_kg_m3) * speed**2
    cmq = float(np.interp(mach, aero_cfg.mach, aero_cfg.cmq_per_rad))
    theory = qbar * aero.area_m2 * veh.diameter_m**2 * cmq / (4.0 * speed * veh.it_kg_m2)
    return float(slope), float(theory)


@pytest.mark.parametrize("mach", [1.5, 3.0])
def test_pitch_damping_sign_oscillation_grows_below_mach_2(mach: float) -> None:
    measured, theory = _oscillation_growth_rate(mach)
    if mach < 2.0:
        assert measured > 0  # dynamically unstable: the oscillation grows (BRIEF s.7)
    else:
        assert measured < 0  # damped above Mach 2.5
    assert measured == pytest.approx(theory, rel=0.1)
