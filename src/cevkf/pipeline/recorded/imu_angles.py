"""Flight angles from the magnetometers, gyros and radar (thesis §3.1), with their uncertainty.

Independent of the pressures, so that the pressure-based estimate can be
checked against it. Reads only what the shot format promises: ``mag``,
``gyro`` and ``accel`` channels with their axes, the radar track (range
frame), ``launch.azimuth_deg`` and ``launch.altitude_m``, ``magnetic_field``
(``inclination_deg``, ``declination_deg``), ``vehicle`` (``mass_kg``,
``diameter_m``, ``ix_kg_m2``, ``it_kg_m2``) and the atmosphere; a
``launch.wind_m_s`` (range frame) is subtracted from the radar velocity when
given (no wind otherwise).

1. :mod:`cevkf.pipeline.recorded.preprocess` puts the channels on one time base
   (default: a 10 ms running mean, :data:`ANGLES_RUNNING_MEAN_S`).
2. ``theta``, ``phi`` from the normalised field; ``psi`` integrated from the
   gyros (:mod:`cevkf.core.attitude`) from an unknown ``psi0``.
3. The radar velocity (a cubic spline through the fixes) is rotated range ->
   NED -> B -> body (eq. 3.4), giving ``alpha``, ``beta``, ``alpha_t``
   (``docs/conventions.md``) and Mach with the atmosphere's speed of sound.
4. ``psi0`` brings ``alpha_t`` into phase with the total transverse
   aerodynamic moment (the thesis's criterion, ``torque``): the moment from
   Euler's equations ``I w' + w x I w`` per ``q S d``, which is proportional to
   ``alpha_t`` for a linear static moment. Instead of the thesis's
   normalisation by the maxima, the proportionality factor is fitted by least
   squares; ``psi0`` minimises the residual over a grid of one degree, then
   refined. ``force`` uses the lateral specific force per ``q S / m`` (the
   normal-force coefficient; an IMU off the CG, ``vehicle.imu_position_m``,
   corrected) instead: no differentiated gyros, but the accelerometers'
   lateral bias enters.
5. **Uncertainty** by Monte Carlo over what the data say about their own
   errors: the magnetometers' white noise (fourth differences) and a constant
   bias per axis of the size of the scatter of the field's magnitude (a bias
   or scale error makes ``|B|`` vary as the body turns), the radar's velocity
   sigma per fix (``radar.velocity_sigma_m_s``), and ``psi0`` within its own
   sigma (Gauss-Newton on the criterion, inflated for correlated residuals).
   Draws come from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize_scalar

from cevkf.core import attitude as att
from cevkf.core import preprocess as pp
from cevkf.core.aerocoef import lever_arm_acceleration
from cevkf.core.angles import alpha_beta_from_velocity, total_angle_of_attack
from cevkf.core.types import FloatArray
from cevkf.errors import InputError, is_number
from cevkf.pipeline.inputs.ambient import flight_ambient, shot_atmosphere
from cevkf.pipeline.inputs.imu_inputs import robust_noise_sigma
from cevkf.pipeline.recorded.preprocess import Preprocessed, PreprocessOptions, preprocess_shot
from cevkf.progress import NULL_TASK, Task
from cevkf.shot.model import Shot

PSI0_CRITERIA = ("torque", "force")
# The angles' default preprocessing: a 10 ms running mean (the magnetometers' white
# noise dominates the angles; 10 ms bends the field spinning at ~3 Hz by ~0.4 deg at most).
ANGLES_RUNNING_MEAN_S = 1e-2
# Smoothing of the differentiated gyros for the moment (s).
_RATE_DERIVATIVE_SMOOTH_S = 5e-3


@dataclass(frozen=True)
class AnglesOptions:
    """How the IMU/radar path runs.

    Attributes
    ----------
    psi0 : {"torque", "force"}
        Reference ``alpha_t`` is brought into phase with (see the module docstring).
    draws : int
        Monte Carlo draws for the uncertainty.
    seed : int
        Seed of the draws' generator.
    """

    psi0: str = "torque"
    draws: int = 100
    seed: int = 0


@dataclass(frozen=True)
class Vehicle:
    """Mass properties and reference geometry (SI)."""

    mass_kg: float
    diameter_m: float
    ix_kg_m2: float
    it_kg_m2: float

    @property
    def area_m2(self) -> float:
        """Reference area ``pi d^2 / 4``."""
        return float(np.pi * self.diameter_m**2 / 4.0)


@dataclass(frozen=True)
class ImuAngles:
    """The IMU/radar flight angles at the preprocessed instants (SI, rad).

    ``sigma`` columns: Mach, alpha, beta, alpha_t (one sigma).
    """

    t_s: FloatArray
    mach: FloatArray
    alpha_rad: FloatArray
    beta_rad: FloatArray
    alpha_t_rad: FloatArray
    sigma: FloatArray
    theta_rad: FloatArray
    phi_rad: FloatArray
    psi_rad: FloatArray
    speed_m_s: FloatArray
    q_inf_pa: FloatArray
    rho_kg_m3: FloatArray
    psi0_rad: float
    psi0_sigma_rad: float
    pre: Preprocessed
    vehicle: Vehicle
    summary: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def _number(section: dict[str, Any], key: str, where: str, default: float | None = None) -> float:
    v = section.get(key, default)
    if v is None or not is_number(v):
        raise InputError(f"expected a number for the IMU/radar path, got {v!r}", field=where)
    return float(v)


def shot_vehicle(shot: Shot) -> Vehicle:
    """Mass properties from ``vehicle`` (all four required)."""
    v = shot.meta.vehicle
    return Vehicle(
        _number(v, "mass_kg", "vehicle.mass_kg"),
        _number(v, "diameter_m", "vehicle.diameter_m"),
        _number(v, "ix_kg_m2", "vehicle.ix_kg_m2"),
        _number(v, "it_kg_m2", "vehicle.it_kg_m2"),
    )


def range_to_mag(shot: Shot) -> FloatArray:
    """DCM range -> B from the gun azimuth and the field's declination and inclination."""
    mf = shot.meta.magnetic_field
    az = np.radians(_number(shot.meta.launch, "azimuth_deg", "launch.azimuth_deg"))
    dec = np.radians(_number(mf, "declination_deg", "magnetic_field.declination_deg"))
    inc = np.radians(_number(mf, "inclination_deg", "magnetic_field.inclination_deg"))
    out: FloatArray = att.dcm_ned_to_mag(dec, inc) @ att.dcm_range_to_ned(az)
    return out


