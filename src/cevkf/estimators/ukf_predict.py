"""The UKF's prediction: the scaled sigma points and their weights, the points through the
process model (only those that move the lead block), and the predicted moments with the
process noise (numba-compiled; used by :mod:`cevkf.estimators.ukf`).
"""

from __future__ import annotations

import numba
import numpy as np

from cevkf.core.linalg import chol_lower
from cevkf.core.types import FloatArray
from cevkf.estimators.statespace import (
    KIND_IMU,
    KIND_NCR,
    KIND_RESET,
    imu_apply_steps,
    imu_process_noise,
    imu_propagate,
    imu_step_inputs,
    imu_steps,
    ncr_transition,
)


@numba.njit(cache=True)
def merwe_weights(
    n: int, alpha: float, beta: float, kappa: float
) -> tuple[FloatArray, FloatArray, float]:
    """Mean and covariance weights (2n + 1,) and the spread ``sqrt(n + lambda)``."""
    lam = alpha * alpha * (n + kappa) - n
    c = 0.5 / (n + lam)
    wm = np.full(2 * n + 1, c)
    wc = np.full(2 * n + 1, c)
    wm[0] = lam / (n + lam)
    wc[0] = lam / (n + lam) + (1.0 - alpha * alpha + beta)
    return wm, wc, np.sqrt(n + lam)


@numba.njit(cache=True)
def sigma_points(
    x: FloatArray, p: FloatArray, spread: float, chol: FloatArray, out: FloatArray
) -> bool:
    """Merwe sigma points (2n + 1, n) of ``(x, P)`` into ``out``; False if ``P`` is not PD."""
    n = x.shape[0]
    if not chol_lower(p, chol):
        return False
    for j in range(n):
        out[0, j] = x[j]
    for i in range(n):
        for j in range(n):
            d = spread * chol[j, i]
            out[1 + i, j] = x[j] + d
            out[1 + n + i, j] = x[j] - d
    return True


@numba.njit(cache=True, inline="always")
def _moves_lead(i: int, n: int, lead: int) -> bool:
    """Whether sigma point ``i`` differs from the mean in the lead block."""
    if i == 0:
        return True
    return (i - 1) % n < lead


@numba.njit(cache=True)
def _propagate_points(
    kind: int,
    k: int,
    sig: FloatArray,
    lead: int,
    scales: bool,
    ep_t: FloatArray,
    prior_mean: FloatArray,
    seg_t: FloatArray,
    seg_u: FloatArray,
    seg_q: FloatArray,
    hint: int,
    q_flight: FloatArray,
    phi: FloatArray,
    qbar: FloatArray,
    lin: FloatArray,
) -> int:
    """Process model from epoch ``k - 1`` to ``k`` on every sigma point, in place.

    ``lin`` (L,) or empty: with a linearisation point, the IMU-aided model is
    replaced by its linearisation there, ``f(lin) + Phi (x - lin)``, and the
    process noise is taken there (``qbar``); otherwise at sigma point 0.
    """
    m, n = sig.shape
    dt = ep_t[k] - ep_t[k - 1]
    if kind == KIND_RESET:
        for i in range(m):
            for c in range(3):
                sig[i, c] = prior_mean[k, c]
        return hint
    if kind == KIND_NCR:
        tmp = np.empty(6)
        qq = np.empty((6, 6))
        ncr_transition(dt, q_flight, phi, qq)
        for i in range(m):
            if not _moves_lead(i, n, lead):
                sig[i, :6] = sig[0, :6]
                continue
            for r in range(6):
                acc = 0.0
                for c in range(6):
                    acc += phi[r, c] * sig[i, c]
                tmp[r] = acc
            sig[i, :6] = tmp
        return hint
    next_hint = hint
    if lin.shape[0] > 0:
        fl = lin.copy()
        next_hint = imu_propagate(
            fl, ep_t[k - 1], ep_t[k], seg_t, seg_u, seg_q, scales, hint, phi, qbar, True
        )
        dev = np.empty(lead)
        for i in range(m):
            for c in range(lead):
                dev[c] = sig[i, c] - lin[c]
            for r in range(lead):
                acc = fl[r]
                for c in range(lead):
                    acc += phi[r, c] * dev[c]
                sig[i, r] = acc
        return next_hint
    # The inputs over the interval do not depend on the state: averaged once, applied to
    # every point (imu_propagate's numbers, without walking the segments for each point).
    n_steps = imu_steps(ep_t[k - 1], ep_t[k])
    ubar = np.empty((n_steps, 6))
    dur = np.empty(n_steps)
    next_hint = imu_step_inputs(ep_t[k - 1], ep_t[k], seg_t, seg_u, seg_q, hint, ubar, dur, qbar)
    for i in range(m):
        if not _moves_lead(i, n, lead):
            sig[i, :lead] = sig[0, :lead]
            continue
        xl = sig[i, :lead].copy()
        imu_apply_steps(xl, ubar, dur, scales)
        sig[i, :lead] = xl
    return next_hint


