"""The reference engine: filterpy's EKF and UKF driven through the same physics.

filterpy 2.0.0 is a trusted, general implementation of the filter algebra
and far too slow for full-rate telemetry; here it runs the very model the
compiled engine runs (process, measurement and noise functions of
:mod:`cevkf.estimators.statespace`), so that comparing the two tests the
compiled filter loops. Its traps are avoided explicitly:

* ``ExtendedKalmanFilter.predict`` is linear (``x = F x``): ``predict_x`` is
  overridden to propagate the mean through the nonlinear process model, and
  ``F``, ``Q`` are set before each prediction;
* ``predict_update`` evaluates the measurement Jacobian before predicting:
  not used, ``predict`` and ``update`` are called separately;
* ``UnscentedKalmanFilter.rts_smoother`` ignores ``Qs`` and ``fx_args``: the
  reference runs the forward pass only (the smoothers are checked against
  a dense solve and filterpy's linear ``rts_smoother`` instead).

Gating decisions are taken from the same innovation statistics the compiled
engine computes, before each update.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from cevkf.core.linalg import pack_upper
from cevkf.core.types import FloatArray
from cevkf.estimators.ekf import (
    GROSS_FACTOR,
    QUICK_PASS,
    STATUS_GATED,
    STATUS_UNUSABLE,
    STATUS_USED,
    exclude_worst,
    wide_prediction,
)
from cevkf.estimators.ekf_predict import predict_lead
from cevkf.estimators.filtermodel import measurement_tuple, pressure_tuple
from cevkf.estimators.statespace import (
    KIND_IMU,
    KIND_RESET,
    flight_at,
    segment_index,
    tap_measurement,
)
from cevkf.estimators.ukf_predict import _process_noise, _propagate_points

if TYPE_CHECKING:
    from cevkf.estimators.filtermodel import FilterModel, ForwardOutputs, KernelInputs


def _cal_noise(ki: KernelInputs, dt: float) -> FloatArray:
    n = ki.cal + 2 * ki.n_taps
    q = np.zeros((n, n))
    t = np.arange(ki.n_taps)
    q[ki.cal + t, ki.cal + t] = dt * ki.q_cal[0]
    q[ki.cal + ki.n_taps + t, ki.cal + ki.n_taps + t] = dt * ki.q_cal[1]
    return q


def _epoch_inputs(ki: KernelInputs, k: int, hint: int) -> tuple[FloatArray, int]:
    if ki.kind != KIND_IMU:
        return np.zeros(6), hint
    m = int(segment_index(ki.seg_t, float(ki.ep_t[k]), hint))
    return ki.seg_u[m].copy(), m


def filterpy_forward(
    method: str,
    model: FilterModel,
    ki: KernelInputs,
    x0: FloatArray,
    p0: FloatArray,
    out: ForwardOutputs,
    nominal: FloatArray | None,
) -> None:
    """Fill ``out`` as the compiled forward pass does, with filterpy's filters."""
    if nominal is not None:
        raise ValueError("the filterpy engine does not linearise about a nominal trajectory")
    if method == "ekf":
        _ekf(ki, x0, p0, out)
    else:
        _ukf(model, ki, x0, p0, out)


def _ekf(ki: KernelInputs, x0: FloatArray, p0: FloatArray, out: ForwardOutputs) -> None:
    from filterpy.kalman import ExtendedKalmanFilter

    n = x0.shape[0]
    lead = ki.lead

    class _Ekf(ExtendedKalmanFilter):  # type: ignore[misc]
        """``predict_x`` through the nonlinear process model (filterpy's documented hook)."""

        next_x: FloatArray

        def predict_x(self, u: Any = 0) -> None:
            self.x = self.next_x.copy()

    ekf = _Ekf(dim_x=n, dim_z=1)
    ekf.x = x0.copy()
    ekf.P = p0.copy()
    hint = 0
    phi = np.zeros((lead, lead))
    q = np.zeros((lead, lead))
    for k in range(ki.ep_t.shape[0]):
        if k > 0:
            xn = ekf.x.copy()
            hint = int(
                predict_lead(ki.kind, k, xn, ekf.x.copy(), lead, ki.scales, ki.ep_t,
                             ki.prior_mean, ki.prior_var, ki.seg_t, ki.seg_u, ki.seg_q, hint,
                             ki.q_flight, ki.q_imu, phi, q)
            )  # fmt: skip
            big_f = np.eye(n)
            big_f[:lead, :lead] = phi
            big_q = _cal_noise(ki, float(ki.ep_t[k] - ki.ep_t[k - 1]))
            big_q[:lead, :lead] = q
            ekf.F = big_f
            ekf.Q = big_q
            ekf.next_x = xn
            ekf.predict()
            out.f[k] = phi
            out.q[k] = q
        out.xpred[k] = ekf.x
        u6, hint = _epoch_inputs(ki, k, hint)
        nis_sum, m = _ekf_epoch_update(ekf, ki, k, u6, wide_prediction(ki.kind, ekf.P), out)
        out.ep_nis[k] = nis_sum
        out.ep_m[k] = m
        out.x[k] = ekf.x
        pack_upper(np.ascontiguousarray(ekf.P), out.p[k])