def _radar_velocity(shot: Shot, t: FloatArray, perturb: FloatArray | None = None) -> FloatArray:
    radar = shot.radar
    assert radar is not None
    vel = radar.velocity_m_s if perturb is None else radar.velocity_m_s + perturb
    out: FloatArray = CubicSpline(radar.t_s, vel, axis=0)(t)
    wind = shot.meta.launch.get("wind_m_s")
    if isinstance(wind, list | tuple) and len(wind) == 3 and all(is_number(w) for w in wind):
        out = out - np.asarray(wind, dtype=float)
    return out


def body_velocity(
    v_mag: FloatArray, psi_rad: FloatArray, theta_rad: FloatArray, phi_rad: FloatArray
) -> FloatArray:
    """Velocity ``(n, 3)`` in body axes of magnetic-frame components (eq. 3.3 applied)."""
    out: FloatArray = np.einsum("nij,nj->ni", att.dcm_321(psi_rad, theta_rad, phi_rad), v_mag)
    return out


def transverse_moment_coefficient(
    t_s: FloatArray, omega: FloatArray, q_inf_pa: FloatArray, vehicle: Vehicle
) -> FloatArray:
    """``(Cm, Cn)`` per instant ``(n, 2)``: Euler's equations ``I w' + w x I w`` per ``q S d``.

    With ``I = diag(Ix, It, It)``: ``M_y = It q' + (Ix - It) p r``,
    ``M_z = It r' - (Ix - It) p q``. The gyro derivatives come from central
    differences smoothed over 5 ms.
    """
    rate = 1.0 / float(np.median(np.diff(t_s)))
    win = max(1, round(_RATE_DERIVATIVE_SMOOTH_S * rate)) | 1
    qd = pp.running_mean(pp.derivative(t_s, omega[:, 1]), win)
    rd = pp.running_mean(pp.derivative(t_s, omega[:, 2]), win)
    p, q, r = omega[:, 0], omega[:, 1], omega[:, 2]
    dix = vehicle.ix_kg_m2 - vehicle.it_kg_m2
    my = vehicle.it_kg_m2 * qd + dix * p * r
    mz = vehicle.it_kg_m2 * rd - dix * p * q
    qsd = q_inf_pa * vehicle.area_m2 * vehicle.diameter_m
    out: FloatArray = np.stack([my / qsd, mz / qsd], axis=-1)
    return out


