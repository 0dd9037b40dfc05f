"""The sequential estimators' process models: the IMU-aided kinematics with the IMU's error
model (held-input segments integrated exactly, their transitions and process noise) and
the nearly-constant-rate model. Numba-compiled; see :mod:`cevkf.estimators.statespace`.
"""

from __future__ import annotations

import numba
import numpy as np

from cevkf.core.kinematics import rodrigues_coefficients
from cevkf.core.types import FloatArray


@numba.njit(cache=True, inline="always")
def _corrected(
    xl: FloatArray, u6: FloatArray, scales: bool
) -> tuple[float, float, float, float, float, float]:
    """Rates and specific force after removing the estimated biases and scale errors."""
    wx = u6[0] - xl[6]
    wy = u6[1] - xl[7]
    wz = u6[2] - xl[8]
    fx = u6[3] - xl[9]
    fy = u6[4] - xl[10]
    fz = u6[5] - xl[11]
    if scales:
        wx *= 1.0 - xl[12]
        wy *= 1.0 - xl[13]
        wz *= 1.0 - xl[14]
        fx *= 1.0 - xl[15]
        fy *= 1.0 - xl[16]
        fz *= 1.0 - xl[17]
    return wx, wy, wz, fx, fy, fz


@numba.njit(cache=True, inline="always")
def _skew_col(ax: float, ay: float, az: float, c: int) -> tuple[float, float, float]:
    """Column ``c`` of ``[a]x`` (the matrix with ``[a]x b = a x b``)."""
    if c == 0:
        return 0.0, az, -ay
    if c == 1:
        return -az, 0.0, ax
    return ay, -ax, 0.0


