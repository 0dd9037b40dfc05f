"""The EKF's prediction: the lead block's mean through the process model and the
covariance through its transition, exploiting the transition's unit rows (numba-compiled;
used by :mod:`cevkf.estimators.ekf` and the consider runs).
"""

from __future__ import annotations

import numba
import numpy as np

from cevkf.core.types import FloatArray
from cevkf.estimators.statespace import (
    KIND_NCR,
    KIND_RESET,
    imu_process_noise,
    imu_propagate,
    ncr_transition,
)


@numba.njit(cache=True)
def predict_lead(
    kind: int,
    k: int,
    x: FloatArray,
    lin: FloatArray,
    lead: int,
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
    phi: FloatArray,
    q: FloatArray,
) -> int:
    """Predict the lead block of ``x`` from epoch ``k - 1`` to ``k``, in place.

    The transition (``phi``) and process noise (``q``) are linearised at the
    lead block of ``lin`` (``x`` itself for an ordinary EKF, a nominal
    trajectory for the iterated smoother); the mean is
    ``f(lin) + phi (x - lin)``. Returns the next IMU segment hint.
    """
    dt = ep_t[k] - ep_t[k - 1]
    if kind == KIND_RESET:
        for i in range(3):
            for j in range(3):
                phi[i, j] = 0.0
                q[i, j] = 0.0
            q[i, i] = prior_var[k, i]
            x[i] = prior_mean[k, i]
        return hint
    if kind == KIND_NCR:
        ncr_transition(dt, q_flight, phi, q)
        old = x[:6].copy()
        for i in range(6):
            acc = 0.0
            for j in range(6):
                acc += phi[i, j] * old[j]
            x[i] = acc
        return hint
    xl = lin[:lead].copy()
    qbar = np.empty(6)
    hint = imu_propagate(
        xl, ep_t[k - 1], ep_t[k], seg_t, seg_u, seg_q, scales, hint, phi, qbar, True
    )
    imu_process_noise(xl, dt, qbar, q_imu, scales, q)
    d = x[:lead] - lin[:lead]
    for i in range(lead):
        acc = xl[i]
        for j in range(lead):
            acc += phi[i, j] * d[j]
        x[i] = acc
    return hint


@numba.njit(cache=True)
def _unit_rows(phi: FloatArray) -> np.ndarray:
    """Rows of ``phi`` that are rows of the identity (states the transition leaves alone)."""
    lead = phi.shape[0]
    out = np.zeros(lead, dtype=np.bool_)
    for r in range(lead):
        unit = True
        for c in range(lead):
            if phi[r, c] != (1.0 if r == c else 0.0):
                unit = False
                break
        out[r] = unit
    return out


@numba.njit(cache=True)
def phi_times(phi: FloatArray, p: FloatArray, unit: np.ndarray, out: FloatArray) -> None:
    """``out = Phi P`` for ``Phi = blockdiag(phi, I)``: only the lead rows change."""
    lead = phi.shape[0]
    n = p.shape[0]
    for r in range(n):
        if r >= lead or unit[r]:
            for c in range(n):
                out[r, c] = p[r, c]
            continue
        for c in range(n):
            acc = 0.0
            for q in range(lead):
                acc += phi[r, q] * p[q, c]
            out[r, c] = acc


@numba.njit(cache=True)
def predict_covariance_inplace(
    p: FloatArray,
    phi: FloatArray,
    q: FloatArray,
    lead: int,
    q_cal: FloatArray,
    n_taps: int,
    dt: float,
) -> None:
    """``P <- Phi P Phi^T + Q`` for ``Phi = blockdiag(phi, I)``, ``Q = blockdiag(q, dt q_cal)``.

    Only the rows (and columns) of states that ``phi`` moves change: with
    ``A = Phi P`` (those rows), ``P'[r, c] = A[r, c]`` against an unmoved state
    ``c`` and ``sum_k A[r, k] phi[c, k]`` between two moved ones; the result is
    symmetric by construction.
    """
    n = p.shape[0]
    unit = _unit_rows(phi)
    moved = np.empty(lead, dtype=np.int64)
    nm = 0
    for r in range(lead):
        if not unit[r]:
            moved[nm] = r
            nm += 1
    if nm > 0:
        a = np.empty((nm, n))
        # Row t of A as a sum of rows of P (contiguous, vectorised); every element sums
        # the same terms in the same order as a dot product per element would.
        for t in range(nm):
            r = moved[t]
            ar = a[t]
            for c in range(n):
                ar[c] = 0.0
            for k in range(lead):
                f = phi[r, k]
                if f != 0.0:
                    pk = p[k]
                    for c in range(n):
                        ar[c] += f * pk[c]
        for t in range(nm):
            r = moved[t]
            for c in range(n):
                if c < lead and not unit[c]:
                    continue
                p[r, c] = a[t, c]
                p[c, r] = a[t, c]
        for t in range(nm):
            r = moved[t]
            for t2 in range(t, nm):
                c = moved[t2]
                acc = 0.0
                for k in range(lead):
                    acc += a[t, k] * phi[c, k]
                p[r, c] = acc
                p[c, r] = acc
    for i in range(lead):
        for j in range(lead):
            p[i, j] += q[i, j]
    cal = n - 2 * n_taps  # the calibration block closes the state
    for j in range(n_taps):
        a_ = cal + j
        b_ = cal + n_taps + j
        p[a_, a_] += dt * q_cal[0]
        p[b_, b_] += dt * q_cal[1]


@numba.njit(cache=True)
def predict_covariance(
    p: FloatArray,
    phi: FloatArray,
    q: FloatArray,
    lead: int,
    q_cal: FloatArray,
    n_taps: int,
    dt: float,
    out: FloatArray,
) -> None:
    """``out = Phi P Phi^T + Q`` (see :func:`predict_covariance_inplace`), ``P`` untouched."""
    out[:, :] = p
    predict_covariance_inplace(out, phi, q, lead, q_cal, n_taps, dt)