def _ekf_epoch_update(
    ekf: Any, ki: KernelInputs, k: int, u6: FloatArray, wide: bool, out: ForwardOutputs
) -> tuple[float, int]:
    """Epoch ``k``'s update of filterpy's EKF from its prediction, with the outlier test
    (``ekf.epoch_update``); the samples' status and NIS written to ``out``. ``wide``: the
    prediction leaves the flight barely known, the update is iterated."""
    n = ekf.x.shape[0]
    lead = ki.lead
    h = np.zeros(n)
    jac = np.empty((3, lead))
    wide = wide and k > 0
    samples = [i for i in range(int(ki.ep_first[k]), int(ki.ep_first[k + 1]))]
    for i in samples:
        if not ki.s_ok[i]:
            out.s_status[i] = STATUS_UNUSABLE
    usable = [i for i in samples if ki.s_ok[i]]

    def hx(x: FloatArray, i: int, k: int = k, u6: FloatArray = u6) -> FloatArray:
        v = tap_measurement(ki.kind, x, lead, ki.cal, ki.n_taps, int(ki.s_tap[i]),
                            float(ki.s_t[i] - ki.ep_t[k]), u6, ki.ep_a[k], ki.ep_pinf[k],
                            ki.scales, pressure_tuple(ki), h, False)  # fmt: skip
        return np.array([v])

    def hjac(x: FloatArray, i: int, k: int = k, u6: FloatArray = u6) -> FloatArray:
        tap_measurement(ki.kind, x, lead, ki.cal, ki.n_taps, int(ki.s_tap[i]),
                        float(ki.s_t[i] - ki.ep_t[k]), u6, ki.ep_a[k], ki.ep_pinf[k],
                        ki.scales, pressure_tuple(ki), h, True)  # fmt: skip
        return h.copy()[None, :]

    a0 = int(ki.ep_first[k])
    excluded = np.zeros(int(ki.ep_first[k + 1]) - a0, dtype=bool)
    hbuf = np.zeros((excluded.shape[0], n))
    x_pred, p_pred = ekf.x.copy(), ekf.P.copy()
    tight = k > 0 and ki.kind != KIND_RESET and not wide
    # A gross error against a tight prediction is excluded before it updates anything.
    gross = GROSS_FACTOR * ki.gate if tight and ki.gate > 0 else np.inf

    def one_pass(lin: FloatArray | None, gross: float = gross) -> tuple[float, int]:
        """Sequential updates from the prediction, linearised as they go (``lin``
        None) or all at ``lin``."""
        ekf.x, ekf.P = x_pred.copy(), p_pred.copy()
        nis_sum, m = 0.0, 0
        fj, fh = (hjac, hx) if lin is None else _linearised(hx, hjac, lin)
        for i in usable:
            if excluded[i - a0]:
                continue
            r = float(ki.r_var[ki.s_tap[i]])
            hrow = fj(ekf.x, i)
            s = float((hrow @ ekf.P @ hrow.T)[0, 0]) + r
            nu1 = float(ki.s_val[i]) - float(fh(ekf.x, i)[0])
            out.s_nis[i] = nu1 * nu1 / s
            hbuf[i - a0] = hrow[0]
            if nu1 * nu1 / s > gross:
                excluded[i - a0] = True
                continue
            ekf.update(np.array([ki.s_val[i]]), fj, fh, R=r, args=(i,), hx_args=(i,))
            nis_sum += nu1 * nu1 / s
            m += 1
        return _prior_updates(ekf, ki, k, u6, jac, nis_sum, m, lin)

    def cost(x: FloatArray) -> float:
        """The epoch's exact a posteriori cost (samples, a priori, prediction)."""
        c = sum(
            (float(ki.s_val[i]) - float(hx(x, i)[0])) ** 2 / float(ki.r_var[ki.s_tap[i]])
            for i in usable
            if not excluded[i - a0]
        )
        fl = flight_at(ki.kind, x[:lead], 0.0, u6, ki.ep_a[k], ki.scales, jac)
        for j in range(3):
            if np.isfinite(ki.prior_var[k, j]):
                c += (ki.prior_mean[k, j] - fl[j]) ** 2 / ki.prior_var[k, j]
        d = x - x_pred
        return c + float(d @ np.linalg.solve(p_pred, d))

    while True:
        nis_sum, m = _wide_update(one_pass, cost, ekf, x_pred, lead) if wide else one_pass(None)
        if ki.gate <= 0:
            break
        used_nis = [out.s_nis[i] for i in usable if not excluded[i - a0]]
        if tight and max(used_nis, default=0.0) <= QUICK_PASS * ki.gate:
            break
        if not exclude_worst(ki.kind, k, a0, ekf.x, ekf.P, lead, ki.n_taps,
                                             ki.scales, measurement_tuple(ki), u6, excluded,
                                             ki.gate, out.s_nis, h, hbuf,
                                             tight):  # fmt: skip
            break
    for i in usable:
        out.s_status[i] = STATUS_GATED if excluded[i - a0] else STATUS_USED
    return nis_sum, m


