"""Compiled unscented Kalman filter and unscented RTS smoother over a sample stream.

The algorithm is filterpy's ``UnscentedKalmanFilter`` with Merwe's scaled
sigma points, step for step, so that the reference test can hold the two
equal: sigma points ``x +- sqrt(n + lambda) L_i`` from the lower Cholesky
factor of the covariance; predict through the process model, then sigma
points regenerated from the predicted mean and covariance; the epoch's
samples (and its a priori pseudo-measurements) as one vector measurement,
``P <- P - K S K^T``; the smoother recomputes each prediction from the
filtered moments (filterpy's ``rts_smoother``, with each epoch's own step and
process noise).

Sigma points built from Cholesky columns past the lead block leave the lead
block at the mean (the factor is lower triangular), so the process model
and the pressure model, which depend on the lead block nonlinearly, are
evaluated once for all of them: an exact shortcut, not an approximation.
The tap readings of those points are ``s P(lead mean) + b`` with their own
``s, b``. A point off the mean in one epsilon knot alone (the pressure
model's in-flight error) shares the mean's flight condition and series, and
the pressure is linear in epsilon: its reading is the mean's moved along
``dP/d eps`` (the same to round-off, without evaluating the model). A knot's
Cholesky column also moves the states after it; when the stagnation-point
shift (in which the pressure is not linear) is one of them, those points are
evaluated in full.

Outliers: before the epoch's update, each tap sample's deleted residual (its
innovation given the epoch's other measurements, from the transform's own
innovation covariance: :func:`deleted_worst`) is tested against the gate; the
worst offender is excluded and the test repeated, then the update is made with
the others.
"""

from __future__ import annotations

import numba
import numpy as np

from cevkf.core.linalg import chol_lower, chol_solve, pack_upper, unpack_upper
from cevkf.core.types import FloatArray
from cevkf.estimators.ekf import (
    ERR_INDEFINITE,
    LEVERAGE_FLOOR,
    STATUS_GATED,
    STATUS_UNUSABLE,
    STATUS_USED,
    KernelTuple,
    epoch_update,
    store_epoch,
    wide_prediction,
)
from cevkf.estimators.statespace import (
    KIND_IMU,
    KIND_RESET,
    flight_at,
    model_pressure,
    n_linear_terms,
    segment_index,
    tap_measurement,
)
from cevkf.estimators.ukf_predict import (
    _kept,
    _moves_lead,
    merwe_weights,
    sigma_points,
    ukf_predict,
)


@numba.njit(cache=True)
def _vector_update(
    x: FloatArray,
    p: FloatArray,
    zval: FloatArray,
    zmean: FloatArray,
    smat: FloatArray,
    pxz: FloatArray,
    keep: np.ndarray,
) -> tuple[float, int, bool]:
    """Kalman update with the kept components: ``K = Pxz S^-1``, ``P <- P - K S K^T``.

    Returns the vector NIS, the number of components used, and False when the
    innovation covariance is not positive definite.
    """
    n = x.shape[0]
    idx = _kept(keep)
    mk = idx.shape[0]
    if mk == 0:
        return 0.0, 0, True
    sk = np.empty((mk, mk))
    for a in range(mk):
        for b in range(mk):
            sk[a, b] = smat[idx[a], idx[b]]
    lchol = np.empty((mk, mk))
    if not chol_lower(sk, lchol):
        return 0.0, mk, False
    # K^T = S^-1 Pxz^T, and S^-1 nu in the last column.
    kt = np.empty((mk, n + 1))
    for a in range(mk):
        for r in range(n):
            kt[a, r] = pxz[r, idx[a]]
        kt[a, n] = zval[idx[a]] - zmean[idx[a]]
    chol_solve(lchol, kt)
    vnis = 0.0
    for a in range(mk):
        vnis += (zval[idx[a]] - zmean[idx[a]]) * kt[a, n]
    for r in range(n):
        acc = 0.0
        for a in range(mk):
            acc += kt[a, r] * (zval[idx[a]] - zmean[idx[a]])
        x[r] += acc
    # P <- P - K S K^T = P - Pxz K^T, symmetrised. The sums a component at a time into the
    # upper triangle: each element sums the same terms in the same order as a sum per
    # element would, without a chain of dependent additions.
    pk = np.zeros((n, n))
    for a in range(mk):
        ia = idx[a]
        for r in range(n):
            pr = pxz[r, ia]
            kr = kt[a, r]
            for c in range(r, n):
                pk[r, c] += pr * kt[a, c] + pxz[c, ia] * kr
    for r in range(n):
        for c in range(r, n):
            v = p[r, c] - 0.5 * pk[r, c]
            p[r, c] = v
            p[c, r] = v
    return vnis, mk, True


