"""6-DOF free flight of a rigid capsule over a flat Earth, integrated with ``solve_ivp``.

State ``y = (r, v, q, w)``: position and velocity in the range frame (x
downrange, y up, z drift; m, m/s), attitude quaternion body -> range
(scalar first) and body angular velocity (rad/s). The result keeps the dense
output, so sensors can be sampled at any instants (every telemetry channel has
its own timestamps).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.integrate import OdeSolution, solve_ivp
from scipy.interpolate import CubicSpline

from cevkf.atmosphere import AtmosphereModel
from cevkf.core.angles import alpha_beta_from_velocity
from cevkf.core.rigid_body import (
    body_to_ref,
    euler_rate_derivative,
    quat_derivative,
    quat_from_dcm,
    ref_to_body,
)
from cevkf.core.types import FloatArray
from cevkf.sim.aero import AeroModel
from cevkf.sim.config import LaunchConfig, VehicleConfig

G0 = 9.80665  # m/s^2, standard gravity (flat Earth, range frame -y)


@dataclass(frozen=True)
class AtmosphereTable:
    """Ambient conditions tabulated over altitude for fast evaluation in the integrator."""

    altitude_m: FloatArray
    log_p: CubicSpline
    t_k: CubicSpline
    gamma: float
    r_gas: float = 287.05287

    @classmethod
    def build(
        cls, model: AtmosphereModel, lo_m: float, hi_m: float, step_m: float = 10.0
    ) -> AtmosphereTable:
        h = np.arange(lo_m, hi_m + step_m, step_m)
        amb = model.at(h)
        return cls(
            h,
            CubicSpline(h, np.log(amb.p_pa)),
            CubicSpline(h, amb.t_k),
            float(np.asarray(amb.gamma).reshape(-1)[0]),
        )

    def at(self, altitude_m: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(p_pa, t_k, rho_kg_m3, a_m_s)`` at ``altitude_m``."""
        h = np.asarray(altitude_m, dtype=float)
        if np.any(h < self.altitude_m[0]) or np.any(h > self.altitude_m[-1]):
            raise ValueError("altitude outside the tabulated atmosphere")
        p = np.exp(self.log_p(h))
        t = self.t_k(h)
        return p, t, p / (self.r_gas * t), np.sqrt(self.gamma * self.r_gas * t)


@dataclass(frozen=True)
class FlightModel:
    """Everything the equations of motion need."""

    aero: AeroModel
    mass_kg: float
    inertia_kg_m2: FloatArray  # principal (Ix, It, It)
    atmosphere: AtmosphereTable
    range_altitude_m: float
    wind_m_s: FloatArray  # range frame
    gravity_m_s2: float = G0

    @classmethod
    def from_config(
        cls,
        vehicle: VehicleConfig,
        aero: AeroModel,
        launch: LaunchConfig,
        atmosphere: AtmosphereModel,
    ) -> FlightModel:
        table = AtmosphereTable.build(
            atmosphere, launch.altitude_m - 500.0, launch.altitude_m + 6000.0
        )
        return cls(
            aero,
            vehicle.mass_kg,
            np.array([vehicle.ix_kg_m2, vehicle.it_kg_m2, vehicle.it_kg_m2]),
            table,
            launch.altitude_m,
            np.asarray(launch.wind_m_s, dtype=float),
        )

    def derivative(self, t: float, y: FloatArray) -> FloatArray:
        """Right-hand side of the equations of motion."""
        del t
        vel = y[3:6]
        q = y[6:10]
        om = y[10:13]
        _, _, rho, a = self.atmosphere.at(self.range_altitude_m + y[1])
        v_air_b = ref_to_body(q, vel - self.wind_m_s)
        force_b, moment_b = self.aero.force_moment(v_air_b, om, rho, a)
        acc = body_to_ref(q, force_b) / self.mass_kg
        acc[1] -= self.gravity_m_s2
        dq = quat_derivative(q, om)
        # Keep |q| = 1 without changing the attitude (a standard stabilisation term).
        dq -= 0.5 * (q @ q - 1.0) * q
        dom = euler_rate_derivative(om, moment_b, self.inertia_kg_m2)
        return np.concatenate([vel, acc, dq, dom])


