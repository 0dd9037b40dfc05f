"""Aerodynamic coefficients of a shot (thesis §3.2, §7.4), static derivatives per Mach band.

The flight (Mach, alpha, beta) comes from the IMU/radar path
(:mod:`cevkf.pipeline.recorded.imu_angles`) or from a pressure-based estimate (the
``estimates.csv`` of ``cevkf batch`` or ``cevkf smooth``); the dynamic
pressure from the radar (``rho V^2 / 2``, the atmosphere's density at the
radar altitude) or from the flight's Mach (``gamma p_inf M^2 / 2``, the
pressure path). Accelerometers and gyros are preprocessed
(:mod:`cevkf.pipeline.recorded.preprocess`), the gyros differentiated and smoothed
over 5 ms, the lever arm of an IMU off the CG (``vehicle.imu_position_m``)
removed.

Regressions, per Mach band ``k`` (the unknowns), over every instant:

* normal force, on the lateral specific force itself so that the
  accelerometers' lateral biases ``b_y, b_z`` (constant over the shot) are
  estimated with it: ``f_yz = -(q S / m) CN_alpha,k aT c + b``;
* pitching and yawing moment: ``(Cm, Cn) = Cm_alpha,k (aT / sin aT)(sin a cos b, -sin b)
  + Cmq,k (q, r) d / 2V`` (static moment towards the wind, damping);
* axial force: ``CA = CA0,k - CA0,k k2 aT^2`` (a straight line in ``aT^2``).

Sigmas: the least-squares covariance inflated for the residuals' lag-1
correlation, combined with the effect of the flight's own uncertainty, taken
as a systematic error: the regressions rerun with alpha and beta moved by
their sigma (one draw per run, the same offset over the shot;
``numpy.random.default_rng(seed)``), the spread over the draws added in
quadrature.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cevkf.core import aerocoef as ac
from cevkf.core import preprocess as pp
from cevkf.core.angles import total_angle_of_attack
from cevkf.core.types import FloatArray
from cevkf.errors import InputError
from cevkf.pipeline.inputs.ambient import flight_ambient, shot_atmosphere
from cevkf.pipeline.recorded.imu_angles import ImuAngles, Vehicle, _radar_velocity, shot_vehicle
from cevkf.pipeline.recorded.preprocess import Preprocessed, PreprocessOptions, preprocess_shot
from cevkf.shot.model import Shot

DEFAULT_MACH_EDGES = (0.9, 1.1, 1.5, 2.0)
MIN_BAND_INSTANTS = 20
_RATE_DERIVATIVE_SMOOTH_S = 5e-3


@dataclass(frozen=True)
class Flight:
    """Flight condition at instants (SI, rad) and its one-sigma uncertainty (rad)."""

    t_s: FloatArray
    mach: FloatArray
    alpha_rad: FloatArray
    beta_rad: FloatArray
    alpha_sigma_rad: FloatArray
    beta_sigma_rad: FloatArray
    source: str


def flight_from_angles(res: ImuAngles) -> Flight:
    """The IMU/radar path's flight."""
    return Flight(
        res.t_s,
        res.mach,
        res.alpha_rad,
        res.beta_rad,
        res.sigma[:, 1],
        res.sigma[:, 2],
        "imu/radar",
    )


def read_flight(path: str | Path) -> Flight:
    """A flight from an ``estimates.csv`` (``t_s, mach, alpha_deg, beta_deg``, sigmas, valid)."""
    p = Path(path)
    try:
        df = pd.read_csv(p)
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the estimates: {exc}", path=p) from None
    for name in ("t_s", "mach", "alpha_deg", "beta_deg"):
        if name not in df.columns:
            raise InputError("missing column", path=p, column=name)
        bad = ~np.isfinite(pd.to_numeric(df[name], errors="coerce").to_numpy(dtype=float))
        if "valid" in df.columns:
            bad &= df["valid"].astype(bool).to_numpy()
        if bad.any():
            raise InputError(
                "not a number", path=p, column=name, row=int(np.flatnonzero(bad)[0]) + 2
            )
    if "valid" in df.columns:
        df = df[df["valid"].astype(bool)]
    if df.shape[0] < MIN_BAND_INSTANTS:
        raise InputError(f"only {df.shape[0]} valid instants", path=p)

    def sigma(name: str) -> FloatArray:
        if name in df.columns:
            out: FloatArray = np.radians(df[name].to_numpy(dtype=float))
            return out
        return np.zeros(df.shape[0])

    return Flight(
        df["t_s"].to_numpy(dtype=float),
        df["mach"].to_numpy(dtype=float),
        np.radians(df["alpha_deg"].to_numpy(dtype=float)),
        np.radians(df["beta_deg"].to_numpy(dtype=float)),
        sigma("alpha_sigma_deg"),
        sigma("beta_sigma_deg"),
        f"estimates ({p.name})",
    )


