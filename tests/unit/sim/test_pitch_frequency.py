"""Small-angle pitch oscillation at constant speed against linear theory."""

from __future__ import annotations

import dataclasses

import numpy as np

from cevkf.atmosphere import StandardAtmosphere
from cevkf.sim.aero import AeroModel
from cevkf.sim.config import LaunchConfig, VehicleConfig, static_moment_only
from cevkf.sim.flight import FlightModel, fly, initial_state


def test_pitch_frequency_matches_linear_theory() -> None:
    cm_alpha = -0.10
    # Only the static moment: no drag or normal force (constant speed and
    # direction), no damping, no CG offset, no spin, no gravity.
    aero_cfg = static_moment_only(cm_alpha)
    veh = VehicleConfig(cg_offset_z_m=0.0)
    aero = AeroModel.from_config(aero_cfg, veh)
    launch = LaunchConfig(
        mach=1.5,
        elevation_deg=0.0,
        alpha_t_deg=0.5,
        wind_clock_deg=90.0,
        roll_rate_deg_s=0.0,
        pitch_rate_deg_s=0.0,
        yaw_rate_deg_s=0.0,
    )
    atm = StandardAtmosphere()
    model = dataclasses.replace(FlightModel.from_config(veh, aero, launch, atm), gravity_m_s2=0.0)
    amb = atm.at(launch.altitude_m)
    speed = launch.mach * float(amb.a_m_s)
    traj = fly(model, initial_state(launch, speed), 0.5, rtol=1e-11, atol=1e-12)
    t = np.linspace(0.0, 0.5, 200001)
    alpha = traj.air_data(t)["alpha_rad"]
    # Period from the zero crossings of the oscillation about zero.
    s = np.sign(alpha - alpha.mean())
    idx = np.flatnonzero(np.diff(s) != 0)
    frac = -(alpha - alpha.mean())[idx] / np.diff(alpha)[idx]
    crossings = t[idx] + frac * (t[1] - t[0])
    period = 2.0 * np.mean(np.diff(crossings))
    qbar = 0.5 * float(amb.rho_kg_m3) * speed * speed
    omega_theory = np.sqrt(-cm_alpha * qbar * aero.area_m2 * aero.diameter_m / veh.it_kg_m2)
    omega = 2 * np.pi / period
    assert len(crossings) > 10
    assert abs(omega / omega_theory - 1.0) < 0.02
    # Speed stays constant (no forces).
    sp = traj.air_data(t[::1000])["speed_m_s"]
    assert np.ptp(sp) / speed < 1e-9
