"""Aerodynamic coefficients from measured motion (thesis §3.2): pure functions on arrays.

Body axes (``docs/conventions.md``); ``f`` the specific force at the centre
of gravity (m/s^2), ``w = (p, q, r)`` the body rates (rad/s), ``q_inf`` the
dynamic pressure (Pa), ``S = pi d^2 / 4``. The capsule is axisymmetric with
``I = diag(Ix, It, It)``.

* Forces: ``CA = -m f_x / (q S)``; the normal force lies in the plane of the
  axis and the wind, against the cross-flow ``c = (sin b, sin a cos b) / sin aT``
  (the sign convention of the simulator and of the thesis's positive CN):
  ``CN = -m (f_y c_y + f_z c_z) / (q S)``.
* Lift and drag (thesis): ``CL = CN cos aT - CA sin aT``, ``CD = CA cos aT + CN sin aT``.
* Moments from Euler's equations, per ``q S d``: ``L = Ix p'``,
  ``M = It q' + (Ix - It) p r``, ``N = It r' - (Ix - It) p q``.

The regressions (:func:`derivative_design`) are linear least squares with the
static derivatives per Mach band as unknowns.
"""

from __future__ import annotations

import numpy as np

from cevkf.core.types import FloatArray


def cross_flow_direction(alpha_rad: FloatArray, beta_rad: FloatArray) -> FloatArray:
    """Unit cross-flow ``(sin b, sin a cos b) / sin aT`` ``(n, 2)``; ``(0, 0)`` at ``aT = 0``."""
    cy = np.sin(beta_rad)
    cz = np.sin(alpha_rad) * np.cos(beta_rad)
    s = np.hypot(cy, cz)
    safe = np.where(s > 1e-12, s, 1.0)
    out: FloatArray = np.stack([cy / safe, cz / safe], axis=-1) * (s > 1e-12)[:, None]
    return out


def force_coefficients(
    f_cg: FloatArray,
    alpha_rad: FloatArray,
    beta_rad: FloatArray,
    q_inf_pa: FloatArray,
    mass_kg: float,
    area_m2: float,
) -> tuple[FloatArray, FloatArray]:
    """``(CA, CN)`` per instant from the specific force ``(n, 3)`` at the CG."""
    qs = q_inf_pa * area_m2
    ca: FloatArray = -mass_kg * f_cg[:, 0] / qs
    c = cross_flow_direction(alpha_rad, beta_rad)
    cn: FloatArray = -mass_kg * (f_cg[:, 1] * c[:, 0] + f_cg[:, 2] * c[:, 1]) / qs
    return ca, cn


def lift_drag(ca: FloatArray, cn: FloatArray, alpha_t_rad: FloatArray) -> tuple[FloatArray, ...]:
    """``(CL, CD)`` from ``CA``, ``CN`` and the total angle of attack (thesis §3.2)."""
    c, s = np.cos(alpha_t_rad), np.sin(alpha_t_rad)
    return cn * c - ca * s, ca * c + cn * s


def moment_coefficients(
    omega: FloatArray,
    omega_dot: FloatArray,
    q_inf_pa: FloatArray,
    ix_kg_m2: float,
    it_kg_m2: float,
    area_m2: float,
    diameter_m: float,
) -> FloatArray:
    """``(Cl, Cm, Cn)`` ``(n, 3)`` from body rates and their derivatives (Euler's equations)."""
    p, q, r = omega[:, 0], omega[:, 1], omega[:, 2]
    d = ix_kg_m2 - it_kg_m2
    mom = np.stack(
        [
            ix_kg_m2 * omega_dot[:, 0],
            it_kg_m2 * omega_dot[:, 1] + d * p * r,
            it_kg_m2 * omega_dot[:, 2] - d * p * q,
        ],
        axis=-1,
    )
    out: FloatArray = mom / (q_inf_pa * area_m2 * diameter_m)[:, None]
    return out


def lever_arm_acceleration(omega: FloatArray, omega_dot: FloatArray, r_m: FloatArray) -> FloatArray:
    """``w' x r + w x (w x r)`` (m/s^2) ``(n, 3)``: what an IMU at ``r`` from the CG feels more."""
    r = np.broadcast_to(np.asarray(r_m, dtype=float), omega.shape)
    out: FloatArray = np.cross(omega_dot, r) + np.cross(omega, np.cross(omega, r))
    return out


def lstsq_with_covariance(
    design: FloatArray, y: FloatArray, inflate: float = 1.0
) -> tuple[FloatArray, FloatArray, float]:
    """Least squares ``design @ x ~ y`` by QR; covariance ``s^2 inflate (A^T A)^-1``.

    The covariance comes from the triangular factor, never a normal-matrix inverse.

    Returns
    -------
    x, cov, s2
        Solution, its covariance, residual variance ``|r|^2 / (n - k)``.
    """
    q, r = np.linalg.qr(design)
    x = np.linalg.solve(r, q.T @ y)  # r is triangular and small
    res = y - design @ x
    dof = max(design.shape[0] - design.shape[1], 1)
    s2 = float(res @ res) / dof
    rinv = np.linalg.solve(r, np.eye(r.shape[0]))
    cov: FloatArray = s2 * inflate * (rinv @ rinv.T)
    return np.asarray(x, dtype=float), cov, s2


def correlation_inflation(residual: FloatArray) -> float:
    """``(1 + rho) / (1 - rho)``, ``rho`` the lag-1 autocorrelation (clipped to [0, 0.999])."""
    if residual.shape[0] < 4 or not np.any(residual):
        return 1.0
    rho = float(np.corrcoef(residual[:-1], residual[1:])[0, 1])
    rho = min(max(rho, 0.0), 0.999) if np.isfinite(rho) else 0.0
    return (1.0 + rho) / (1.0 - rho)
