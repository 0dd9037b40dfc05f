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
from cevkf.estimators.startfit import START_ANGLES
from cevkf.estimators.statespace import (
    KIND_IMU,
    KIND_NCR,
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


# A pressure-only prediction whose alpha or beta sigma exceeds this (rad) is wide: after
# a gap in the record the flight is barely known, and one epoch's taps must find it.
WIDE_SIGMA_RAD = 0.1


@numba.njit(cache=True)
def wide_prediction(kind: int, p: FloatArray) -> bool:
    """Whether a prediction leaves the flow angles barely known (``ncr`` only: its lead
    block holds alpha and beta at 1 and 2)."""
    return kind == KIND_NCR and max(p[1, 1], p[2, 2]) > WIDE_SIGMA_RAD**2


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
    lin: FloatArray,
    use_lin: bool,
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

    With ``use_lin`` every reading is linearised at ``lin`` (a nominal trajectory's
    epoch, or an iterate of :func:`_iterated_epoch`): the result is then the exact
    minimum of the linearised problem; otherwise at the running state.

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
        xlin = lin if use_lin else x
        hv = sample_reading(kind, k, i, xlin, lead, n_taps, scales, meas, u6, h, True, sj, se)
        if use_lin:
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
        xlin = lin if use_lin else x
        fl = flight_at(kind, xlin[:lead], 0.0, u6, ep_a[k], scales, jac)
        hv = fl[c]
        for q in range(n):
            h[q] = 0.0
        for q in range(lead):
            h[q] = jac[c, q]
        if use_lin:
            for q in range(lead):
                hv += h[q] * (x[q] - xlin[q])
        # Not counted in the NIS: a per-epoch share of a radar fix is not an independent
        # measurement of the epoch (its sigma is inflated to count once per fix).
        scalar_update(x, p, h, prior_mean[k, c] - hv, var, 0.0, u, kg)
    return nis_sum, m


# The iterated update of a wide prediction (:func:`_iterated_epoch`): at most this many
# Gauss-Newton steps, each halved at most STEP_HALVINGS times until the cost decreases;
# converged when no lead state moves by more than WIDE_STEP_TOL (rad, rad/s, Mach).
WIDE_ITERATIONS = 12
STEP_HALVINGS = 8
WIDE_STEP_TOL = 1e-10
COST_ROUNDOFF = 1e-12


_Epoch = tuple[int, int, int, int, int, bool, _Meas, FloatArray, FloatArray, FloatArray, Any]
"""One epoch's update as :func:`_ekf_epoch` takes it: ``(kind, k, a0, lead, n_taps, scales,
meas, prior_mean, prior_var, u6, excluded)``."""

_Scratch = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]
"""``(s_nis, h, u, kg, jac, hbuf)``: what :func:`_ekf_epoch` writes besides the state."""


@numba.njit(cache=True)
def _pass(
    ep: _Epoch, sc: _Scratch, x: FloatArray, p: FloatArray, lin: FloatArray, use_lin: bool
) -> tuple[float, int]:
    """:func:`_ekf_epoch` on ``ep`` (no gross-error exclusion), linearised at ``lin`` with
    ``use_lin``, else as it goes."""
    kind, k, a0, lead, n_taps, scales, meas, prior_mean, prior_var, u6, excluded = ep
    s_nis, h, u, kg, jac, hbuf = sc
    return _ekf_epoch(kind, k, a0, x, p, lin, use_lin, lead, n_taps, scales, meas, prior_mean,
                      prior_var, u6, excluded, s_nis, h, u, kg, jac, hbuf, 0.0)  # fmt: skip


@numba.njit(cache=True)
def _map_cost(
    ep: _Epoch, x: FloatArray, x_pred: FloatArray, p_chol: FloatArray, jac: FloatArray,
    work: FloatArray,
) -> float:  # fmt: skip
    """The epoch's a posteriori cost at ``x``, exactly (no linearisation): its used samples'
    squared normalised residuals, its a priori flight parameters', and the prediction's
    ``(x - x_pred)^T P_pred^-1 (x - x_pred)`` through the lower factor ``p_chol``."""
    kind, k, a0, lead, n_taps, scales, meas, prior_mean, prior_var, u6, excluded = ep
    s_val, s_ok, r_var, s_tap = meas[5], meas[6], meas[7], meas[4]
    n = x.shape[0]
    sj, se = scratch(lead, meas)
    h = np.empty(n)
    cost = 0.0
    for c in range(excluded.shape[0]):
        i = a0 + c
        if not s_ok[i] or excluded[c]:
            continue
        hv = sample_reading(kind, k, i, x, lead, n_taps, scales, meas, u6, h, False, sj, se)
        cost += (s_val[i] - hv) ** 2 / r_var[s_tap[i]]
    fl = flight_at(kind, x[:lead], 0.0, u6, meas[2][k], scales, jac)
    for c in range(3):
        if np.isfinite(prior_var[k, c]):
            cost += (prior_mean[k, c] - fl[c]) ** 2 / prior_var[k, c]
    for i in range(n):  # forward substitution: work = L^-1 (x - x_pred)
        acc = x[i] - x_pred[i]
        for j in range(i):
            acc -= p_chol[i, j] * work[j]
        work[i] = acc / p_chol[i, i]
        cost += work[i] * work[i]
    return cost


