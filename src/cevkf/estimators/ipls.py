"""The iterated unscented smoother: posterior linearisation by the unscented transform.

One unscented Kalman filter and RTS pass is linearised, in effect, about the
filter's own running moments; from a wide start it carries the errors of its
first epochs through the whole record (the EKF smoother's first pass does the
same, and is iterated). The unscented smoother is iterated likewise, by
*iterated posterior linearisation* (García-Fernández, Svensson, Morelande,
Särkkä, "Iterated posterior linearization smoother", IEEE TAC 2017): every pass
replaces the process and measurement models by their statistical linear
regression (SLR) with respect to the previous pass's smoothed posterior at
each epoch, computed by the unscented transform,

    f(x) ~ F x + a + e,   e ~ N(0, Lambda)        h(x) ~ H x + b + e,   e ~ N(0, Omega)

(``F = C_xy^T C_xx^-1``, ``a = y_bar - F x_bar``, ``Lambda = C_yy - F C_xx F^T``:
the linearisation error's covariance, added to the process or measurement noise),
and solves the resulting linear-Gaussian problem exactly with a Kalman filter
and RTS smoother. As the posterior tightens the regression tends to the
Jacobian about the posterior mean and Lambda, Omega to the second-order terms
the posterior's spread still sees: the fixed point is the EKF smoother's with
the curvature over the posterior accounted for.

The regressions are taken over the marginal of the states each model reads
(the lead block for the process; the lead block, the pressure-model
parameters and the tap's own scale and bias for a tap reading), with the
cubature rule: ``2d`` points at ``x_bar +- sqrt(d) L_i`` of equal weight. Its
weights are positive, so ``Lambda`` and ``Omega`` are positive semi-definite by
construction; the posterior it regresses over is the smoothed one, tight after
the first pass, so points ``sqrt(d)`` sigma out stay where the models hold.
"""

from __future__ import annotations

import numba
import numpy as np

from cevkf.core.linalg import chol_lower, chol_solve, unpack_upper
from cevkf.core.types import FloatArray
from cevkf.estimators.ekf import (
    STATUS_UNUSABLE,
    STATUS_USED,
    KernelTuple,
    scalar_update,
    store_epoch,
)
from cevkf.estimators.ekf_predict import predict_covariance_inplace
from cevkf.estimators.statespace import (
    KIND_IMU,
    KIND_NCR,
    KIND_RESET,
    flight_at,
    imu_apply_steps,
    imu_process_noise,
    imu_step_inputs,
    imu_steps,
    ncr_transition,
    segment_index,
    tap_measurement,
)


@numba.njit(cache=True)
def _marginal(
    x: FloatArray, p: FloatArray, idx: np.ndarray, mean: FloatArray, chol: FloatArray
) -> bool:
    """Mean and lower Cholesky factor of the marginal of ``(x, p)`` over ``idx``."""
    d = idx.shape[0]
    c = np.empty((d, d))
    for a in range(d):
        mean[a] = x[idx[a]]
        for b in range(d):
            c[a, b] = p[idx[a], idx[b]]
    return chol_lower(c, chol)


