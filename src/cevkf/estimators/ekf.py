"""Compiled extended Kalman filter and Rauch-Tung-Striebel smoother over a sample stream.

The filter carries the state at the epoch instants (see
:mod:`cevkf.estimators.statespace`): it predicts from one epoch to the next
(exactly for the mean, through the held IMU inputs; to first order for the
covariance), then takes every pressure sample of the epoch as its own scalar
measurement, re-linearising after each, with innovation (NIS) gating, then
the a priori flight parameters of the epoch as pseudo-measurements.

Covariance updates are ``P' = P - w w^T`` with ``w = P h / sqrt(h P h + r)``:
for the optimal gain the Joseph form's matrix, exactly symmetric by
construction (see :func:`scalar_update`). Positive
definiteness is checked by a Cholesky factorisation every
``CHECK_EVERY`` epochs and at the end; a non-finite state or an indefinite
covariance stops the filter with an error code naming the epoch, so that no
NaN leaves it silently.

The kernels work on an epoch range ``[k0, k1)`` with the state passed in and
out, so that one loop serves an offline run (one call) and live replay
(a call per batch of completed epochs).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from cevkf.core.linalg import chol_lower, chol_solve, pack_upper, unpack_upper
from cevkf.core.types import FloatArray
from cevkf.estimators.ekf_predict import (
    _unit_rows,
    phi_times,
    predict_covariance,
    predict_covariance_inplace,
    predict_lead,
)
from cevkf.estimators.statespace import (
    KIND_IMU,
    KIND_RESET,
    PressureTuple,
    flight_at,
    n_linear_terms,
    segment_index,
    tap_measurement_into,
)

CHECK_EVERY = 64


KernelTuple = tuple[Any, ...]


"""Packed arguments of the loops: ``filtermodel.kernel_tuple`` (read-only inputs, grouped as
``(layout, epochs, samples, imu, pressure model, noise)``) or ``filtermodel.output_tuple``."""


STATUS_USED = 0


STATUS_UNUSABLE = 1


STATUS_GATED = 2


ERR_NONE = 0


ERR_NONFINITE = 1


ERR_INDEFINITE = 2


@numba.njit(cache=True)
def scalar_update(
    x: FloatArray,
    p: FloatArray,
    h: FloatArray,
    nu: float,
    r: float,
    gate: float,
    u: FloatArray,
    w: FloatArray,
) -> tuple[bool, float]:
    """Symmetric scalar update; returns (accepted, NIS). Rejects when NIS > gate > 0.

    ``P' = P - w w^T`` with ``u = P h``, ``S = h u + r``, ``w = u / sqrt(S)``
    (``K = u / S``), on whole rows: ``w_i w_j`` is the same number as
    ``w_j w_i``, so a symmetric ``P`` stays symmetric bit for bit. ``h`` is
    sparse (the lead block, the model states and one tap's scale and bias):
    only its non-zero entries are visited.

    Notes
    -----
    With the optimal gain the Joseph form ``(I - K h)P(I - K h)^T + K r K^T``
    is this same matrix. Expanded for a scalar (``P - K u^T - u K^T + S K
    K^T``, what this function computed before) it is the same number reached
    through more roundings (``P - 2a + a`` for ``a = u_i u_j / S``), so it
    kept none of the Joseph form's insensitivity to gain errors, which needs
    the product form (``O(n^3)`` a sample). One fused multiply-subtract per
    element instead of five operations; positive definiteness is still
    checked by :func:`store_epoch`.
    """
    n = x.shape[0]
    # u = P h as a sum of rows of P (P is symmetric: row j is column j): every u[i] sums
    # the same terms in the same order as a dot product per row, but the n sums are
    # independent and each step reads a contiguous row (vectorised).
    for i in range(n):
        u[i] = 0.0
    for j in range(n):
        hj = h[j]
        if hj == 0.0:
            continue
        row = p[j]
        for i in range(n):
            u[i] += row[i] * hj
    s0 = 0.0
    for j in range(n):
        if h[j] != 0.0:
            s0 += h[j] * u[j]
    s = s0 + r
    if not s > 0.0:
        # No positive innovation variance (an indefinite P, or an exact reading of an exact
        # state): the state is marked non-finite, and store_epoch stops the filter there
        # with the epoch named, instead of a division by zero.
        x[0] = np.nan
        return False, np.nan
    nis = nu * nu / s
    if gate > 0.0 and nis > gate:
        return False, nis
    g = nu / s
    root = np.sqrt(s)
    for i in range(n):
        x[i] += u[i] * g
        w[i] = u[i] / root
    for i in range(n):
        wi = w[i]
        row = p[i]
        for j in range(n):
            row[j] -= wi * w[j]
    return True, nis


_Meas = tuple[
    FloatArray, FloatArray, FloatArray, FloatArray, np.ndarray, FloatArray, np.ndarray,
    FloatArray, PressureTuple, int,
]  # fmt: skip


"""``(ep_t, ep_pinf, ep_a, s_t, s_tap, s_val, s_ok, r_var, pressure model, cal)``."""


@numba.njit(cache=True)
def sample_reading(
    kind: int,
    k: int,
    i: int,
    x: FloatArray,
    lead: int,
    n_taps: int,
    scales: bool,
    meas: _Meas,
    u6: FloatArray,
    h: FloatArray,
    want_jac: bool,
    jac: FloatArray,
    d_eps: FloatArray,
) -> float:
    """Predicted reading of sample ``i`` of epoch ``k`` at state ``x``; gradient in ``h``.

    ``jac`` (3, lead) and ``d_eps`` are scratch (:func:`scratch`)."""
    ep_t, ep_pinf, ep_a, s_t, s_tap, _, _, _, pm, cal = meas
    return tap_measurement_into(kind, x, lead, cal, n_taps, s_tap[i], s_t[i] - ep_t[k], u6,
                                ep_a[k], ep_pinf[k], scales, pm, h, want_jac, jac,
                                d_eps)  # fmt: skip


@numba.njit(cache=True)
def scratch(lead: int, meas: _Meas) -> tuple[FloatArray, FloatArray]:
    """Scratch of :func:`sample_reading`: ``jac`` (3, lead) and ``d_eps``
    (:func:`~cevkf.estimators.statespace.n_linear_terms`,)."""
    return np.empty((3, lead)), np.empty(n_linear_terms(meas[8]))


# Samples whose post-fit residual variance is below this fraction of their noise
# variance (leverage above 0.95) are not tested.
LEVERAGE_FLOOR = 0.05


@numba.njit(cache=True)
def exclude_worst(
    kind: int,
    k: int,
    a0: int,
    x: FloatArray,
    p: FloatArray,
    lead: int,
    n_taps: int,
    scales: bool,
    meas: _Meas,
    u6: FloatArray,
    excluded: np.ndarray,
    gate: float,
    s_nis: FloatArray,
    h: FloatArray,
    hbuf: FloatArray,
    have_h: bool,
) -> bool:
    """Post-fit outlier test of epoch ``k`` (samples ``a0 ..``); excludes the worst beyond ``gate``.

    Each sample's statistic is its post-fit residual over that residual's
    variance, ``t_i = (y_i - h_i(x+))^2 / (r_i - h_i P+ h_i^T)``: the deleted
    residual, chi-square with one degree of freedom, equal to the sample's
    innovation given all the others. Unlike the NIS against the prediction it
    does not depend on how wide the prediction is, so a corrupt word is caught
    even in an epoch that starts almost uninformed, and it is evaluated at the
    posterior, where the linearisation is good. At most a third of an epoch's
    samples are excluded (more is a failing prediction, not outliers).
    Returns True when a sample was newly excluded; its statistic goes to
    ``s_nis``. With ``have_h`` the gradients are taken from ``hbuf`` (row ``c``
    for sample ``a0 + c``, those of the last update: the posterior's to first
    order) instead of being evaluated again.
    """
    s_tap, s_val, s_ok, r_var = meas[4], meas[5], meas[6], meas[7]
    n = x.shape[0]
    sj, se = scratch(lead, meas)
    worst = -1
    wval = gate
    n_used = 0
    n_excl = 0
    for c in range(excluded.shape[0]):
        i = a0 + c
        if not s_ok[i]:
            continue
        if excluded[c]:
            n_excl += 1
            continue
        n_used += 1
        if have_h:
            hv = sample_reading(kind, k, i, x, lead, n_taps, scales, meas, u6, h, False, sj, se)
            hr = hbuf[c]
        else:
            hv = sample_reading(kind, k, i, x, lead, n_taps, scales, meas, u6, h, True, sj, se)
            hr = h
        lev = 0.0
        for r in range(n):
            if hr[r] == 0.0:
                continue
            acc = 0.0
            for q in range(n):
                if hr[q] != 0.0:
                    acc += p[r, q] * hr[q]
            lev += hr[r] * acc
        var = r_var[s_tap[i]] - lev
        # A sample of leverage near one fits itself: its deleted residual is ill-conditioned
        # (and, for the UKF, whose posterior is not the linear one, can even be negative).
        if not var > LEVERAGE_FLOOR * r_var[s_tap[i]]:
            continue
        t = (s_val[i] - hv) ** 2 / var
        if t > wval:
            wval = t
            worst = c
    if worst < 0 or 3 * (n_excl + 1) > n_used + n_excl:
        return False
    excluded[worst] = True
    s_nis[a0 + worst] = wval
    return True


# After a tight prediction a sample whose sequential NIS exceeds this multiple of the gate
# is excluded at once (a gross error: 10 sigma at the default gate of 25).
GROSS_FACTOR = 4.0


# After a tight prediction the post-fit test runs only when some sequential NIS of the
# epoch exceeds this fraction of the gate.
QUICK_PASS = 0.5


@numba.njit(cache=True)
def _max_used_nis(s_nis: FloatArray, s_ok: np.ndarray, excluded: np.ndarray, a0: int) -> float:
    """Largest NIS of the epoch's samples used in the update."""
    out = 0.0
    for c in range(excluded.shape[0]):
        i = a0 + c
        if s_ok[i] and not excluded[c] and s_nis[i] > out:
            out = s_nis[i]
    return out


@numba.njit(cache=True)
def _ekf_epoch(
    kind: int,
    k: int,
    a0: int,
    x: FloatArray,
    p: FloatArray,
    nominal: FloatArray,
    use_nominal: bool,
    lead: int,
    n_taps: int,
    scales: bool,
    meas: _Meas,
    prior_mean: FloatArray,
    prior_var: FloatArray,
    u6: FloatArray,
    excluded: np.ndarray,
    s_nis: FloatArray,
    h: FloatArray,
    u: FloatArray,
    kg: FloatArray,
    jac: FloatArray,
    hbuf: FloatArray,
    gross: float = 0.0,
) -> tuple[float, int]:
    """Sequential scalar updates of epoch ``k`` with its usable, non-excluded samples.

    Then the epoch's finite a priori flight parameters as pseudo-measurements.
    Returns the sum of the taps' NIS and the number of tap samples used. With
    ``gross > 0`` a sample whose sequential NIS (its innovation against the
    prediction and the epoch's samples before it) exceeds ``gross`` is excluded
    before it updates anything: a corrupt word far outside a tight prediction
    would otherwise move the state so far in one update that the post-fit test,
    linearised there, no longer tells it from the good samples.
    """
    s_val, s_ok, r_var, s_tap = meas[5], meas[6], meas[7], meas[4]
    n = x.shape[0]
    sj, se = scratch(lead, meas)
    nis_sum = 0.0
    m = 0
    for c in range(excluded.shape[0]):
        i = a0 + c
        if not s_ok[i] or excluded[c]:
            continue
        xlin = nominal[k] if use_nominal else x
        hv = sample_reading(kind, k, i, xlin, lead, n_taps, scales, meas, u6, h, True, sj, se)
        if use_nominal:
            for q in range(n):
                hv += h[q] * (x[q] - xlin[q])
        hbuf[c] = h
        used, nis = scalar_update(x, p, h, s_val[i] - hv, r_var[s_tap[i]], gross, u, kg)
        s_nis[i] = nis
        if not used and nis > gross > 0.0:
            excluded[c] = True
            continue
        nis_sum += nis
        m += 1
    if kind == KIND_RESET:
        return nis_sum, m
    ep_a = meas[2]
    for c in range(3):
        var = prior_var[k, c]
        if not np.isfinite(var):
            continue
        xlin = nominal[k] if use_nominal else x
        fl = flight_at(kind, xlin[:lead], 0.0, u6, ep_a[k], scales, jac)
        hv = fl[c]
        for q in range(n):
            h[q] = 0.0
        for q in range(lead):
            h[q] = jac[c, q]
        if use_nominal:
            for q in range(lead):
                hv += h[q] * (x[q] - xlin[q])
        # Not counted in the NIS: a per-epoch share of a radar fix is not an independent
        # measurement of the epoch (its sigma is inflated to count once per fix).
        scalar_update(x, p, h, prior_mean[k, c] - hv, var, 0.0, u, kg)
    return nis_sum, m


@numba.njit(cache=True)
def store_epoch(
    k: int,
    k0: int,
    k1: int,
    ko: int,
    x: FloatArray,
    p: FloatArray,
    out_x: FloatArray,
    out_p: FloatArray,
    p_keep: np.ndarray,
    chol: FloatArray,
    state: np.ndarray,
    hint: int,
) -> bool:
    """Store epoch ``k``'s posterior (row ``k - ko``; its covariance only where ``p_keep`` is
    true, when given) and check it.

    A non-finite state or a non-positive variance, or a failed Cholesky
    factorisation (every :data:`CHECK_EVERY` epochs and at the block's end),
    sets the error code and epoch in ``state`` and returns False: no NaN
    leaves the filter silently.
    """
    out_x[k - ko] = x
    if p_keep.shape[0] == 0 or p_keep[k - ko]:
        pack_upper(p, out_p[k - ko])
    for i in range(x.shape[0]):
        if not (np.isfinite(x[i]) and p[i, i] > 0.0):
            state[0] = hint
            state[1] = ERR_NONFINITE
            state[2] = k
            return False
    check = (k - k0) % CHECK_EVERY == CHECK_EVERY - 1 or k == k1 - 1
    if check and not chol_lower(p, chol):
        state[0] = hint
        state[1] = ERR_INDEFINITE
        state[2] = k
        return False
    return True


@numba.njit(cache=True)
def ekf_run(
    k0: int,
    k1: int,
    x: FloatArray,
    p: FloatArray,
    inp: KernelTuple,
    nominal: FloatArray,
    outs: KernelTuple,
    state: np.ndarray,
) -> None:
    """Run the EKF over epochs ``k0 .. k1 - 1``.

    ``x, p`` hold the posterior of epoch ``k0 - 1`` on entry (the prior of
    epoch 0 before its data when ``k0 = 0``) and of epoch ``k1 - 1`` on exit.
    ``nominal`` (K, n) is the linearisation trajectory of the iterated
    smoother, or an empty (0, n) array for an ordinary EKF. ``state`` (4,)
    int64 carries the IMU segment hint, the error code and the epoch of the
    error across calls, and the epoch ``ko`` of the first row of the epoch
    outputs: they are written to rows ``k - ko`` for epochs ``k0 .. k1 - 1``
    (``ko = 0`` offline; ``k0`` for one block of a live stream). The sample
    outputs are indexed by sample.
    """
    lay, epochs, samples, imu_in, pmod, noise = inp
    kind, lead, n_taps, scales, cal = lay
    ep_t, ep_first, ep_pinf, ep_a, prior_mean, prior_var = epochs
    s_t, s_tap, s_val, s_ok, r_var = samples
    seg_t, seg_u, seg_q = imu_in
    pm = pmod
    q_flight, q_imu, q_cal, gate = noise
    out_x, out_p, out_xpred, out_f, out_q, s_nis, s_status, ep_nis, ep_m, p_keep = outs
    # Lean outputs (live): no predictions or transitions kept.
    keep_f = out_f.shape[0] > 0
    keep_xpred = out_xpred.shape[0] > 0
    n = x.shape[0]
    use_nominal = nominal.shape[0] > 0
    h = np.zeros(n)
    u = np.empty(n)
    kg = np.empty(n)
    phi = np.zeros((lead, lead))
    q = np.zeros((lead, lead))
    jac = np.empty((3, lead))
    chol = np.empty((n, n))
    u6 = np.zeros(6)
    hbuf = np.zeros((16, n))
    x_pred = np.empty(n)
    p_pred = np.empty((n, n))
    hint = state[0]
    ko = state[3]  # epoch of the first output row (a block of a live stream)
    # The updates keep P exactly symmetric only if it is on entry (a prior built by matrix
    # products need not be): take its upper triangle.
    for i in range(n):
        for j in range(i + 1, n):
            p[j, i] = p[i, j]
    for k in range(k0, k1):
        if k > 0:
            lin = nominal[k - 1] if use_nominal else x
            hint = predict_lead(
                kind,
                k,
                x,
                lin,
                lead,
                scales,
                ep_t,
                prior_mean,
                prior_var,
                seg_t,
                seg_u,
                seg_q,
                hint,
                q_flight,
                q_imu,
                phi,
                q,
            )
            predict_covariance_inplace(p, phi, q, lead, q_cal, n_taps, ep_t[k] - ep_t[k - 1])
            if keep_f:
                out_f[k - ko] = phi
                out_q[k - ko] = q
        if keep_xpred:
            out_xpred[k - ko] = x
        if kind == KIND_IMU:
            hint = segment_index(seg_t, ep_t[k], hint)
            u6[:] = seg_u[hint]
        a0, a1 = ep_first[k], ep_first[k + 1]
        meas = (ep_t, ep_pinf, ep_a, s_t, s_tap, s_val, s_ok, r_var, pm, cal)
        excluded = np.zeros(a1 - a0, dtype=np.bool_)
        if hbuf.shape[0] < a1 - a0:
            hbuf = np.zeros((a1 - a0, n))
        x_pred[:] = x
        p_pred[:, :] = p
        # After a tight prediction the gradients of the last update serve the post-fit
        # test, and the test is needed only if some innovation was already large (a
        # deleted residual then exceeds the sequential NIS little); after a wide start
        # (first epoch, reset model) or about a nominal trajectory it always runs, with
        # gradients evaluated afresh at the posterior.
        tight = k > 0 and kind != KIND_RESET and not use_nominal
        while True:
            nis_sum, m = _ekf_epoch(kind, k, a0, x, p, nominal, use_nominal, lead, n_taps, scales,
                                    meas, prior_mean, prior_var, u6, excluded, s_nis, h, u, kg,
                                    jac, hbuf, GROSS_FACTOR * gate if tight else 0.0)  # fmt: skip
            if gate <= 0.0:
                break
            if tight and _max_used_nis(s_nis, s_ok, excluded, a0) <= QUICK_PASS * gate:
                break
            if not exclude_worst(kind, k, a0, x, p, lead, n_taps, scales, meas, u6,
                                 excluded, gate, s_nis, h, hbuf, tight):  # fmt: skip
                break
            x[:] = x_pred
            p[:, :] = p_pred
        for i in range(a0, a1):
            if not s_ok[i]:
                s_status[i] = STATUS_UNUSABLE
                s_nis[i] = np.nan
            elif excluded[i - a0]:
                s_status[i] = STATUS_GATED
            else:
                s_status[i] = STATUS_USED
        ep_nis[k - ko] = nis_sum
        ep_m[k - ko] = m
        if not store_epoch(k, k0, k1, ko, x, p, out_x, out_p, p_keep, chol, state, hint):
            return
    state[0] = hint


@numba.njit(cache=True)
def rts_run(
    lead: int,
    n_taps: int,
    ep_t: FloatArray,
    out_x: FloatArray,
    out_p: FloatArray,
    out_xpred: FloatArray,
    out_f: FloatArray,
    out_q: FloatArray,
    q_cal: FloatArray,
    xs: FloatArray,
    ps_head: FloatArray,
    ps_first: FloatArray,
    ps_last: FloatArray,
    state: np.ndarray,
    ps_full: FloatArray,
) -> None:
    """Rauch-Tung-Striebel pass over the stored EKF outputs.

    Writes the smoothed means ``xs`` (K, n), the leading blocks of the smoothed
    covariances ``ps_head`` (K, H, H; H = the lead and model states), the full
    smoothed covariance at the first and last epochs, and, when ``ps_full`` has
    rows (K, n (n + 1) / 2), every epoch's full smoothed covariance packed (the
    iterated unscented smoother regresses over them). ``state[1:3]`` receive an
    error code and epoch if a predicted covariance is not positive definite.
    """
    kk, n = out_x.shape
    pk = np.empty((n, n))
    pnext = np.empty((n, n))
    ppred = np.empty((n, n))
    chol = np.empty((n, n))
    unpack_upper(out_p[kk - 1], pnext)
    xs[kk - 1] = out_x[kk - 1]
    hd = ps_head.shape[1]  # the lead and model states
    ps_head[kk - 1] = pnext[:hd, :hd]
    ps_last[:, :] = pnext
    full = ps_full.shape[0] > 0
    if full:
        pack_upper(pnext, ps_full[kk - 1])
    for k in range(kk - 2, -1, -1):
        unpack_upper(out_p[k], pk)
        phi = out_f[k + 1]
        predict_covariance(pk, phi, out_q[k + 1], lead, q_cal, n_taps, ep_t[k + 1] - ep_t[k], ppred)
        if not chol_lower(ppred, chol):
            state[1] = ERR_INDEFINITE
            state[2] = k + 1
            return
        # C = P_k Phi^T; G = C Ppred^-1, from Ppred G^T = C^T.
        gt = np.empty((n, n))
        phi_times(phi, pk, _unit_rows(phi), gt)  # C^T = Phi P_k
        chol_solve(chol, gt)
        g = gt.T.copy()
        dx = xs[k + 1] - out_xpred[k + 1]
        xs[k] = out_x[k] + g @ dx
        dp = pnext - ppred
        new = pk + g @ dp @ gt
        for i in range(n):
            for j in range(i + 1, n):
                v = 0.5 * (new[i, j] + new[j, i])
                new[i, j] = v
                new[j, i] = v
        ps_head[k] = new[:hd, :hd]
        if full:
            pack_upper(new, ps_full[k])
        pnext[:, :] = new
    ps_first[:, :] = pnext


@numba.njit(cache=True)
def sample_residuals(
    kind: int,
    lead: int,
    n_taps: int,
    scales: bool,
    meas: _Meas,
    ep_first: np.ndarray,
    seg_t: FloatArray,
    seg_u: FloatArray,
    x: FloatArray,
    out: FloatArray,
) -> None:
    """Reading minus prediction (Pa) of every usable sample from the per-epoch states ``x``."""
    ep_t, s_val, s_ok = meas[0], meas[5], meas[6]
    h = np.zeros(x.shape[1])
    sj, se = scratch(lead, meas)
    u6 = np.zeros(6)
    hint = 0
    for k in range(ep_first.shape[0] - 1):
        if kind == KIND_IMU:
            hint = segment_index(seg_t, ep_t[k], hint)
            u6[:] = seg_u[hint]
        for i in range(ep_first[k], ep_first[k + 1]):
            if not s_ok[i]:
                out[i] = np.nan
                continue
            out[i] = s_val[i] - sample_reading(
                kind, k, i, x[k], lead, n_taps, scales, meas, u6, h, False, sj, se
            )