@numba.njit(cache=True)
def deleted_worst(
    zval: FloatArray,
    zmean: FloatArray,
    smat: FloatArray,
    rdiag: FloatArray,
    which: np.ndarray,
    keep: np.ndarray,
    a0: int,
    excluded: np.ndarray,
    gate: float,
    s_nis: FloatArray,
) -> bool:
    """Post-fit outlier test of a vector update; excludes the worst tap sample beyond ``gate``.

    For the kept components with innovation ``nu`` and covariance ``S`` (the
    unscented transform's, noise included), a component's deleted residual --
    its innovation given all the other components -- has the statistic
    ``t_i = (S^-1 nu)_i^2 / (S^-1)_ii``, chi-square with one degree of freedom:
    the EKF's ``(y_i - h_i(x+))^2 / (r_i - h_i P+ h_i^T)`` for a linear model
    (``y_i - h_i x+ = r_i (S^-1 nu)_i``, of variance ``r_i^2 (S^-1)_ii``), here in
    the transform's own terms instead of a Jacobian at the unscented posterior.
    Samples of leverage above ``1 - LEVERAGE_FLOOR`` (``r_i (S^-1)_ii`` below the
    floor) are not tested, and at most a third of the epoch's samples are
    excluded, as in :func:`cevkf.estimators.ekf.exclude_worst`. A pseudo-measurement
    (``which < 0``) is never excluded. Updates ``keep``, ``excluded`` (samples
    ``a0 ..``) and the excluded sample's ``s_nis``; returns True when one was excluded.
    """
    idx = _kept(keep)
    mk = idx.shape[0]
    if mk < 2:
        return False
    sk = np.empty((mk, mk))
    rhs = np.zeros((mk, mk + 1))  # [S^-1 | S^-1 nu] from [I | nu]
    for a in range(mk):
        rhs[a, a] = 1.0
        rhs[a, mk] = zval[idx[a]] - zmean[idx[a]]
        for b in range(mk):
            sk[a, b] = smat[idx[a], idx[b]]
    ch = np.empty((mk, mk))
    if not chol_lower(sk, ch):
        return False
    chol_solve(ch, rhs)
    n_used = 0
    n_excl = 0
    for c in range(excluded.shape[0]):
        if excluded[c]:
            n_excl += 1
    worst = -1
    wval = gate
    for a in range(mk):
        i = which[idx[a]]
        if i < 0:
            continue
        n_used += 1
        d = rhs[a, a]
        if not d * rdiag[idx[a]] > LEVERAGE_FLOOR:
            continue
        t = rhs[a, mk] * rhs[a, mk] / d
        if t > wval:
            wval = t
            worst = a
    if worst < 0 or 3 * (n_excl + 1) > n_used + n_excl:
        return False
    q = idx[worst]
    keep[q] = False
    excluded[which[q] - a0] = True
    s_nis[which[q]] = wval
    return True


