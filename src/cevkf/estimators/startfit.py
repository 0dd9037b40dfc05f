"""Compiled Levenberg-Marquardt fit of one epoch's flight condition, from several starts.

The sequential filters start from the least-squares ``(M, alpha, beta)`` of
their first epoch (:func:`cevkf.estimators.sequential.fit_epoch`). The
pressure model is not convex in the flow angles, so the fit is made from
several starts and the best one kept; each start is an independent
Levenberg-Marquardt iteration on the three parameters, with the per-tap
pressures and their partials of :func:`cevkf.core.cpseries.tap_pressure_one`
(the filters' own fast path). Compiled, a start costs microseconds: the
vectorised numpy version was the largest part of a live filter's start
(3 ms of its 5).
"""

from __future__ import annotations

import numba
import numpy as np

from cevkf.core.cpseries import tap_pressure_one
from cevkf.core.linalg import chol_lower, chol_solve
from cevkf.core.types import FloatArray

MAX_ITERATIONS = 60
STEP_TOL = 1e-10  # relative step below which a start has converged
MIN_MACH = 0.05


# The flow-angle starts of a fit from nothing (the pressure model is not convex in the
# flow angles): total angle of attack 0, then 10, 20 and 30 degrees in eight wind
# directions, as (alpha, beta) rad. The filters' first epoch (initial.fit_epoch) and the
# EKF's update after a wide prediction (ekf._iterated_epoch) start from these.
START_TOTAL_DEG = (10.0, 20.0, 30.0)
START_DIRECTIONS = 8


def _start_angles() -> FloatArray:
    starts = [(0.0, 0.0)]
    for at_deg in START_TOTAL_DEG:
        for cw_deg in range(0, 360, 360 // START_DIRECTIONS):
            at, cw = np.radians(at_deg), np.radians(cw_deg)
            starts.append(
                (float(np.arctan2(np.sin(at) * np.sin(cw), np.cos(at))),
                 float(np.arcsin(np.sin(at) * np.cos(cw))))
            )  # fmt: skip
    return np.array(starts)


START_ANGLES = _start_angles()


SeriesTuple = tuple[FloatArray, FloatArray, FloatArray, FloatArray, float]
"""``(knots, poly, cos_phi, sin_phi, gamma)``: the bound seven-term model."""


@numba.njit(cache=True)
def _residuals(
    z: FloatArray,
    series: SeriesTuple,
    taps: np.ndarray,
    y: FloatArray,
    sig: FloatArray,
    p_inf_pa: float,
    r: FloatArray,
    jac: FloatArray,
) -> float:
    """Normalised residuals ``(P_j(z) - y) / sigma`` and their Jacobian (m, 3); the cost."""
    knots, poly, cos_phi, sin_phi, gamma = series
    cost = 0.0
    for i in range(taps.shape[0]):
        p, dm, da, db = tap_pressure_one(
            knots, poly, cos_phi, sin_phi, taps[i], z[0], z[1], z[2], p_inf_pa, gamma
        )
        r[i] = (p - y[i]) / sig[i]
        jac[i, 0] = dm / sig[i]
        jac[i, 1] = da / sig[i]
        jac[i, 2] = db / sig[i]
        cost += r[i] * r[i]
    return cost


@numba.njit(cache=True)
def fit_starts(
    z0: FloatArray,
    knots: FloatArray,
    poly: FloatArray,
    cos_phi: FloatArray,
    sin_phi: FloatArray,
    gamma: float,
    taps: np.ndarray,
    y: FloatArray,
    sig: FloatArray,
    p_inf_pa: float,
) -> tuple[FloatArray, FloatArray]:
    """Levenberg-Marquardt from every start ``z0`` (S, 3) of ``(M, alpha, beta)``.

    Parameters
    ----------
    z0 : ndarray (S, 3)
        Starts: Mach, alpha (rad), beta (rad).
    knots, poly, cos_phi, sin_phi, gamma
        The bound seven-term model (:class:`cevkf.core.cpseries.MachSplines`
        arrays, the taps' clock angle cosines and sines) and the ratio of
        specific heats.
    taps : ndarray (m,) int
        Tap of every reading.
    y, sig : ndarray (m,)
        Readings with the calibration removed (Pa) and their noise sigma (Pa).
    p_inf_pa : float
        Ambient static pressure (Pa).

    Returns
    -------
    z : ndarray (S, 3)
        Each start's fit.
    cost : ndarray (S,)
        Its sum of squared normalised residuals.

    Notes
    -----
    Damping ``J^T J + lambda diag(J^T J)``, ``lambda`` from 1e-3, divided by
    3 (not below 1e-9) after an accepted step and multiplied by 10 after a
    rejected one or an indefinite system; Mach kept at or above 0.05; a start
    stops when a solved step is below ``1e-10 (1 + |z|)`` in every
    parameter, or after 60 iterations.
    """
    series = (knots, poly, cos_phi, sin_phi, gamma)
    ns = z0.shape[0]
    m = taps.shape[0]
    z_out = np.empty((ns, 3))
    cost_out = np.empty(ns)
    r = np.empty(m)
    jac = np.empty((m, 3))
    r_t = np.empty(m)
    jac_t = np.empty((m, 3))
    jtj = np.empty((3, 3))
    damped = np.empty((3, 3))
    chol = np.empty((3, 3))
    step = np.empty((3, 1))  # -J^T r, solved in place for the step
    z = np.empty(3)
    trial = np.empty(3)
    for s in range(ns):
        z[:] = z0[s]
        cost = _residuals(z, series, taps, y, sig, p_inf_pa, r, jac)
        lam = 1e-3
        for _ in range(MAX_ITERATIONS):
            for a in range(3):
                acc = 0.0
                for i in range(m):
                    acc += jac[i, a] * r[i]
                step[a, 0] = -acc
                for b in range(a, 3):
                    acc = 0.0
                    for i in range(m):
                        acc += jac[i, a] * jac[i, b]
                    jtj[a, b] = acc
                    jtj[b, a] = acc
            for a in range(3):
                for b in range(3):
                    damped[a, b] = jtj[a, b]
                damped[a, a] += lam * jtj[a, a]
            if not chol_lower(damped, chol):
                lam *= 10.0
                continue
            chol_solve(chol, step)
            for a in range(3):
                trial[a] = z[a] + step[a, 0]
            trial[0] = max(trial[0], MIN_MACH)
            cost_t = _residuals(trial, series, taps, y, sig, p_inf_pa, r_t, jac_t)
            if cost_t < cost:
                z[:] = trial
                r[:] = r_t
                jac[:, :] = jac_t
                cost = cost_t
                lam = max(lam / 3.0, 1e-9)
            else:
                lam *= 10.0
            done = True
            for a in range(3):
                if abs(step[a, 0]) > STEP_TOL * (1.0 + abs(z[a])):
                    done = False
            if done:
                break
        z_out[s] = z
        cost_out[s] = cost
    return z_out, cost_out