@numba.njit(cache=True)
def _process_noise(
    kind: int,
    k: int,
    centre: FloatArray,
    lead: int,
    scales: bool,
    ep_t: FloatArray,
    prior_var: FloatArray,
    q_flight: FloatArray,
    q_imu: FloatArray,
    qbar: FloatArray,
    out: FloatArray,
) -> None:
    """Lead-block process noise into epoch ``k`` (IMU model: at ``centre``, propagated)."""
    dt = ep_t[k] - ep_t[k - 1]
    if kind == KIND_RESET:
        for i in range(3):
            for j in range(3):
                out[i, j] = 0.0
            out[i, i] = prior_var[k, i]
    elif kind == KIND_NCR:
        phi = np.empty((6, 6))
        ncr_transition(dt, q_flight, phi, out)
    else:
        imu_process_noise(centre[:lead], dt, qbar, q_imu, scales, out)


@numba.njit(cache=True)
def _kept(keep: np.ndarray) -> np.ndarray:
    """Indices of the ``True`` entries of ``keep``, in order."""
    mk = 0
    for q in range(keep.shape[0]):
        if keep[q]:
            mk += 1
    idx = np.empty(mk, dtype=np.int64)
    c = 0
    for q in range(keep.shape[0]):
        if keep[q]:
            idx[c] = q
            c += 1
    return idx


@numba.njit(cache=True)
def _moments(
    sig: FloatArray, wm: FloatArray, wc: FloatArray, mean: FloatArray, cov: FloatArray
) -> None:
    """Weighted mean and covariance of sigma points (no noise added)."""
    m, n = sig.shape
    for j in range(n):
        acc = 0.0
        for i in range(m):
            acc += wm[i] * sig[i, j]
        mean[j] = acc
    dev = np.empty((m, n))
    for i in range(m):
        for j in range(n):
            dev[i, j] = sig[i, j] - mean[j]
    # Point by point into the upper triangle: every element sums the same terms in the same
    # order as a sum over the points per element would, but the sums are independent and
    # run along contiguous rows (no chain of dependent additions).
    for a in range(n):
        for b in range(a, n):
            cov[a, b] = 0.0
    for i in range(m):
        w = wc[i]
        for a in range(n):
            wa = w * dev[i, a]
            for b in range(a, n):
                cov[a, b] += wa * dev[i, b]
    for a in range(n):
        for b in range(a + 1, n):
            cov[b, a] = cov[a, b]


@numba.njit(cache=True)
def _add_noise(
    p: FloatArray, q: FloatArray, lead: int, n_taps: int, dt: float, q_cal: FloatArray
) -> None:
    for i in range(lead):
        for j in range(lead):
            p[i, j] += q[i, j]
    cal = p.shape[0] - 2 * n_taps  # the calibration block closes the state
    for j in range(n_taps):
        p[cal + j, cal + j] += dt * q_cal[0]
        p[cal + n_taps + j, cal + n_taps + j] += dt * q_cal[1]


@numba.njit(cache=True)
def ukf_predict(
    kind: int,
    k: int,
    x: FloatArray,
    p: FloatArray,
    lead: int,
    n_taps: int,
    scales: bool,
    ep_t: FloatArray,
    prior_mean: FloatArray,
    prior_var: FloatArray,
    seg_t: FloatArray,
    seg_u: FloatArray,
    seg_q: FloatArray,
    hint: int,
    q_flight: FloatArray,
    q_imu: FloatArray,
    q_cal: FloatArray,
    wm: FloatArray,
    wc: FloatArray,
    spread: float,
    sig: FloatArray,
    chol: FloatArray,
    qlead: FloatArray,
    lin: FloatArray,
) -> tuple[int, bool]:
    """Unscented prediction of ``(x, P)`` from epoch ``k - 1`` to ``k``, in place.

    On return ``sig`` holds the propagated sigma points of the filtered
    moments (what the smoother's cross-covariance needs) and ``qlead`` the
    lead block's process noise. Returns the IMU segment hint and success.
    """
    if not sigma_points(x, p, spread, chol, sig):
        return hint, False
    phi = np.empty((lead, lead))
    qbar = np.zeros(6)
    hint = _propagate_points(
        kind,
        k,
        sig,
        lead,
        scales,
        ep_t,
        prior_mean,
        seg_t,
        seg_u,
        seg_q,
        hint,
        q_flight,
        phi,
        qbar,
        lin,
    )
    centre = sig[0].copy()
    if lin.shape[0] > 0 and kind == KIND_IMU:
        centre[:lead] = lin
        imu_propagate(
            centre[:lead], ep_t[k - 1], ep_t[k], seg_t, seg_u, seg_q, scales, hint, phi, qbar, False
        )
    _moments(sig, wm, wc, x, p)
    _process_noise(kind, k, centre, lead, scales, ep_t, prior_var, q_flight, q_imu, qbar, qlead)
    _add_noise(p, qlead, lead, n_taps, ep_t[k] - ep_t[k - 1], q_cal)
    return hint, True