def _linearised(hx: Any, hjac: Any, lin: FloatArray) -> tuple[Any, Any]:
    """A measurement function and its Jacobian linearised at ``lin`` (for filterpy's
    ``update``, which evaluates both at its own state)."""

    def fj(x: FloatArray, *args: Any) -> FloatArray:
        return np.asarray(hjac(lin, *args))

    def fh(x: FloatArray, *args: Any) -> FloatArray:
        out: FloatArray = np.asarray(hx(lin, *args)) + np.asarray(hjac(lin, *args)) @ (x - lin)
        return out

    return fj, fh


def _wide_update(
    one_pass: Any, cost: Any, ekf: Any, x_pred: FloatArray, lead: int
) -> tuple[float, int]:
    """An epoch after a wide prediction, iterated to its a posteriori minimum
    (``ekf._iterated_epoch``, written afresh): Gauss-Newton from the one-pass update,
    the prediction, and the prediction with the start-of-record flow angles, each step
    the linearised problem's minimum, halved until the exact cost does not increase;
    the posterior linearised at the best minimum, on the prediction's branch."""
    from cevkf.estimators.ekf import COST_ROUNDOFF, STEP_HALVINGS, WIDE_ITERATIONS, WIDE_STEP_TOL
    from cevkf.estimators.startfit import START_ANGLES

    one_pass(None, np.inf)
    starts = [ekf.x.copy(), x_pred.copy()]
    for a0, b0 in START_ANGLES:
        z = x_pred.copy()
        z[1], z[2] = a0, b0
        starts.append(z)
    best, c_best = None, np.inf
    for lin in starts:
        c_lin = cost(lin)
        for _ in range(WIDE_ITERATIONS):
            one_pass(lin, np.inf)
            step = ekf.x - lin
            for half in range(STEP_HALVINGS + 1):
                cand = lin + 0.5**half * step
                c_new = cost(cand)
                if c_new <= c_lin + COST_ROUNDOFF * (1.0 + c_lin):
                    break
            else:
                break
            moved = float(np.max(np.abs((cand - lin)[:lead])))
            lin, c_lin = cand, c_new
            if moved < WIDE_STEP_TOL:
                break
        if c_lin < c_best:
            best, c_best = lin.copy(), c_lin
    assert best is not None
    # On the prediction's branch of the flow direction (ncr: alpha, beta at 1, 2).
    if np.cos(best[2]) < 0:
        best[1], best[2], best[5] = best[1] + np.pi, np.pi - best[2], -best[5]
    best[2] = np.arcsin(np.sin(best[2]))
    best[1] -= 2 * np.pi * np.round((best[1] - x_pred[1]) / (2 * np.pi))
    return one_pass(best, np.inf)  # type: ignore[no-any-return]


def _prior_updates(
    ekf: Any,
    ki: KernelInputs,
    k: int,
    u6: FloatArray,
    jac: FloatArray,
    nis_sum: float,
    m: int,
    lin: FloatArray | None = None,
) -> tuple[float, int]:
    """The epoch's finite a priori flight parameters as scalar pseudo-measurements
    (linearised at ``lin`` when given).

    They are not counted in the NIS (see ``ekf._ekf_epoch``).
    """
    lead = ki.lead
    n = ekf.x.shape[0]
    if ki.kind == KIND_RESET:
        return nis_sum, m
    for c in range(3):
        var = float(ki.prior_var[k, c])
        if not np.isfinite(var):
            continue

        def fx_c(x: FloatArray, c: int = c) -> FloatArray:
            return np.array([flight_at(ki.kind, x[:lead], 0.0, u6, ki.ep_a[k], ki.scales, jac)[c]])

        def fj_c(x: FloatArray, c: int = c) -> FloatArray:
            flight_at(ki.kind, x[:lead], 0.0, u6, ki.ep_a[k], ki.scales, jac)
            row = np.zeros((1, n))
            row[0, :lead] = jac[c]
            return row

        if lin is None:
            ekf.update(np.array([ki.prior_mean[k, c]]), fj_c, fx_c, R=var)
        else:
            fj, fh = _linearised(fx_c, fj_c, lin)
            ekf.update(np.array([ki.prior_mean[k, c]]), fj, fh, R=var)
    return nis_sum, m