@numba.njit(cache=True)
def _same_branch(lin: FloatArray, ref: FloatArray) -> None:
    """The flow direction of an ``ncr`` state ``lin`` (alpha, beta at 1, 2; their rates at
    4, 5) written on ``ref``'s branch: beta within [-pi/2, pi/2] (``(alpha + pi, pi - beta)``
    is the same direction, the beta rate reversed), alpha within pi of ``ref``'s. A far
    iterate can end on an alias, and the posterior, linearised there about a prediction
    on another branch, would be neither."""
    if np.cos(lin[2]) < 0.0:
        lin[1] += np.pi
        lin[2] = np.pi - lin[2]
        lin[5] = -lin[5]
    lin[2] = np.arcsin(np.sin(lin[2]))
    lin[1] -= 2.0 * np.pi * np.round((lin[1] - ref[1]) / (2.0 * np.pi))


@numba.njit(cache=True)
def _gauss_newton(
    ep: _Epoch,
    sc: _Scratch,
    lin: FloatArray,
    cost: float,
    x: FloatArray,
    p: FloatArray,
    x_pred: FloatArray,
    p_pred: FloatArray,
    p_chol: FloatArray,
    work: FloatArray,
    cand: FloatArray,
) -> float:
    """Gauss-Newton on the epoch's a posteriori cost from ``lin`` (cost ``cost``), in place:
    each step the minimum of the problem linearised at the iterate (the sequential
    updates from the prediction with that one linearisation), halved until the exact
    cost (:func:`_map_cost`) does not increase (beyond :data:`COST_ROUNDOFF` of it).
    Returns the cost reached."""
    n = x.shape[0]
    lead = ep[3]
    jac = sc[4]
    for _ in range(WIDE_ITERATIONS):
        x[:] = x_pred
        p[:, :] = p_pred
        _pass(ep, sc, x, p, lin, True)
        lam = 1.0
        accepted = False
        c_new = cost
        for _h in range(STEP_HALVINGS + 1):
            for i in range(n):
                cand[i] = lin[i] + lam * (x[i] - lin[i])
            c_new = _map_cost(ep, cand, x_pred, p_chol, jac, work)
            # Within round-off of the cost a step is taken: near the minimum the cost is
            # flat to sqrt(eps) of the state, and a strict test would stop the iteration
            # anywhere in that flat (two correct implementations: 1e-8 sigma apart).
            if c_new <= cost + COST_ROUNDOFF * (1.0 + cost):
                accepted = True
                break
            lam *= 0.5
        if not accepted:
            break
        moved = 0.0
        for i in range(lead):
            moved = max(moved, abs(cand[i] - lin[i]))
        lin[:] = cand
        cost = c_new
        if moved < WIDE_STEP_TOL:
            break
    return cost