@numba.njit(cache=True)
def _tap_nis(
    zval: FloatArray, zmean: FloatArray, smat: FloatArray, keep: np.ndarray, which: np.ndarray
) -> tuple[float, int]:
    """NIS of the kept tap components alone (``nu^T S^-1 nu`` on their block) and their number.

    The a priori pseudo-measurements are left out: a per-epoch share of a radar
    fix is not an independent measurement of the epoch.
    """
    mt = 0
    for q in range(keep.shape[0]):
        if keep[q] and which[q] >= 0:
            mt += 1
    if mt == 0:
        return 0.0, 0
    idx = np.empty(mt, dtype=np.int64)
    c = 0
    for q in range(keep.shape[0]):
        if keep[q] and which[q] >= 0:
            idx[c] = q
            c += 1
    sk = np.empty((mt, mt))
    rhs = np.empty((mt, 1))
    for a in range(mt):
        rhs[a, 0] = zval[idx[a]] - zmean[idx[a]]
        for b in range(mt):
            sk[a, b] = smat[idx[a], idx[b]]
    ch = np.empty((mt, mt))
    if not chol_lower(sk, ch):
        return np.nan, mt
    nu = rhs.copy()
    chol_solve(ch, rhs)
    out = 0.0
    for a in range(mt):
        out += nu[a, 0] * rhs[a, 0]
    return out, mt