def _exclude_deleted(
    s_mat: FloatArray,
    nu: FloatArray,
    keep: list[tuple[int, int]],
    ki: KernelInputs,
    a0: int,
    excluded: np.ndarray,
    out: ForwardOutputs,
) -> bool:
    """The UKF's post-fit test on filterpy's own innovation and its covariance.

    A component's innovation given all the others has the statistic
    ``(S^-1 nu)_i^2 / (S^-1)_ii`` (the deleted residual; see ``ukf.deleted_worst``):
    the worst tap sample beyond the gate is excluded (never one of leverage above
    ``1 - LEVERAGE_FLOOR``, never more than a third of the epoch's samples), and
    the update made again without it. Returns True when one was excluded.
    """
    from cevkf.estimators.ekf import LEVERAGE_FLOOR

    if len(keep) < 2:
        return False
    s_inv = np.linalg.solve(s_mat, np.eye(len(keep)))  # S^-1 of a small matrix, plainly
    w = s_inv @ nu
    best, worst = float(ki.gate), -1
    for q, (i, j) in enumerate(keep):
        d = s_inv[q, q]
        if i < 0 or not d * ki.r_var[j] > LEVERAGE_FLOOR:
            continue
        t = w[q] ** 2 / d
        if t > best:
            best, worst = t, q
    n_excl = int(excluded.sum())
    n_used = sum(1 for i, _ in keep if i >= 0)
    if worst < 0 or 3 * (n_excl + 1) > n_used + n_excl:
        return False
    i = keep[worst][0]
    excluded[i - a0] = True
    out.s_nis[i] = best
    return True