@numba.njit(cache=True)
def imu_segment(
    xl: FloatArray, u6: FloatArray, tau: float, scales: bool, jac: FloatArray, want_jac: bool
) -> None:
    """Advance the lead block of the IMU-aided model by ``tau`` s of held inputs, in place.

    Parameters
    ----------
    xl : ndarray (L,)
        Lead block ``(v, g, b_g, b_a[, k_g, k_a])``; overwritten.
    u6 : ndarray (6,)
        Held gyro rates (rad/s) and specific force (m/s^2), IMU order ``gx..az``.
    tau : float
        Duration (s), >= 0.
    scales : bool
        Whether the lead block carries scale-factor errors.
    jac : ndarray (6, L)
        With ``want_jac``: overwritten by ``d(v', g') / d(lead)`` of this segment
        (the rows of the IMU error states are the identity and are not stored):
        exact, the rate-error columns included (closed form for the rotation,
        Gauss-Legendre quadrature for the specific force's term).

    Notes
    -----
    Scalar code without temporaries: this runs for every sigma point and every
    input segment. ``R = I - c1 tau W + c2 tau^2 W^2`` and
    ``M = tau (I - c2 tau W + c3 tau^2 W^2)`` with ``W = [w]x`` and
    ``W^2 = w w^T - |w|^2 I``.
    """
    wx, wy, wz, fx, fy, fz = _corrected(xl, u6, scales)
    w2 = wx * wx + wy * wy + wz * wz
    c1, c2, c3 = rodrigues_coefficients(np.sqrt(w2) * tau)
    a1 = c1 * tau
    a2 = c2 * tau * tau
    b1 = c2 * tau
    b2 = c3 * tau * tau
    dr = 1.0 - a2 * w2
    dm = 1.0 - b2 * w2
    # R and M (row-major, 9 each)
    r00 = dr + a2 * wx * wx
    r11 = dr + a2 * wy * wy
    r22 = dr + a2 * wz * wz
    r01 = a2 * wx * wy + a1 * wz
    r10 = a2 * wx * wy - a1 * wz
    r02 = a2 * wx * wz - a1 * wy
    r20 = a2 * wx * wz + a1 * wy
    r12 = a2 * wy * wz + a1 * wx
    r21 = a2 * wy * wz - a1 * wx
    m00 = tau * (dm + b2 * wx * wx)
    m11 = tau * (dm + b2 * wy * wy)
    m22 = tau * (dm + b2 * wz * wz)
    m01 = tau * (b2 * wx * wy + b1 * wz)
    m10 = tau * (b2 * wx * wy - b1 * wz)
    m02 = tau * (b2 * wx * wz - b1 * wy)
    m20 = tau * (b2 * wx * wz + b1 * wy)
    m12 = tau * (b2 * wy * wz + b1 * wx)
    m21 = tau * (b2 * wy * wz - b1 * wx)
    v0x, v0y, v0z = xl[0], xl[1], xl[2]
    g0x, g0y, g0z = xl[3], xl[4], xl[5]
    g1x = r00 * g0x + r01 * g0y + r02 * g0z
    g1y = r10 * g0x + r11 * g0y + r12 * g0z
    g1z = r20 * g0x + r21 * g0y + r22 * g0z
    v1x = r00 * v0x + r01 * v0y + r02 * v0z + tau * g1x + m00 * fx + m01 * fy + m02 * fz
    v1y = r10 * v0x + r11 * v0y + r12 * v0z + tau * g1y + m10 * fx + m11 * fy + m12 * fz
    v1z = r20 * v0x + r21 * v0y + r22 * v0z + tau * g1z + m20 * fx + m21 * fy + m22 * fz
    xl[0] = v1x
    xl[1] = v1y
    xl[2] = v1z
    xl[3] = g1x
    xl[4] = g1y
    xl[5] = g1z
    if not want_jac:
        return
    lead = xl.shape[0]
    for i in range(6):
        for j in range(lead):
            jac[i, j] = 0.0
    rr = ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22))
    mm = ((m00, m01, m02), (m10, m11, m12), (m20, m21, m22))
    for i in range(3):
        for j in range(3):
            jac[i, j] = rr[i][j]
            jac[i, 3 + j] = tau * rr[i][j]
            jac[3 + i, 3 + j] = rr[i][j]
    # The rate errors, exactly: with R = exp(-tau [w]x) and M as above, d(R b)/dw = [R b]x M
    # (the rotation's left Jacobian at -w tau is M / tau), so dg'/dw = [g']x M and
    # dv'/dw = [R v0 + tau g']x M + D with D = d(M f)/dw = int_0^tau [R(s) f]x M(s) ds.
    rv0x = r00 * v0x + r01 * v0y + r02 * v0z
    rv0y = r10 * v0x + r11 * v0y + r12 * v0z
    rv0z = r20 * v0x + r21 * v0y + r22 * v0z
    av = _cross_times(rv0x + tau * g1x, rv0y + tau * g1y, rv0z + tau * g1z, mm)
    ag = _cross_times(g1x, g1y, g1z, mm)
    dmf = _dmf_dw(wx, wy, wz, fx, fy, fz, tau)
    for i in range(3):
        sg = 1.0 - xl[12 + i] if scales else 1.0
        sa = 1.0 - xl[15 + i] if scales else 1.0
        for r in range(3):
            dvw = av[r, i] + dmf[r, i]
            dgw = ag[r, i]
            # d omega_i / d b_g,i = -sg ; d f_i / d b_a,i = -sa
            jac[r, 6 + i] = -dvw * sg
            jac[3 + r, 6 + i] = -dgw * sg
            jac[r, 9 + i] = -mm[r][i] * sa
            if scales:
                jac[r, 12 + i] = -dvw * (u6[i] - xl[6 + i])
                jac[3 + r, 12 + i] = -dgw * (u6[i] - xl[6 + i])
                jac[r, 15 + i] = -mm[r][i] * (u6[3 + i] - xl[9 + i])


@numba.njit(cache=True)
def _cross_times(
    ax: float, ay: float, az: float, m: tuple[tuple[float, float, float], ...]
) -> FloatArray:
    """``[a]x m`` (3, 3) for a 3 x 3 matrix ``m`` given by rows."""
    out = np.empty((3, 3))
    for c in range(3):
        # column c: a x m[:, c]
        bx, by, bz = m[0][c], m[1][c], m[2][c]
        out[0, c] = ay * bz - az * by
        out[1, c] = az * bx - ax * bz
        out[2, c] = ax * by - ay * bx
    return out


# Gauss-Legendre nodes and weights on [-1, 1] (4 points: exact for degree 7; the integrand of
# _dmf_dw is a series in |w| s with |w| tau < 0.05 rad, so the rule's error is ~1e-13 of it).
_GL_X = np.array([-0.8611363115940526, -0.3399810435848563, 0.3399810435848563,
                  0.8611363115940526])  # fmt: skip