@numba.njit(cache=True)
def _regress(
    pts: FloatArray, mean: FloatArray, chol: FloatArray, ys: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Statistical linear regression of the cubature points' images ``ys`` (2d, m).

    ``pts`` (2d, d) are the points, ``mean`` (d,) and ``chol`` (d, d) the
    marginal they were drawn from. Returns ``G`` (m, d) with ``y ~ G (x - mean)
    + y_bar``, ``y_bar`` (m,) and the error covariance ``C_yy - G C_xy`` (m, m).
    """
    npt, d = pts.shape
    m = ys.shape[1]
    w = 1.0 / npt
    ybar = np.zeros(m)
    for i in range(npt):
        for c in range(m):
            ybar[c] += w * ys[i, c]
    cxy = np.zeros((d, m))
    cyy = np.zeros((m, m))
    for i in range(npt):
        for c in range(m):
            dy = ys[i, c] - ybar[c]
            for a in range(d):
                cxy[a, c] += w * (pts[i, a] - mean[a]) * dy
            for c2 in range(c, m):
                cyy[c, c2] += w * dy * (ys[i, c2] - ybar[c2])
    for c in range(m):
        for c2 in range(c + 1, m):
            cyy[c2, c] = cyy[c, c2]
    gt = cxy.copy()
    chol_solve(chol, gt)  # C_xx^-1 C_xy = G^T
    err = cyy.copy()
    for c in range(m):
        for c2 in range(m):
            acc = 0.0
            for a in range(d):
                acc += gt[a, c] * cxy[a, c2]
            err[c, c2] -= acc
    for c in range(m):
        for c2 in range(c + 1, m):
            v = 0.5 * (err[c, c2] + err[c2, c])
            err[c, c2] = v
            err[c2, c] = v
        err[c, c] = max(err[c, c], 0.0)
    return gt.T.copy(), ybar, err


@numba.njit(cache=True)
def _cubature(mean: FloatArray, chol: FloatArray, out: FloatArray) -> None:
    """The ``2d`` cubature points of ``N(mean, L L^T)`` into ``out`` (2d, d)."""
    d = mean.shape[0]
    c = np.sqrt(float(d))
    for i in range(d):
        for a in range(d):
            s = c * chol[a, i]
            out[i, a] = mean[a] + s
            out[d + i, a] = mean[a] - s


@numba.njit(cache=True)
def slr_pass(
    inp: KernelTuple,
    xs: FloatArray,
    ps: FloatArray,
    x: FloatArray,
    p: FloatArray,
    outs: KernelTuple,
    state: np.ndarray,
) -> None:
    """One Kalman filter pass over the models linearised by SLR about ``(xs, ps)``.

    ``xs`` (K, n) and ``ps`` (K, n (n + 1) / 2, packed) are the previous pass's
    smoothed means and covariances; ``x, p`` the initial distribution, overwritten
    by the last epoch's posterior. Writes the outputs of :func:`ekf.ekf_run`
    (``out_f``: the process regression ``F``; ``out_q``: ``Q + Lambda``), so that
    :func:`ekf.rts_run` smooths the pass. Every usable sample is used (gating is
    the caller's, through ``s_ok``).
    """
    lay, epochs, samples, imu_in, pm, noise = inp
    kind, lead, n_taps, scales, cal = lay
    ep_t, ep_first, ep_pinf, ep_a, prior_mean, prior_var = epochs
    s_t, s_tap, s_val, s_ok, r_var = samples
    seg_t, seg_u, seg_q = imu_in
    q_flight, q_imu, q_cal, _gate = noise
    out_x, out_p, out_xpred, out_f, out_q, s_nis, s_status, ep_nis, ep_m, p_keep = outs
    n = x.shape[0]
    n_model = cal - lead
    kk = ep_t.shape[0]
    pk = np.empty((n, n))
    chol = np.empty((n, n))
    u = np.empty(n)
    wv = np.empty(n)
    h = np.zeros(n)
    u6 = np.zeros(6)
    jac = np.empty((3, lead))
    # The process regression's marginal: the lead block.
    idx_p = np.arange(lead)
    mp = np.empty(lead)
    lp = np.empty((lead, lead))
    pts_p = np.empty((2 * lead, lead))
    ys_p = np.empty((2 * lead, lead))
    qq = np.zeros((lead, lead))
    # A tap reading's marginal: the lead block, the model parameters, the tap's s and b.
    dm = lead + n_model + 2
    idx_m = np.empty(dm, dtype=np.int64)
    for a in range(lead + n_model):
        idx_m[a] = a
    mm = np.empty(dm)
    lm = np.empty((dm, dm))
    pts_m = np.empty((2 * dm, dm))
    ys_m = np.empty((2 * dm, 1))
    ys_f = np.empty((2 * lead, 1))
    z = np.empty(n)
    qbar = np.zeros(6)
    hint = 0
    for i in range(n):
        for j in range(i + 1, n):
            p[j, i] = p[i, j]
    for k in range(kk):
        if k > 0:
            unpack_upper(ps[k - 1], pk)
            if not _marginal(xs[k - 1], pk, idx_p, mp, lp):
                state[1] = 2
                state[2] = k - 1
                return
            _cubature(mp, lp, pts_p)
            if kind == KIND_IMU:
                n_steps = imu_steps(ep_t[k - 1], ep_t[k])
                ubar = np.empty((n_steps, 6))
                dur = np.empty(n_steps)
                hint = imu_step_inputs(ep_t[k - 1], ep_t[k], seg_t, seg_u, seg_q, hint, ubar,
                                       dur, qbar)  # fmt: skip
                for i in range(2 * lead):
                    xl = pts_p[i].copy()
                    imu_apply_steps(xl, ubar, dur, scales)
                    ys_p[i] = xl
            elif kind == KIND_NCR:
                phi6 = np.empty((6, 6))
                ncr_transition(ep_t[k] - ep_t[k - 1], q_flight, phi6, qq)
                for i in range(2 * lead):
                    for r in range(6):
                        acc = 0.0
                        for c in range(6):
                            acc += phi6[r, c] * pts_p[i, c]
                        ys_p[i, r] = acc
            else:
                for i in range(2 * lead):
                    for r in range(lead):
                        ys_p[i, r] = prior_mean[k, r]
            g, ybar, lam = _regress(pts_p, mp, lp, ys_p)
            # Process noise at the regression's mean image (the EKF's: at f of its nominal).
            if kind == KIND_IMU:
                imu_process_noise(ybar, ep_t[k] - ep_t[k - 1], qbar, q_imu, scales, qq)
            elif kind == KIND_RESET:
                for r in range(lead):
                    for c in range(lead):
                        qq[r, c] = 0.0
                    qq[r, r] = prior_var[k, r]
            # x_lead <- g (x_lead - mp) + ybar; P <- Phi P Phi^T + Q + Lambda
            xl0 = x[:lead].copy()
            for r in range(lead):
                acc = ybar[r]
                for c in range(lead):
                    acc += g[r, c] * (xl0[c] - mp[c])
                x[r] = acc
            qtot = qq + lam
            predict_covariance_inplace(p, g, qtot, lead, q_cal, n_taps, ep_t[k] - ep_t[k - 1])
            if out_f.shape[0] > 0:
                out_f[k] = g
                out_q[k] = qtot
        if out_xpred.shape[0] > 0:
            out_xpred[k] = x
        if kind == KIND_IMU:
            hint = segment_index(seg_t, ep_t[k], hint)
            u6[:] = seg_u[hint]
        unpack_upper(ps[k], pk)
        nis_sum = 0.0
        m_used = 0
        for s in range(ep_first[k], ep_first[k + 1]):
            if not s_ok[s]:
                s_status[s] = STATUS_UNUSABLE
                s_nis[s] = np.nan
                continue
            j = s_tap[s]
            idx_m[lead + n_model] = cal + j
            idx_m[lead + n_model + 1] = cal + n_taps + j
            if not _marginal(xs[k], pk, idx_m, mm, lm):
                state[1] = 2
                state[2] = k
                return
            _cubature(mm, lm, pts_m)
            for i in range(2 * dm):
                z[:] = xs[k]
                for a in range(dm):
                    z[idx_m[a]] = pts_m[i, a]
                ys_m[i, 0] = tap_measurement(
                    kind,
                    z,
                    lead,
                    cal,
                    n_taps,
                    j,
                    s_t[s] - ep_t[k],
                    u6,
                    ep_a[k],
                    ep_pinf[k],
                    scales,
                    pm,
                    h,
                    False,
                )
            g1, zbar, om = _regress(pts_m, mm, lm, ys_m)
            for a in range(n):
                h[a] = 0.0
            pred = zbar[0]
            for a in range(dm):
                h[idx_m[a]] = g1[0, a]
                pred += g1[0, a] * (x[idx_m[a]] - mm[a])
            _ok, nis = scalar_update(x, p, h, s_val[s] - pred, r_var[j] + om[0, 0], 0.0, u, wv)
            s_nis[s] = nis
            s_status[s] = STATUS_USED
            nis_sum += nis
            m_used += 1
        if kind != KIND_RESET:
            if not _marginal(xs[k], pk, idx_p, mp, lp):
                state[1] = 2
                state[2] = k
                return
            _cubature(mp, lp, pts_p)
            for c in range(3):
                var = prior_var[k, c]
                if not np.isfinite(var):
                    continue
                for i in range(2 * lead):
                    ys_f[i, 0] = flight_at(kind, pts_p[i], 0.0, u6, ep_a[k], scales, jac, False)[c]
                g1, fbar, om = _regress(pts_p, mp, lp, ys_f)
                for a in range(n):
                    h[a] = 0.0
                pred = fbar[0]
                for a in range(lead):
                    h[a] = g1[0, a]
                    pred += g1[0, a] * (x[a] - mp[a])
                scalar_update(x, p, h, prior_mean[k, c] - pred, var + om[0, 0], 0.0, u, wv)
        ep_nis[k] = nis_sum
        ep_m[k] = m_used
        if not store_epoch(k, 0, kk, 0, x, p, out_x, out_p, p_keep, chol, state, hint):
            return
    state[0] = hint