@dataclass(frozen=True)
class Motion:
    """Specific force at the CG, rates and their derivatives at the flight's instants."""

    f_cg: FloatArray
    omega: FloatArray
    omega_dot: FloatArray


def shot_motion(shot: Shot, pre: Preprocessed, t_s: FloatArray) -> Motion:
    """Preprocessed IMU at ``t_s`` (inside the IMU record), lever arm removed."""
    if t_s[0] < pre.t_s[0] or t_s[-1] > pre.t_s[-1]:
        raise InputError(
            f"the flight ({t_s[0]:.3f}-{t_s[-1]:.3f} s) reaches beyond the IMU record "
            f"({pre.t_s[0]:.3f}-{pre.t_s[-1]:.3f} s)",
            field="channels",
        )
    omega_g = pre.vector("gyro")
    rate = 1.0 / float(np.median(np.diff(pre.t_s)))
    win = max(1, round(_RATE_DERIVATIVE_SMOOTH_S * rate)) | 1
    omega_dot_g = np.stack(
        [pp.running_mean(pp.derivative(pre.t_s, omega_g[:, i]), win) for i in range(3)], axis=-1
    )
    f_g = pre.vector("accel")

    def at(a: FloatArray) -> FloatArray:
        return np.stack([np.interp(t_s, pre.t_s, a[:, i]) for i in range(3)], axis=-1)

    omega, omega_dot, f = at(omega_g), at(omega_dot_g), at(f_g)
    r = np.asarray(shot.meta.vehicle.get("imu_position_m", [0.0, 0.0, 0.0]), dtype=float)
    if r.shape != (3,) or not np.isfinite(r).all():
        raise InputError("expected three numbers (m)", field="vehicle.imu_position_m")
    return Motion(f - ac.lever_arm_acceleration(omega, omega_dot, r), omega, omega_dot)


@dataclass(frozen=True)
class Band:
    """A Mach band ``[lo, hi)``."""

    lo: float
    hi: float

    @property
    def name(self) -> str:
        """``"0.90-1.10"``."""
        return f"{self.lo:.2f}-{self.hi:.2f}"


def mach_bands(edges: tuple[float, ...], mach: FloatArray) -> list[Band]:
    """Bands between the edges, closed by the flight's own Mach range."""
    lo, hi = float(np.min(mach)), float(np.max(mach))
    pts = [lo] + [e for e in sorted(edges) if lo < e < hi] + [np.nextafter(hi, np.inf)]
    return [Band(a, b) for a, b in itertools.pairwise(pts)]