def _ukf(model: FilterModel, ki: KernelInputs, x0: FloatArray, p0: FloatArray,
         out: ForwardOutputs) -> None:  # fmt: skip
    from filterpy.kalman import (
        ExtendedKalmanFilter,
        MerweScaledSigmaPoints,
        UnscentedKalmanFilter,
    )
    from filterpy.kalman.unscented_transform import unscented_transform

    n = x0.shape[0]
    lead = ki.lead
    points = MerweScaledSigmaPoints(n, alpha=model.ukf_alpha, beta=model.ukf_beta,
                                    kappa=model.ukf_kappa)  # fmt: skip
    hint = 0
    phi = np.zeros((lead, lead))
    qbar = np.zeros(6)
    qlead = np.zeros((lead, lead))

    def fx(x: FloatArray, dt: float, k: int = 0) -> FloatArray:
        sig = x[None, :].copy()
        _propagate_points(ki.kind, k, sig, lead, ki.scales, ki.ep_t, ki.prior_mean, ki.seg_t,
                          ki.seg_u, ki.seg_q, hint, ki.q_flight, phi, qbar,
                          np.zeros(0))  # fmt: skip
        return np.asarray(sig[0])

    def hx0(x: FloatArray) -> FloatArray:
        return np.zeros(1)

    ukf = UnscentedKalmanFilter(dim_x=n, dim_z=1, dt=1.0, hx=hx0, fx=fx, points=points)
    ukf.x = x0.copy()
    ukf.P = p0.copy()
    for k in range(ki.ep_t.shape[0]):
        dt = float(ki.ep_t[k] - ki.ep_t[k - 1]) if k > 0 else 0.0
        if k > 0:
            # Process noise at the propagated mean, as the compiled engine takes it.
            centre = ukf.x[None, :].copy()
            hint_c = _propagate_points(ki.kind, k, centre, lead, ki.scales, ki.ep_t,
                                       ki.prior_mean, ki.seg_t, ki.seg_u, ki.seg_q, hint,
                                       ki.q_flight, phi, qbar, np.zeros(0))  # fmt: skip
            _process_noise(ki.kind, k, centre[0], lead, ki.scales, ki.ep_t, ki.prior_var,
                           ki.q_flight, ki.q_imu, qbar, qlead)  # fmt: skip
            big_q = _cal_noise(ki, dt)
            big_q[:lead, :lead] = qlead
            ukf.Q = big_q
            ukf.predict(dt=dt, k=k)
            hint = int(hint_c)
            out.q[k] = qlead
        else:
            ukf.sigmas_f = points.sigma_points(ukf.x, ukf.P)
        out.xpred[k] = ukf.x
        u6, hint = _epoch_inputs(ki, k, hint)
        if k > 0 and wide_prediction(ki.kind, ukf.P):
            # After a wide prediction the EKF's iterated update (ukf.ukf_run), through
            # filterpy's EKF from the UKF's prediction.
            ekf = ExtendedKalmanFilter(dim_x=n, dim_z=1)
            ekf.x, ekf.P = ukf.x.copy(), ukf.P.copy()
            out.ep_nis[k], out.ep_m[k] = _ekf_epoch_update(ekf, ki, k, u6, True, out)
            ukf.x, ukf.P = ekf.x.copy(), ekf.P.copy()
            out.x[k] = ukf.x
            pack_upper(np.ascontiguousarray(ukf.P), out.p[k])
            continue
        rows: list[tuple[int, int]] = []  # (sample index or -1-c, tap or -1)
        for i in range(int(ki.ep_first[k]), int(ki.ep_first[k + 1])):
            if ki.s_ok[i]:
                rows.append((i, int(ki.s_tap[i])))
            else:
                out.s_status[i] = STATUS_UNUSABLE
        if ki.kind != KIND_RESET:
            rows += [(-1 - c, -1) for c in range(3) if np.isfinite(ki.prior_var[k, c])]

        def hx(
            x: FloatArray, rows: list[tuple[int, int]] = rows, k: int = k, u6: FloatArray = u6
        ) -> FloatArray:
            jac = np.empty((3, lead))
            h = np.zeros(n)
            z = np.empty(len(rows))
            for q, (i, j) in enumerate(rows):
                if i < 0:
                    fl = flight_at(ki.kind, x[:lead], 0.0, u6, ki.ep_a[k], ki.scales, jac)
                    z[q] = fl[-1 - i]
                else:
                    z[q] = tap_measurement(ki.kind, x, lead, ki.cal, ki.n_taps, j,
                                           float(ki.s_t[i] - ki.ep_t[k]), u6, ki.ep_a[k],
                                           ki.ep_pinf[k], ki.scales, pressure_tuple(ki), h,
                                           False)  # fmt: skip
            return z

        def rvar(i: int, k: int = k) -> float:
            return float(ki.prior_var[k, -1 - i]) if i < 0 else float(ki.r_var[ki.s_tap[i]])

        def zval(i: int, k: int = k) -> float:
            return float(ki.prior_mean[k, -1 - i]) if i < 0 else float(ki.s_val[i])

        a0 = int(ki.ep_first[k])
        excluded = np.zeros(int(ki.ep_first[k + 1]) - a0, dtype=bool)
        x_pred, p_pred = ukf.x.copy(), ukf.P.copy()
        while rows:
            ukf.x, ukf.P = x_pred.copy(), p_pred.copy()
            keep = [(i, j) for i, j in rows if i < 0 or not excluded[i - a0]]
            z = np.array([zval(i) for i, _ in keep])
            r = np.diag([rvar(i) for i, _ in keep])
            ukf.update(z, R=r, hx=lambda x, kp=keep: hx(x, kp))
            taps = [q for q, (i, _) in enumerate(keep) if i >= 0]
            nu = ukf.y[taps]
            out.ep_nis[k] = float(nu @ np.linalg.solve(ukf.S[np.ix_(taps, taps)], nu))
            out.ep_m[k] = len(taps)
            if ki.gate <= 0 or not _exclude_deleted(ukf.S, ukf.y, keep, ki, a0, excluded, out):
                break
        if rows:
            # Marginal NIS of the used samples, from the transform of all of them.
            sig_h = np.array([hx(s) for s in ukf.sigmas_f])
            zp, s_mat = unscented_transform(sig_h, ukf.Wm, ukf.Wc,
                                            np.diag([rvar(i) for i, _ in rows]))  # fmt: skip
            for q, (i, _) in enumerate(rows):
                if i < 0:
                    continue
                if excluded[i - a0]:
                    out.s_status[i] = STATUS_GATED
                else:
                    out.s_status[i] = STATUS_USED
                    out.s_nis[i] = (zval(i) - zp[q]) ** 2 / s_mat[q, q]
        out.x[k] = ukf.x
        pack_upper(np.ascontiguousarray(ukf.P), out.p[k])