@numba.njit(cache=True)
def ukf_run(
    k0: int,
    k1: int,
    x: FloatArray,
    p: FloatArray,
    inp: KernelTuple,
    nominal: FloatArray,
    alpha: float,
    beta: float,
    kappa: float,
    outs: KernelTuple,
    state: np.ndarray,
) -> None:
    """Run the UKF over epochs ``k0 .. k1 - 1``; arguments as :func:`..ekf.ekf_run`.

    ``out_f`` is left untouched (the UKF has no transition matrix); ``out_q``
    receives the lead block's process noise.
    """
    lay, epochs, samples, imu_in, pmod, noise = inp
    kind, lead, n_taps, scales, cal = lay
    ep_t, ep_first, ep_pinf, ep_a, prior_mean, prior_var = epochs
    s_t, s_tap, s_val, s_ok, r_var = samples
    seg_t, seg_u, seg_q = imu_in
    pm = pmod
    n_eps = pm[7].shape[0]
    has_kappa = pm[8]
    n_lin = n_linear_terms(pm)
    d_eps = np.empty(n_lin)
    # State index of each linear model parameter (epsilon knots, then shape terms).
    lin_idx = np.empty(n_lin, dtype=np.int64)
    for b in range(n_lin):
        lin_idx[b] = lead + b if b < n_eps else lead + b + (1 if has_kappa else 0)
    kappa_at = lead + n_eps if has_kappa else -1
    q_flight, q_imu, q_cal, gate = noise
    out_x, out_p, out_xpred, _out_f, out_q, s_nis, s_status, ep_nis, ep_m, p_keep = outs
    # Lean outputs (live): no predictions or process noises kept.
    keep_q = out_q.shape[0] > 0
    keep_xpred = out_xpred.shape[0] > 0
    n = x.shape[0]
    nsig = 2 * n + 1
    wm, wc, spread = merwe_weights(n, alpha, beta, kappa)
    sig = np.empty((nsig, n))
    chol = np.empty((n, n))
    qlead = np.zeros((lead, lead))
    jac = np.empty((3, lead))
    u6 = np.zeros(6)
    mmax = 0
    for k in range(k0, k1):
        mmax = max(mmax, ep_first[k + 1] - ep_first[k])
    mmax += 3
    zs = np.empty((nsig, mmax))
    zmean = np.empty(mmax)
    rdiag = np.empty(mmax)
    zval = np.empty(mmax)
    which = np.empty(mmax, dtype=np.int64)  # sample index, or -1 - c for a prior component
    use_nominal = nominal.shape[0] > 0
    empty = np.zeros(0)
    hint = state[0]
    ko = state[3]  # epoch of the first output row (a block of a live stream)
    # Scratch of the EKF's iterated update, taken after a wide prediction.
    w_x, w_p = np.empty(n), np.empty((n, n))
    w_h, w_u, w_kg = np.zeros(n), np.empty(n), np.empty(n)
    w_hbuf = np.zeros((mmax, n))
    for k in range(k0, k1):
        if k > 0:
            hint, good = ukf_predict(
                kind,
                k,
                x,
                p,
                lead,
                n_taps,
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
                q_cal,
                wm,
                wc,
                spread,
                sig,
                chol,
                qlead,
                nominal[k - 1, :lead] if use_nominal else empty,
            )
            if not good:
                state[1] = ERR_INDEFINITE
                state[2] = k - 1
                state[0] = hint
                return
            if keep_q:
                out_q[k - ko] = qlead
        if keep_xpred:
            out_xpred[k - ko] = x
        if kind == KIND_IMU:
            hint = segment_index(seg_t, ep_t[k], hint)
            u6[:] = seg_u[hint]
        if k > 0 and not use_nominal and wide_prediction(kind, p):
            # Sigma points radians apart in the flow angles (after a gap in the record)
            # see a pressure model that is nothing like linear there: the epoch is solved
            # to its a posteriori minimum as the EKF solves it, and the filter goes on.
            meas = (ep_t, ep_pinf, ep_a, s_t, s_tap, s_val, s_ok, r_var, pm, cal)
            nis_w, m_w = epoch_update(kind, k, ep_first[k], ep_first[k + 1], x, p, w_x, w_p,
                                      w_x, False, True, lead, n_taps, scales, meas,
                                      prior_mean, prior_var, u6, gate, s_nis, s_status, w_h,
                                      w_u, w_kg, jac, w_hbuf, chol)  # fmt: skip
            ep_nis[k - ko], ep_m[k - ko] = nis_w, m_w
            if not store_epoch(k, k0, k1, ko, x, p, out_x, out_p, p_keep, chol, state, hint):
                return
            continue
        # The measurements of this epoch.
        m = 0
        for i in range(ep_first[k], ep_first[k + 1]):
            if not s_ok[i]:
                s_status[i] = STATUS_UNUSABLE
                s_nis[i] = np.nan
                continue
            which[m] = i
            zval[m] = s_val[i]
            rdiag[m] = r_var[s_tap[i]]
            m += 1
        if kind != KIND_RESET:
            for c in range(3):
                if np.isfinite(prior_var[k, c]):
                    which[m] = -1 - c
                    zval[m] = prior_mean[k, c]
                    rdiag[m] = prior_var[k, c]
                    m += 1
        if m == 0:
            ep_nis[k - ko] = 0.0
            ep_m[k - ko] = 0
            out_x[k - ko] = x
            if p_keep.shape[0] == 0 or p_keep[k - ko]:
                pack_upper(p, out_p[k - ko])
            continue
        if not sigma_points(x, p, spread, chol, sig):
            state[1] = ERR_INDEFINITE
            state[2] = k
            state[0] = hint
            return
        # Measurement sigma points; the lead-block work once for the points that share it.
        pcentre = np.empty(m)
        dcentre = np.empty((m, n_lin))  # dP/d theta_lin at the centre, sample by sample
        flc = np.empty(3)
        if use_nominal:
            # The measurement model linearised about the nominal trajectory.
            xb = nominal[k]
            hbar = np.empty(m)
            hmat = np.zeros((m, n))
            hrow = np.empty(n)
            for q in range(m):
                i = which[q]
                if i < 0:
                    fl0 = flight_at(kind, xb[:lead], 0.0, u6, ep_a[k], scales, jac)
                    hbar[q] = fl0[-1 - i]
                    for c in range(lead):
                        hmat[q, c] = jac[-1 - i, c]
                else:
                    hbar[q] = tap_measurement(
                        kind,
                        xb,
                        lead,
                        cal,
                        n_taps,
                        s_tap[i],
                        s_t[i] - ep_t[k],
                        u6,
                        ep_a[k],
                        ep_pinf[k],
                        scales,
                        pm,
                        hrow,
                        True,
                    )
                    hmat[q] = hrow
            for s in range(nsig):
                for q in range(m):
                    acc = hbar[q]
                    for c in range(n):
                        acc += hmat[q, c] * (sig[s, c] - xb[c])
                    zs[s, q] = acc
        for s in range(nsig if not use_nominal else 0):
            moves = _moves_lead(s, n, lead)
            # The pressure model also reads the model parameters (after the lead block).
            moves_pm = _moves_lead(s, n, cal)
            # A point off the centre in the linear model parameters alone (epsilon knots,
            # shape terms) shares the centre's flight condition and series: its pressure
            # is linear in them, so it is the centre's moved along dP/d theta (no
            # evaluation; the same to round-off). The Cholesky column of a state also
            # moves every state after it: an epsilon knot's moves the stagnation shift,
            # in which the pressure is not linear, so with the shift a state those
            # points are evaluated in full; the shape terms come after the shift.
            col = (s - 1) % n
            eps_only = not moves and moves_pm and col >= lead and col > kappa_at
            if moves:
                fl0 = flight_at(kind, sig[s, :lead], 0.0, u6, ep_a[k], scales, jac, False)
                flc[0], flc[1], flc[2] = fl0
            for q in range(m):
                i = which[q]
                if i < 0:
                    c = -1 - i
                    if moves:
                        zs[s, q] = flc[c]
                    else:
                        zs[s, q] = zs[0, q]
                    continue
                j = s_tap[i]
                if eps_only:
                    pj = pcentre[q]
                    for b in range(n_lin):
                        c = lin_idx[b]
                        pj += dcentre[q, b] * (sig[s, c] - sig[0, c])
                elif moves_pm:
                    mach, al, be = flight_at(
                        kind, sig[s, :lead], s_t[i] - ep_t[k], u6, ep_a[k], scales, jac, False
                    )
                    pj = model_pressure(sig[s], lead, j, mach, al, be, ep_pinf[k], pm, d_eps)[0]
                    if s == 0:
                        pcentre[q] = pj
                        dcentre[q] = d_eps
                else:
                    pj = pcentre[q]
                zs[s, q] = sig[s, cal + j] * pj + sig[s, cal + n_taps + j]
        # Unscented transform of the measurement.
        for q in range(m):
            acc = 0.0
            for s in range(nsig):
                acc += wm[s] * zs[s, q]
            zmean[q] = acc
        smat = np.zeros((m, m))
        pxz = np.zeros((n, m))
        for s in range(nsig):
            w = wc[s]
            for a in range(m):
                da = zs[s, a] - zmean[a]
                for b in range(a, m):
                    smat[a, b] += w * da * (zs[s, b] - zmean[b])
                for r in range(n):
                    pxz[r, a] += w * (sig[s, r] - x[r]) * da
        for a in range(m):
            smat[a, a] += rdiag[a]
            for b in range(a + 1, m):
                smat[b, a] = smat[a, b]
        # The post-fit outlier test in the unscented transform's own terms (deleted_worst),
        # decided before the one update with the kept components.
        a0 = ep_first[k]
        excluded = np.zeros(ep_first[k + 1] - a0, dtype=np.bool_)
        keep = np.ones(m, dtype=np.bool_)
        if gate > 0.0:
            while deleted_worst(zval, zmean, smat, rdiag, which, keep, a0, excluded, gate, s_nis):
                pass
        _vnis, _mk, good = _vector_update(x, p, zval, zmean, smat, pxz, keep)
        if not good:
            state[1] = ERR_INDEFINITE
            state[2] = k
            state[0] = hint
            return
        for q in range(m):
            i = which[q]
            if i >= 0 and keep[q]:
                s_status[i] = STATUS_USED
                s_nis[i] = (zval[q] - zmean[q]) ** 2 / smat[q, q]
        for c in range(excluded.shape[0]):
            if excluded[c]:
                s_status[a0 + c] = STATUS_GATED
        ep_nis[k - ko], ep_m[k - ko] = _tap_nis(zval, zmean, smat, keep, which)
        if not store_epoch(k, k0, k1, ko, x, p, out_x, out_p, p_keep, chol, state, hint):
            return
    state[0] = hint