_GL_W = np.array([0.3478548451374538, 0.6521451548625461, 0.6521451548625461,
                  0.3478548451374538])  # fmt: skip


@numba.njit(cache=True)
def _dmf_dw(
    wx: float, wy: float, wz: float, fx: float, fy: float, fz: float, tau: float
) -> FloatArray:
    """``d(M f)/dw = int_0^tau [R(s) f]x M(s) ds`` (3, 3), by Gauss-Legendre quadrature.

    ``R(s) = exp(-s [w]x)``, ``M(s) = int_0^s exp(-u [w]x) du``: the derivative of the
    specific force's contribution to the velocity with respect to the held rates.
    """
    out = np.zeros((3, 3))
    w2 = wx * wx + wy * wy + wz * wz
    wn = np.sqrt(w2)
    for q in range(4):
        s = 0.5 * tau * (1.0 + _GL_X[q])
        wt = 0.5 * tau * _GL_W[q]
        c1, c2, c3 = rodrigues_coefficients(wn * s)
        # R(s) f = f - c1 s (w x f) + c2 s^2 (w (w.f) - |w|^2 f)
        cx, cy, cz = wy * fz - wz * fy, wz * fx - wx * fz, wx * fy - wy * fx
        wf = wx * fx + wy * fy + wz * fz
        a2 = c2 * s * s
        rx = fx - c1 * s * cx + a2 * (wx * wf - w2 * fx)
        ry = fy - c1 * s * cy + a2 * (wy * wf - w2 * fy)
        rz = fz - c1 * s * cz + a2 * (wz * wf - w2 * fz)
        b1 = c2 * s
        b2 = c3 * s * s
        dm = 1.0 - b2 * w2
        w = (wx, wy, wz)
        # M(s) = s (I - b1 [w]x + b2 [w]x^2), [w]x^2 = w w^T - |w|^2 I
        for c in range(3):
            # column c of M(s)
            e = (1.0 if c == 0 else 0.0, 1.0 if c == 1 else 0.0, 1.0 if c == 2 else 0.0)
            kx, ky, kz = _skew_col(wx, wy, wz, c)
            mx = s * (dm * e[0] + b2 * w[0] * w[c] - b1 * kx)
            my = s * (dm * e[1] + b2 * w[1] * w[c] - b1 * ky)
            mz = s * (dm * e[2] + b2 * w[2] * w[c] - b1 * kz)
            out[0, c] += wt * (ry * mz - rz * my)
            out[1, c] += wt * (rz * mx - rx * mz)
            out[2, c] += wt * (rx * my - ry * mx)
    return out


@numba.njit(cache=True)
def segment_index(seg_t: FloatArray, t: float, hint: int) -> int:
    """Index ``m`` of the input segment holding instant ``t``: ``seg_t[m] <= t < seg_t[m+1]``.

    ``seg_t`` (M + 1,) are segment boundaries, ``seg_t[0] = -inf``,
    ``seg_t[M] = +inf``; the search walks from ``hint`` (the previous answer).
    """
    m = min(max(hint, 0), seg_t.shape[0] - 2)
    while m > 0 and t < seg_t[m]:
        m -= 1
    while m < seg_t.shape[0] - 2 and t >= seg_t[m + 1]:
        m += 1
    return int(m)


# Longest step of one closed-form update with the inputs averaged over it (s): a frame
# at the lowest telemetry rates; longer spans (lost frames) are cut into such steps.
MAX_STEP_S = 2.5e-4