@dataclass
class Coefficients:
    """Per-instant coefficients, the band regressions and what was done."""

    instants: pd.DataFrame
    derivatives: pd.DataFrame
    summary: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def _regress(
    alpha: FloatArray,
    beta: FloatArray,
    motion: Motion,
    cm: FloatArray,
    q_inf: FloatArray,
    speed: FloatArray,
    vehicle: Vehicle,
    bands: list[Band],
    band_of: np.ndarray,
) -> tuple[dict[str, FloatArray], dict[str, FloatArray], dict[str, Any]]:
    """Band-wise estimates and sigmas of every derivative (no flight uncertainty).

    ``cm`` (n, 3) are the moment coefficients of :func:`cevkf.core.aerocoef.moment_coefficients`
    at these instants: they do not depend on the flow angles, so the draws share them.
    """
    nb = len(bands)
    n = alpha.shape[0]
    at = total_angle_of_attack(alpha, beta)
    c = ac.cross_flow_direction(alpha, beta)
    qs_m = q_inf * vehicle.area_m2 / vehicle.mass_kg
    est: dict[str, FloatArray] = {}
    sig: dict[str, FloatArray] = {}
    extra: dict[str, Any] = {}
    # Normal force with lateral biases.
    a_n = np.zeros((2 * n, nb + 2))
    for k in range(nb):
        m = band_of == k
        a_n[:n, k] = np.where(m, -qs_m * at * c[:, 0], 0.0)
        a_n[n:, k] = np.where(m, -qs_m * at * c[:, 1], 0.0)
    a_n[:n, nb] = 1.0
    a_n[n:, nb + 1] = 1.0
    y_n = np.concatenate([motion.f_cg[:, 1], motion.f_cg[:, 2]])
    x, cov, _ = ac.lstsq_with_covariance(a_n, y_n)
    infl = ac.correlation_inflation((y_n - a_n @ x)[:n])
    est["cn_alpha_per_rad"], sig["cn_alpha_per_rad"] = x[:nb], np.sqrt(infl * np.diag(cov)[:nb])
    extra["accel_lateral_bias_m_s2"] = [float(x[nb]), float(x[nb + 1])]
    # Moments: static derivative and damping per band.
    g = np.where(at > 1e-9, at / np.where(at > 1e-9, np.sin(at), 1.0), 1.0)
    sy, sz = g * np.sin(alpha) * np.cos(beta), -g * np.sin(beta)
    hd = vehicle.diameter_m / (2.0 * speed)
    a_m = np.zeros((2 * n, 2 * nb))
    for k in range(nb):
        m = band_of == k
        a_m[:n, k] = np.where(m, sy, 0.0)
        a_m[n:, k] = np.where(m, sz, 0.0)
        a_m[:n, nb + k] = np.where(m, motion.omega[:, 1] * hd, 0.0)
        a_m[n:, nb + k] = np.where(m, motion.omega[:, 2] * hd, 0.0)
    y_m = np.concatenate([cm[:, 1], cm[:, 2]])
    x, cov, _ = ac.lstsq_with_covariance(a_m, y_m)
    infl = ac.correlation_inflation((y_m - a_m @ x)[:n])
    sd = np.sqrt(infl * np.diag(cov))
    est["cm_alpha_per_rad"], sig["cm_alpha_per_rad"] = x[:nb], sd[:nb]
    est["cmq_per_rad"], sig["cmq_per_rad"] = x[nb:], sd[nb:]
    # Axial force: CA0 and its aT^2 slope per band.
    ca, _ = ac.force_coefficients(motion.f_cg, alpha, beta, q_inf, vehicle.mass_kg, vehicle.area_m2)
    a_a = np.zeros((n, 2 * nb))
    for k in range(nb):
        m = band_of == k
        a_a[:, k] = m
        a_a[:, nb + k] = np.where(m, -(at**2), 0.0)
    x, cov, _ = ac.lstsq_with_covariance(a_a, ca)
    infl = ac.correlation_inflation(ca - a_a @ x)
    sd = np.sqrt(infl * np.diag(cov))
    est["ca0"], sig["ca0"] = x[:nb], sd[:nb]
    est["ca_alpha2_slope_per_rad2"], sig["ca_alpha2_slope_per_rad2"] = x[nb:], sd[nb:]
    return est, sig, extra