@numba.njit(cache=True)
def _iterated_epoch(
    ep: _Epoch,
    sc: _Scratch,
    x: FloatArray,
    p: FloatArray,
    x_pred: FloatArray,
    p_pred: FloatArray,
    p_chol: FloatArray,
) -> tuple[float, int]:
    """The update of an epoch after a wide prediction, iterated to the a posteriori minimum.

    After a gap in the record the flight is barely known (:func:`wide_prediction`), and
    one pass of sequential updates, each linearised where the last one left the state,
    stops where the first few samples pulled it (measured: degrees off, its covariance
    too tight, and the filter lost for good). Here the epoch is solved as the problem it
    is — its samples, its a priori flight parameters and the prediction — by
    :func:`_gauss_newton` from several starts (the pressure model is not convex in the
    flow angles): the one-pass update, the prediction, and the prediction with its flow
    angles set as at the start of the record (:data:`~cevkf.estimators.startfit.START_ANGLES`);
    the lowest cost
    wins, written on the prediction's branch of the flow direction. The posterior is the
    update linearised there. Returns what :func:`_ekf_epoch` returns.
    """
    n = x.shape[0]
    lin = np.empty(n)
    best = np.empty(n)
    work = np.empty(n)
    cand = np.empty(n)
    # The one-pass update, linearised as it goes: the first start.
    nis_sum, m = _pass(ep, sc, x, p, lin, False)
    if not chol_lower(p_pred, p_chol):
        return nis_sum, m  # the covariance check names it at the epoch's end
    first = x.copy()
    c_best = np.inf
    for st in range(2 + START_ANGLES.shape[0]):
        lin[:] = first if st == 0 else x_pred
        if st >= 2:
            lin[1], lin[2] = START_ANGLES[st - 2, 0], START_ANGLES[st - 2, 1]
        c0 = _map_cost(ep, lin, x_pred, p_chol, sc[4], work)
        c = _gauss_newton(ep, sc, lin, c0, x, p, x_pred, p_pred, p_chol, work, cand)
        if c < c_best:
            c_best = c
            best[:] = lin
    _same_branch(best, x_pred)
    x[:] = x_pred
    p[:, :] = p_pred
    return _pass(ep, sc, x, p, best, True)


@numba.njit(cache=True)
def epoch_update(
    kind: int,
    k: int,
    a0: int,
    a1: int,
    x: FloatArray,
    p: FloatArray,
    x_pred: FloatArray,
    p_pred: FloatArray,
    lin: FloatArray,
    use_lin: bool,
    wide: bool,
    lead: int,
    n_taps: int,
    scales: bool,
    meas: _Meas,
    prior_mean: FloatArray,
    prior_var: FloatArray,
    u6: FloatArray,
    gate: float,
    s_nis: FloatArray,
    s_status: np.ndarray,
    h: FloatArray,
    u: FloatArray,
    kg: FloatArray,
    jac: FloatArray,
    hbuf: FloatArray,
    chol: FloatArray,
) -> tuple[float, int]:
    """The update of epoch ``k`` (samples ``a0 .. a1 - 1``) from the prediction ``x, p``,
    with the outlier test; the samples' status and NIS written. Returns the sum of the
    taps' NIS and the number of tap samples used.

    ``x_pred, p_pred`` (scratch) keep the prediction; ``lin`` with ``use_lin``: the
    nominal trajectory's epoch to linearise at; ``wide``: the prediction leaves the
    flight barely known (:func:`wide_prediction`), the update is iterated
    (:func:`_iterated_epoch`). ``hbuf`` has a row per sample of the epoch at least.
    """
    s_ok = meas[6]
    excluded = np.zeros(a1 - a0, dtype=np.bool_)
    x_pred[:] = x
    p_pred[:, :] = p
    # After a tight prediction the gradients of the last update serve the post-fit
    # test, and the test is needed only if some innovation was already large (a
    # deleted residual then exceeds the sequential NIS little); after a wide start
    # (first epoch, reset model) or about a nominal trajectory it always runs, with
    # gradients evaluated afresh at the posterior.
    tight = k > 0 and kind != KIND_RESET and not use_lin and not wide
    while True:
        if wide:
            ep = (kind, k, a0, lead, n_taps, scales, meas, prior_mean, prior_var, u6, excluded)
            nis_sum, m = _iterated_epoch(ep, (s_nis, h, u, kg, jac, hbuf), x, p, x_pred, p_pred,
                                         chol)  # fmt: skip
        else:
            nis_sum, m = _ekf_epoch(kind, k, a0, x, p, lin, use_lin, lead, n_taps,
                                    scales, meas, prior_mean, prior_var, u6, excluded, s_nis,
                                    h, u, kg, jac, hbuf,
                                    GROSS_FACTOR * gate if tight else 0.0)  # fmt: skip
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
        if hbuf.shape[0] < a1 - a0:
            hbuf = np.zeros((a1 - a0, n))
        lin = nominal[k] if use_nominal else x_pred
        wide = k > 0 and not use_nominal and wide_prediction(kind, p)
        nis_sum, m = epoch_update(kind, k, a0, a1, x, p, x_pred, p_pred, lin, use_nominal,
                                  wide, lead, n_taps, scales, meas, prior_mean, prior_var, u6,
                                  gate, s_nis, s_status, h, u, kg, jac, hbuf, chol)  # fmt: skip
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