def _criterion_cost(at: FloatArray, ref: FloatArray) -> FloatArray:
    """``min_k sum (alpha_t - k ref)^2`` for every row of ``at`` ``(m, n)``."""
    k = (at @ ref) / float(ref @ ref)
    res = at - k[:, None] * ref[None, :]
    out: FloatArray = np.einsum("mn,mn->m", res, res)
    return out


def _alpha_t(v_mag: FloatArray, dpsi: FloatArray, theta: FloatArray, phi: FloatArray) -> Any:
    """``alpha_t(psi0)`` as a function of ``psi0`` (vectorised over a grid)."""
    # Rotate v_mag by R3(dpsi) first, then per psi0 only the x component matters:
    # body x = R1(phi) R2(theta) R3(psi0 + dpsi) v -> x = cos(theta) (R3 v)_x - sin(theta) v_z.
    c, s = np.cos(dpsi), np.sin(dpsi)
    vx = c * v_mag[:, 0] + s * v_mag[:, 1]
    vy = -s * v_mag[:, 0] + c * v_mag[:, 1]
    vz = v_mag[:, 2]
    speed = np.linalg.norm(v_mag, axis=-1)
    ct, st = np.cos(theta), np.sin(theta)

    def f(psi0: FloatArray) -> FloatArray:
        p = np.asarray(psi0, dtype=float)[:, None]
        x = np.cos(p) * vx + np.sin(p) * vy  # (R3(psi0) R3(dpsi) v)_x
        u = ct * x - st * vz
        out: FloatArray = np.arccos(np.clip(u / speed, -1.0, 1.0))
        return out

    return f


def fit_psi0(
    v_mag: FloatArray, dpsi: FloatArray, theta: FloatArray, phi: FloatArray, ref: FloatArray
) -> tuple[float, float, dict[str, float]]:
    """``psi0`` (rad) minimising ``sum (alpha_t - k ref)^2``, its sigma and the fit's figures."""
    f = _alpha_t(v_mag, dpsi, theta, phi)
    grid = np.radians(np.arange(360.0))
    cost = _criterion_cost(f(grid), ref)
    i = int(np.argmin(cost))
    res = minimize_scalar(
        lambda x: float(_criterion_cost(f(np.array([x])), ref)[0]),
        bounds=(grid[i] - np.radians(1.0), grid[i] + np.radians(1.0)),
        method="bounded",
        options={"xatol": 1e-7},
    )
    psi0 = float(res.x) % (2 * np.pi)
    at = f(np.array([psi0]))[0]
    k = float(at @ ref / (ref @ ref))
    r = at - k * ref
    h = 1e-5
    jac = (f(np.array([psi0 + h]))[0] - f(np.array([psi0 - h]))[0]) / (2 * h)
    n = r.shape[0]
    s2 = float(r @ r) / max(n - 2, 1)
    rho = float(np.corrcoef(r[:-1], r[1:])[0, 1]) if n > 3 else 0.0
    rho = min(max(rho, 0.0), 0.999)
    inflate = (1.0 + rho) / (1.0 - rho)
    sigma = float(np.sqrt(s2 * inflate / float(jac @ jac)))
    # the second-best local minimum, for a warning about ambiguity
    others = np.abs(((grid - psi0 + np.pi) % (2 * np.pi)) - np.pi) > np.radians(30.0)
    second = float(np.min(cost[others])) if others.any() else float("inf")
    figures = {
        "cost": float(r @ r),
        "second_minimum_cost_ratio": second / max(float(r @ r), 1e-300),
        "residual_rms_rad": float(np.sqrt(float(r @ r) / n)),
        "residual_lag1_correlation": rho,
        "k": k,
    }
    return psi0, sigma, figures