def aero_coefficients(
    shot: Shot,
    flight: Flight,
    *,
    dynamic_pressure: str = "radar",
    mach_edges: tuple[float, ...] = DEFAULT_MACH_EDGES,
    preprocess: PreprocessOptions | None = None,
    pre: Preprocessed | None = None,
    draws: int = 20,
    seed: int = 0,
) -> Coefficients:
    """Per-instant coefficients and the band regressions (see the module docstring).

    Raises
    ------
    InputError
        No IMU, no radar when the dynamic pressure comes from it, a flight outside the
        IMU record, or a metadata field missing.
    """
    if dynamic_pressure not in ("radar", "mach"):
        raise ValueError(f"dynamic_pressure {dynamic_pressure!r} not in ('radar', 'mach')")
    vehicle = shot_vehicle(shot)
    notes: list[str] = []
    if pre is None:
        pre = preprocess_shot(shot, preprocess, kinds=("accel", "gyro"))
    t = flight.t_s
    if t[0] < pre.t_s[0] or t[-1] > pre.t_s[-1]:
        keep = (t >= pre.t_s[0]) & (t <= pre.t_s[-1])
        notes.append(f"{int((~keep).sum())} instants of the flight outside the IMU record left out")
        flight = Flight(
            t[keep],
            flight.mach[keep],
            flight.alpha_rad[keep],
            flight.beta_rad[keep],
            flight.alpha_sigma_rad[keep],
            flight.beta_sigma_rad[keep],
            flight.source,
        )
        t = flight.t_s
    motion = shot_motion(shot, pre, t)
    amb = flight_ambient(shot, shot_atmosphere(shot), t)
    sound = np.asarray(amb.a_m_s, dtype=float)
    if dynamic_pressure == "radar":
        if shot.radar is None or shot.radar.t_s.shape[0] < 4:
            raise InputError("the radar dynamic pressure needs a radar track", field="radar")
        inside = (t >= shot.radar.t_s[0]) & (t <= shot.radar.t_s[-1])
        if not inside.all():
            notes.append(
                f"{int((~inside).sum())} instants outside the radar track left out (radar "
                "dynamic pressure)"
            )
        speed = np.linalg.norm(_radar_velocity(shot, np.clip(t, *shot.radar.t_s[[0, -1]])), axis=-1)
        q_inf = 0.5 * np.asarray(amb.rho_kg_m3, dtype=float) * speed**2
    else:
        inside = np.ones(t.shape, dtype=bool)
        speed = flight.mach * sound
        q_inf = 0.5 * np.asarray(amb.gamma, dtype=float) * np.asarray(amb.p_pa) * flight.mach**2
    at = total_angle_of_attack(flight.alpha_rad, flight.beta_rad)
    ca, cn = ac.force_coefficients(
        motion.f_cg, flight.alpha_rad, flight.beta_rad, q_inf, vehicle.mass_kg, vehicle.area_m2
    )
    cl, cd = ac.lift_drag(ca, cn, at)
    mom = ac.moment_coefficients(
        motion.omega,
        motion.omega_dot,
        q_inf,
        vehicle.ix_kg_m2,
        vehicle.it_kg_m2,
        vehicle.area_m2,
        vehicle.diameter_m,
    )
    instants = pd.DataFrame(
        {
            "t_s": t,
            "mach": flight.mach,
            "alpha_deg": np.degrees(flight.alpha_rad),
            "beta_deg": np.degrees(flight.beta_rad),
            "alpha_t_deg": np.degrees(at),
            "q_inf_pa": q_inf,
            "ca": ca,
            "cn": cn,
            "cl_lift": cl,
            "cd_drag": cd,
            "cl_roll": mom[:, 0],
            "cm_pitch": mom[:, 1],
            "cn_yaw": mom[:, 2],
            "used": inside,
        }
    )
    # Regressions over the usable instants.
    sel = inside
    bands = mach_bands(mach_edges, flight.mach[sel])
    band_of = np.searchsorted([b.hi for b in bands], flight.mach[sel], side="right")
    counts = np.bincount(band_of, minlength=len(bands))
    small = [b.name for b, c in zip(bands, counts, strict=True) if c < MIN_BAND_INSTANTS]
    if small:
        notes.append(f"Mach bands with fewer than {MIN_BAND_INSTANTS} instants merged: {small}")
        # merge each small band into its neighbour (the previous, or the next)
        while True:
            counts = np.bincount(band_of, minlength=len(bands))
            tiny = [k for k, c in enumerate(counts) if c < MIN_BAND_INSTANTS]
            if not tiny or len(bands) == 1:
                break
            k = tiny[0]
            j = k - 1 if k > 0 else k + 1
            lo, hi = min(bands[k].lo, bands[j].lo), max(bands[k].hi, bands[j].hi)
            bands[min(k, j)] = Band(lo, hi)
            del bands[max(k, j)]
            band_of = np.searchsorted([b.hi for b in bands], flight.mach[sel], side="right")
    motion_s = Motion(motion.f_cg[sel], motion.omega[sel], motion.omega_dot[sel])
    args = (motion_s, mom[sel], q_inf[sel], speed[sel], vehicle, bands, band_of)
    est, sig, extra = _regress(flight.alpha_rad[sel], flight.beta_rad[sel], *args)
    # The flight's own uncertainty, as a systematic offset per draw.
    rng = np.random.default_rng(seed)
    spread: dict[str, list[FloatArray]] = {k: [] for k in est}
    if draws > 0 and (np.any(flight.alpha_sigma_rad) or np.any(flight.beta_sigma_rad)):
        for _ in range(draws):
            za, zb = rng.normal(size=2)
            a_k = flight.alpha_rad[sel] + za * flight.alpha_sigma_rad[sel]
            b_k = flight.beta_rad[sel] + zb * flight.beta_sigma_rad[sel]
            e_k, _, _ = _regress(a_k, b_k, *args)
            for key in est:
                spread[key].append(e_k[key] - est[key])
    rows = []
    for k, b in enumerate(bands):
        m = band_of == k
        row: dict[str, Any] = {
            "band": b.name,
            "mach_lo": b.lo,
            "mach_hi": b.hi,
            "mach_mean": float(np.mean(flight.mach[sel][m])),
            "instants": int(m.sum()),
            "alpha_t_mean_deg": float(np.degrees(np.mean(at[sel][m]))),
        }
        for key in est:
            flight_sd = float(np.std([d[k] for d in spread[key]])) if spread[key] else 0.0
            row[key] = float(est[key][k])
            row[f"{key}_sigma"] = float(np.hypot(sig[key][k], flight_sd))
            row[f"{key}_sigma_flight"] = flight_sd
        rows.append(row)
    summary = {
        "flight": flight.source,
        "dynamic_pressure": dynamic_pressure,
        "mach_edges": list(mach_edges),
        "instants_used": int(sel.sum()),
        **extra,
        "flight_uncertainty_draws": draws,
        "seed": seed,
        "preprocessing": pre.record,
    }
    return Coefficients(instants, pd.DataFrame(rows), summary, notes)