@numba.njit(cache=True)
def imu_propagate(
    xl: FloatArray,
    t0: float,
    t1: float,
    seg_t: FloatArray,
    seg_u: FloatArray,
    seg_q: FloatArray,
    scales: bool,
    hint: int,
    phi: FloatArray,
    qbar: FloatArray,
    want_jac: bool,
) -> int:
    """Advance the IMU-aided lead block from ``t0`` to ``t1 >= t0`` through the held inputs.

    The held inputs are integrated exactly over every segment into increments
    (``int w dt``, ``int f dt``, as a strapdown system does) and applied by the
    closed-form step with their mean, in steps of at most :data:`MAX_STEP_S`.
    This neglects only the coning and sculling terms of the input changes
    within a step, ``~ tau^2 |w x dw| |v| / 2``: 3e-5 m/s over a frame at
    11.5 kHz against a velocity noise a hundred times larger.

    Parameters
    ----------
    xl : ndarray (L,)
        Lead block at ``t0``; overwritten with the block at ``t1``.
    seg_t, seg_u, seg_q : ndarray (M + 1,), (M, 6), (M, 6)
        Input segments: boundaries, held inputs and their white-noise spectral
        densities ((rad/s)^2/Hz, (m/s^2)^2/Hz).
    hint : int
        Segment of ``t0`` found last time (a search start).
    phi : ndarray (L, L)
        With ``want_jac``: overwritten by the transition ``d xl(t1) / d xl(t0)``.
    qbar : ndarray (6,)
        Overwritten by the time-averaged input noise densities over the interval.

    Returns
    -------
    int
        Segment of ``t1`` (the next hint).
    """
    lead = xl.shape[0]
    if want_jac:
        for i in range(lead):
            for j in range(lead):
                phi[i, j] = 1.0 if i == j else 0.0
    for c in range(6):
        qbar[c] = 0.0
    seg = np.empty((6, lead))
    col = np.empty(6)
    ubar = np.empty(6)
    m = segment_index(seg_t, t0, hint)
    span = t1 - t0
    n_steps = max(1, int(np.ceil(span / MAX_STEP_S)))
    t = t0
    for step in range(n_steps):
        t_end = t1 if step == n_steps - 1 else t0 + span * (step + 1) / n_steps
        for c in range(6):
            ubar[c] = 0.0
        ts = t
        while t < t_end:
            end = min(t_end, seg_t[m + 1])
            tau = end - t
            if tau > 0.0:
                for c in range(6):
                    ubar[c] += tau * seg_u[m, c]
                    qbar[c] += tau * seg_q[m, c]
            t = end
            if t >= seg_t[m + 1] and m < seg_t.shape[0] - 2:
                m += 1
        dur = t_end - ts
        if dur <= 0.0:
            continue
        for c in range(6):
            ubar[c] /= dur
        imu_segment(xl, ubar, dur, scales, seg, want_jac)
        if want_jac:
            # phi <- [[A, B], [0, I]] phi with (A | B) = seg: rows 0..5 change, and
            # phi keeps its form [[A', B'], [0, I]]: A' <- A A', B' <- A B' + B.
            for c in range(lead):
                for r in range(6):
                    acc = seg[r, c] if c >= 6 else 0.0
                    for q in range(6):
                        acc += seg[r, q] * phi[q, c]
                    col[r] = acc
                for r in range(6):
                    phi[r, c] = col[r]
    if span > 0.0:
        for c in range(6):
            qbar[c] /= span
    return m


@numba.njit(cache=True)
def imu_step_inputs(
    t0: float,
    t1: float,
    seg_t: FloatArray,
    seg_u: FloatArray,
    seg_q: FloatArray,
    hint: int,
    ubar: FloatArray,
    dur: FloatArray,
    qbar: FloatArray,
) -> int:
    """The inputs :func:`imu_propagate` applies from ``t0`` to ``t1``, which do not depend on
    the state: the mean input ``ubar[s]`` (6,) over each of its ``len(dur)`` steps (of
    ``ceil((t1 - t0) / MAX_STEP_S)``) and the step's length ``dur[s]`` (<= 0: skipped), and the
    time-averaged noise densities ``qbar``. With :func:`imu_apply_steps` the same numbers,
    bit for bit, as :func:`imu_propagate`, for a sigma point each at the cost of the steps.
    Returns the segment of ``t1``.
    """
    for c in range(6):
        qbar[c] = 0.0
    m = segment_index(seg_t, t0, hint)
    span = t1 - t0
    n_steps = dur.shape[0]
    t = t0
    for step in range(n_steps):
        t_end = t1 if step == n_steps - 1 else t0 + span * (step + 1) / n_steps
        for c in range(6):
            ubar[step, c] = 0.0
        ts = t
        while t < t_end:
            end = min(t_end, seg_t[m + 1])
            tau = end - t
            if tau > 0.0:
                for c in range(6):
                    ubar[step, c] += tau * seg_u[m, c]
                    qbar[c] += tau * seg_q[m, c]
            t = end
            if t >= seg_t[m + 1] and m < seg_t.shape[0] - 2:
                m += 1
        d = t_end - ts
        dur[step] = d
        if not d <= 0.0:  # imu_propagate skips the step when d <= 0
            for c in range(6):
                ubar[step, c] /= d
    if span > 0.0:
        for c in range(6):
            qbar[c] /= span
    return m