def _solve(
    shot: Shot,
    pre: Preprocessed,
    c_rm: FloatArray,
    mag: FloatArray,
    psi0: float,
    radar_perturb: FloatArray | None,
    sound: FloatArray,
) -> tuple[FloatArray, ...]:
    t = pre.t_s
    omega = pre.vector("gyro")
    theta, phi = att.tilt_from_field(mag)
    dpsi = att.cumulative_trapezoid(t, att.heading_rate(omega[:, 1], omega[:, 2], theta, phi))
    v_range = _radar_velocity(shot, t, radar_perturb)
    v_mag = v_range @ c_rm.T
    vb = body_velocity(v_mag, psi0 + dpsi, theta, phi)
    a, b = alpha_beta_from_velocity(vb)
    speed = np.linalg.norm(vb, axis=-1)
    return a, b, total_angle_of_attack(a, b), speed / sound, theta, phi, dpsi


def imu_radar_angles(
    shot: Shot,
    options: AnglesOptions | None = None,
    preprocess: PreprocessOptions | None = None,
    progress: Task | None = None,
) -> ImuAngles:
    """The IMU/radar path on a shot (see the module docstring).

    Raises
    ------
    InputError
        No radar track, no magnetometer or gyro triad, a missing metadata field,
        or instants outside the radar track.
    """
    opt = options or AnglesOptions()
    task = NULL_TASK if progress is None else progress
    if opt.psi0 not in PSI0_CRITERIA:
        raise ValueError(f"psi0 criterion {opt.psi0!r} not in {PSI0_CRITERIA}")
    if shot.radar is None or shot.radar.t_s.shape[0] < 4:
        raise InputError(
            "the IMU/radar path needs a radar track of at least 4 fixes", field="radar"
        )
    vehicle = shot_vehicle(shot)
    c_rm = range_to_mag(shot)
    if preprocess is None:
        preprocess = PreprocessOptions(running_mean_s=ANGLES_RUNNING_MEAN_S)
    pre = preprocess_shot(shot, preprocess, kinds=("accel", "gyro", "mag"))
    t = pre.t_s
    inside = (t >= shot.radar.t_s[0]) & (t <= shot.radar.t_s[-1])
    if inside.sum() < 16:
        raise InputError(
            f"the IMU record ({t[0]:.3f}-{t[-1]:.3f} s) and the radar track "
            f"({shot.radar.t_s[0]:.3f}-{shot.radar.t_s[-1]:.3f} s) hardly overlap",
            field="radar",
        )
    pre_notes = []
    if not inside.all():
        pre_notes.append(
            f"angles only over the radar track, {t[inside][0]:.3f}-{t[inside][-1]:.3f} s "
            f"(IMU record {t[0]:.3f}-{t[-1]:.3f} s)"
        )
        pre = pre.subset(inside)
        t = pre.t_s
    mag = pre.vector("mag")
    omega = pre.vector("gyro")
    amb = flight_ambient(shot, shot_atmosphere(shot), t)
    sound = np.asarray(amb.a_m_s, dtype=float)
    rho = np.asarray(amb.rho_kg_m3, dtype=float)
    task.update(total=3 + opt.draws, completed=0, description="attitude")
    theta, phi = att.tilt_from_field(mag)
    dpsi = att.cumulative_trapezoid(t, att.heading_rate(omega[:, 1], omega[:, 2], theta, phi))
    v_mag = _radar_velocity(shot, t) @ c_rm.T
    speed = np.linalg.norm(v_mag, axis=-1)
    q_inf = 0.5 * rho * speed**2
    if opt.psi0 == "torque":
        ref = np.linalg.norm(transverse_moment_coefficient(t, omega, q_inf, vehicle), axis=-1)
    else:
        f = pre.vector("accel")
        r_imu = np.asarray(shot.meta.vehicle.get("imu_position_m", [0.0, 0.0, 0.0]), dtype=float)
        if r_imu.shape != (3,) or not np.isfinite(r_imu).all():
            raise InputError("expected three numbers (m)", field="vehicle.imu_position_m")
        if np.any(r_imu):
            rate = 1.0 / float(np.median(np.diff(t)))
            win = max(1, round(_RATE_DERIVATIVE_SMOOTH_S * rate)) | 1
            omega_dot = np.stack(
                [pp.running_mean(pp.derivative(t, omega[:, i]), win) for i in range(3)], axis=-1
            )
            f = f - lever_arm_acceleration(omega, omega_dot, r_imu)
        ref = np.hypot(f[:, 1], f[:, 2]) * vehicle.mass_kg / (q_inf * vehicle.area_m2)
    task.update(advance=1, description="psi0")
    psi0, psi0_sigma, figures = fit_psi0(v_mag, dpsi, theta, phi, ref)
    notes = list(pre.notes) + pre_notes
    if figures["second_minimum_cost_ratio"] < 1.5:
        notes.append(
            f"psi0 is ambiguous: another minimum of the {opt.psi0} criterion more than 30 deg "
            f"away costs only {figures['second_minimum_cost_ratio']:.2f} times the best"
        )
    a, b, at, mach, theta, phi, dpsi = _solve(shot, pre, c_rm, mag, psi0, None, sound)
    task.update(advance=1, description="uncertainty")
    # Monte Carlo over the inputs' own errors.
    rng = np.random.default_rng(opt.seed)
    white = np.array([robust_noise_sigma(mag[:, i]) for i in range(3)])
    field_mag = np.linalg.norm(mag, axis=-1)
    bias_sigma = float(np.std(field_mag))
    vel_sigma = shot.radar.velocity_sigma_m_s
    if not np.isfinite(vel_sigma):
        vel_sigma = 0.0
        notes.append("radar.velocity_sigma_m_s not given: radar noise left out of the sigmas")
    draws = np.empty((opt.draws, t.shape[0], 4))
    for k in range(opt.draws):
        m_k = mag + rng.normal(0.0, bias_sigma, 3) + rng.normal(0.0, 1.0, mag.shape) * white
        dv = rng.normal(0.0, vel_sigma, shot.radar.velocity_m_s.shape)
        psi_k = psi0 + rng.normal(0.0, psi0_sigma)
        a_k, b_k, at_k, m_k2, *_ = _solve(shot, pre, c_rm, m_k, psi_k, dv, sound)
        draws[k] = np.stack([m_k2, a_k, b_k, at_k], axis=-1)
        task.update(advance=1)
    centre = np.stack([mach, a, b, at], axis=-1)
    sigma = np.sqrt(np.mean((draws - centre[None]) ** 2, axis=0))
    summary = {
        "psi0_criterion": opt.psi0,
        "psi0_deg": float(np.degrees(psi0)),
        "psi0_sigma_deg": float(np.degrees(psi0_sigma)),
        "psi0_fit": figures,
        "uncertainty": {
            "method": "monte carlo",
            "draws": opt.draws,
            "seed": opt.seed,
            "magnetometer_white_sigma_ut": [float(x) for x in white],
            "magnetometer_bias_sigma_ut": bias_sigma,
            "radar_velocity_sigma_m_s": float(vel_sigma),
        },
        "preprocessing": pre.record,
        "vehicle": vehicle.__dict__,
    }
    task.update(advance=1)
    return ImuAngles(
        t_s=t,
        mach=mach,
        alpha_rad=a,
        beta_rad=b,
        alpha_t_rad=at,
        sigma=sigma,
        theta_rad=theta,
        phi_rad=phi,
        psi_rad=psi0 + dpsi,
        speed_m_s=speed,
        q_inf_pa=q_inf,
        rho_kg_m3=rho,
        psi0_rad=psi0,
        psi0_sigma_rad=psi0_sigma,
        pre=pre,
        vehicle=vehicle,
        summary=summary,
        notes=notes,
    )