def initial_state(launch: LaunchConfig, speed_m_s: float) -> FloatArray:
    """State at muzzle exit from the launch conditions.

    The velocity points along (elevation, range x); the body is set so that the
    air-relative velocity in body axes has total angle of attack
    ``launch.alpha_t_deg`` at wind clock angle ``launch.wind_clock_deg``.
    """
    el = np.radians(launch.elevation_deg)
    e1 = np.array([np.cos(el), np.sin(el), 0.0])  # velocity direction (range frame)
    e2 = np.array([0.0, 0.0, 1.0])  # drift axis
    e3 = np.cross(e1, e2)  # completes a right-handed velocity frame (points down-range-down)
    at = np.radians(launch.alpha_t_deg)
    pw = np.radians(launch.wind_clock_deg)
    u_b = np.array([np.cos(at), np.sin(at) * np.cos(pw), np.sin(at) * np.sin(pw)])
    # Rotation taking body coordinates to velocity-frame coordinates with u_b -> x:
    # the minimal rotation about u_b x x by the total angle of attack.
    x = np.array([1.0, 0.0, 0.0])
    axis = np.cross(u_b, x)
    sn = np.linalg.norm(axis)
    if sn < 1e-15:
        rot_bv = np.eye(3)
    else:
        k = axis / sn
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        rot_bv = np.eye(3) + np.sin(at) * kx + (1 - np.cos(at)) * kx @ kx
    frame = np.column_stack([e1, e2, e3])  # velocity-frame axes in range coordinates
    dcm = frame @ rot_bv
    q0 = quat_from_dcm(dcm)
    om0 = np.radians([launch.roll_rate_deg_s, launch.pitch_rate_deg_s, launch.yaw_rate_deg_s])
    return np.concatenate([np.zeros(3), speed_m_s * e1, q0, om0])


@dataclass(frozen=True)
class Trajectory:
    """A solved flight: dense output plus the model that produced it."""

    t0_s: float
    t1_s: float
    solution: OdeSolution
    model: FlightModel
    n_steps: int

    def state(self, t_s: ArrayLike) -> FloatArray:
        """State ``(..., 13)`` at times ``t_s`` (s); quaternion renormalised."""
        t = np.asarray(t_s, dtype=float)
        if np.any(t < self.t0_s - 1e-12) or np.any(t > self.t1_s + 1e-12):
            raise ValueError("time outside the simulated flight")
        y = np.moveaxis(self.solution(t.reshape(-1)), 0, -1).reshape(*t.shape, 13)
        y[..., 6:10] /= np.linalg.norm(y[..., 6:10], axis=-1, keepdims=True)
        return y

    def air_data(self, t_s: ArrayLike) -> dict[str, FloatArray]:
        """Truth quantities at ``t_s``: Mach, angles, ambient, specific force, rates, ..."""
        y = self.state(t_s)
        m = self.model
        h = m.range_altitude_m + y[..., 1]
        p, temp, rho, a = m.atmosphere.at(h)
        q = y[..., 6:10]
        om = y[..., 10:13]
        v_air_b = ref_to_body(q, y[..., 3:6] - m.wind_m_s)
        speed = np.linalg.norm(v_air_b, axis=-1)
        alpha, beta = alpha_beta_from_velocity(v_air_b)
        force_b, moment_b = m.aero.force_moment(v_air_b, om, rho, a)
        return {
            "state": y,
            "altitude_m": h,
            "p_inf_pa": p,
            "t_inf_k": temp,
            "rho_kg_m3": rho,
            "a_m_s": a,
            "speed_m_s": speed,
            "mach": speed / a,
            "alpha_rad": alpha,
            "beta_rad": beta,
            "q_inf_pa": 0.5 * rho * speed * speed,
            "specific_force_body_m_s2": force_b / m.mass_kg,
            "moment_body_n_m": moment_b,
        }


def fly(
    model: FlightModel,
    y0: FloatArray,
    t1_s: float,
    *,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    max_step_s: float = 2e-3,
    events: list[Callable[[float, FloatArray], float]] | None = None,
) -> Trajectory:
    """Integrate from ``t = 0`` to ``t1_s`` with DOP853 and dense output.

    Raises
    ------
    RuntimeError
        If the integration fails or ends before ``t1_s`` (e.g. ground impact).
    """

    def ground(t: float, y: FloatArray) -> float:
        return float(y[1] + model.range_altitude_m - model.atmosphere.altitude_m[0] - 1.0)

    ground.terminal = True  # type: ignore[attr-defined]
    sol = solve_ivp(
        model.derivative,
        (0.0, t1_s),
        y0,
        method="DOP853",
        rtol=rtol,
        atol=atol,
        max_step=max_step_s,
        dense_output=True,
        events=[ground, *(events or [])],
    )
    if not sol.success:
        raise RuntimeError(f"flight integration failed: {sol.message}")
    if sol.t[-1] < t1_s - 1e-12:
        raise RuntimeError(
            f"flight ended at t = {sol.t[-1]:.3f} s before {t1_s:.3f} s "
            "(left the tabulated atmosphere / hit the ground)"
        )
    assert sol.sol is not None  # dense_output=True
    return Trajectory(0.0, float(sol.t[-1]), sol.sol, model, int(sol.t.shape[0]))