@numba.njit(cache=True)
def imu_steps(t0: float, t1: float) -> int:
    """Closed-form steps of :func:`imu_propagate` from ``t0`` to ``t1``."""
    return max(1, int(np.ceil((t1 - t0) / MAX_STEP_S)))


@numba.njit(cache=True)
def imu_apply_steps(xl: FloatArray, ubar: FloatArray, dur: FloatArray, scales: bool) -> None:
    """Advance the lead block through the steps of :func:`imu_step_inputs` (no Jacobian)."""
    seg = np.empty((6, xl.shape[0]))
    for step in range(dur.shape[0]):
        if not dur[step] <= 0.0:
            imu_segment(xl, ubar[step], dur[step], scales, seg, False)


@numba.njit(cache=True)
def imu_process_noise(
    xl: FloatArray, span: float, qbar: FloatArray, q_imu: FloatArray, scales: bool, out: FloatArray
) -> None:
    """Discrete process noise (L, L) of the IMU-aided model over ``span`` s.

    Input noise reaches ``v`` and ``g`` through ``G = [[I, [v]x], [0, [g]x]]``
    (accelerometer, gyro columns), ``Q = span G diag(qbar) G^T``, evaluated at
    ``xl``; ``q_imu`` = (velocity floor m^2/s^3, gravity floor m^2/s^5, gyro bias
    walk rad^2/s^3, accelerometer bias walk m^2/s^5, scale-error walk 1/s) adds
    white noise on the states themselves.
    """
    lead = xl.shape[0]
    for i in range(lead):
        for j in range(lead):
            out[i, j] = 0.0
    vcols = (
        _skew_col(xl[0], xl[1], xl[2], 0),
        _skew_col(xl[0], xl[1], xl[2], 1),
        _skew_col(xl[0], xl[1], xl[2], 2),
    )
    gcols = (
        _skew_col(xl[3], xl[4], xl[5], 0),
        _skew_col(xl[3], xl[4], xl[5], 1),
        _skew_col(xl[3], xl[4], xl[5], 2),
    )
    for i in range(3):
        for j in range(3):
            vv = 0.0
            vg = 0.0
            gg = 0.0
            for k in range(3):
                qw = qbar[k]
                vv += vcols[k][i] * qw * vcols[k][j]
                vg += vcols[k][i] * qw * gcols[k][j]
                gg += gcols[k][i] * qw * gcols[k][j]
            if i == j:
                vv += qbar[3 + i] + q_imu[0]
                gg += q_imu[1]
            out[i, j] = span * vv
            out[i, 3 + j] = span * vg
            out[3 + j, i] = span * vg
            out[3 + i, 3 + j] = span * gg
    for i in range(3):
        out[6 + i, 6 + i] = span * q_imu[2]
        out[9 + i, 9 + i] = span * q_imu[3]
        if scales:
            out[12 + i, 12 + i] = span * q_imu[4]
            out[15 + i, 15 + i] = span * q_imu[4]


@numba.njit(cache=True)
def ncr_transition(dt: float, q_flight: FloatArray, phi: FloatArray, q: FloatArray) -> None:
    """Transition and process noise (6, 6) of the nearly-constant-rate model over ``dt`` s."""
    for i in range(6):
        for j in range(6):
            phi[i, j] = 1.0 if i == j else 0.0
            q[i, j] = 0.0
    for i in range(3):
        phi[i, 3 + i] = dt
        qi = q_flight[i]
        q[i, i] = qi * dt**3 / 3.0
        q[i, 3 + i] = qi * dt**2 / 2.0
        q[3 + i, i] = qi * dt**2 / 2.0
        q[3 + i, 3 + i] = qi * dt