@numba.njit(cache=True)
def urts_run(
    inp: KernelTuple,
    nominal: FloatArray,
    alpha: float,
    beta: float,
    kappa: float,
    out_x: FloatArray,
    out_p: FloatArray,
    xs: FloatArray,
    ps_head: FloatArray,
    ps_first: FloatArray,
    ps_last: FloatArray,
    state: np.ndarray,
    ps_full: FloatArray,
) -> None:
    """Unscented RTS smoother over the filtered moments (filterpy's ``rts_smoother``).

    ``ps_full`` (K, n (n + 1) / 2), when it has rows, receives every epoch's full
    smoothed covariance packed.

    Each step recomputes the prediction from epoch ``k`` to ``k + 1`` from the
    filtered moments with that step's own process model and noise, then
    ``G = P_xb P_b^-1``, ``x_s = x + G (x_s' - x_b)``, ``P_s = P + G (P_s' - P_b) G^T``.
    """
    lay, epochs, _samples, imu_in, _pmod, noise = inp
    kind, lead, n_taps, scales = lay[0], lay[1], lay[2], lay[3]
    ep_t, prior_mean, prior_var = epochs[0], epochs[4], epochs[5]
    seg_t, seg_u, seg_q = imu_in
    q_flight, q_imu, q_cal = noise[0], noise[1], noise[2]
    kk, n = out_x.shape
    nsig = 2 * n + 1
    wm, wc, spread = merwe_weights(n, alpha, beta, kappa)
    sig = np.empty((nsig, n))
    chol = np.empty((n, n))
    chol_b = np.empty((n, n))
    qlead = np.zeros((lead, lead))
    pk = np.empty((n, n))
    pnext = np.empty((n, n))
    xb = np.empty(n)
    pb = np.empty((n, n))
    unpack_upper(out_p[kk - 1], pnext)
    xs[kk - 1] = out_x[kk - 1]
    hd = ps_head.shape[1]  # the lead and model states
    ps_head[kk - 1] = pnext[:hd, :hd]
    ps_last[:, :] = pnext
    full = ps_full.shape[0] > 0
    if full:
        pack_upper(pnext, ps_full[kk - 1])
    hint = seg_t.shape[0] - 2
    use_nominal = nominal.shape[0] > 0
    empty = np.zeros(0)
    for k in range(kk - 2, -1, -1):
        unpack_upper(out_p[k], pk)
        xk = out_x[k]
        # The forward prediction again, from the filtered moments (same model, same noise).
        xb[:] = xk
        pb[:, :] = pk
        hint = segment_index(seg_t, ep_t[k], hint)
        lin = nominal[k, :lead].copy() if use_nominal else empty
        hint, good = ukf_predict(
            kind, k + 1, xb, pb, lead, n_taps, scales, ep_t, prior_mean, prior_var, seg_t, seg_u,
            seg_q, hint, q_flight, q_imu, q_cal, wm, wc, spread, sig, chol, qlead, lin,
        )  # fmt: skip
        if not good:
            state[1] = ERR_INDEFINITE
            state[2] = k
            return
        # P_xb = sum Wc (X - x_k)(X' - x_b)^T, with X - x_k = +-spread L_j (chol of P_k):
        # the pairs give sum_j Wc spread L_j (X'_{1+j} - X'_{1+n+j})^T.
        pxb = np.zeros((n, n))
        w = wc[1] * spread
        for jc in range(n):
            for r in range(jc, n):  # L is lower triangular
                lr = w * chol[r, jc]
                if lr == 0.0:
                    continue
                for c in range(n):
                    pxb[r, c] += lr * (sig[1 + jc, c] - sig[1 + n + jc, c])
        if not chol_lower(pb, chol_b):
            state[1] = ERR_INDEFINITE
            state[2] = k + 1
            return
        gt = pxb.T.copy()
        chol_solve(chol_b, gt)  # G^T = P_b^-1 P_xb^T
        g = gt.T.copy()
        xs[k] = xk + g @ (xs[k + 1] - xb)
        new = pk + g @ (pnext - pb) @ gt
        for r in range(n):
            for c in range(r + 1, n):
                v = 0.5 * (new[r, c] + new[c, r])
                new[r, c] = v
                new[c, r] = v
        ps_head[k] = new[:hd, :hd]
        if full:
            pack_upper(new, ps_full[k])
        pnext[:, :] = new
    ps_first[:, :] = pnext
