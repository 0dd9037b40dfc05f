"""The tap measurement of the sequential estimators: the flight condition at a sample's
instant from the lead block, the pressure model with its model-error terms, and a tap's
predicted reading with its gradient. Numba-compiled; see :mod:`cevkf.estimators.statespace`.
"""

from __future__ import annotations

import numba
import numpy as np

from cevkf.core.cpseries import tap_pressure_one, tap_pressure_trig
from cevkf.core.modelerror import (
    band_weight,
    cp_max_one,
    impact_cosine_trig,
    shape_one,
)
from cevkf.core.types import FloatArray
from cevkf.estimators.kinds import KIND_NCR, KIND_RESET
from cevkf.estimators.process import _corrected, _skew_col


@numba.njit(cache=True)
def flight_at(
    kind: int,
    xl: FloatArray,
    delta: float,
    u6: FloatArray,
    sound_speed_m_s: float,
    scales: bool,
    jac: FloatArray,
    want_jac: bool = True,
) -> tuple[float, float, float]:
    """Flight condition ``delta`` s after the epoch and its derivative by the lead block.

    Parameters
    ----------
    kind : int
        Process model.
    xl : ndarray (L,)
        Lead block at the epoch instant.
    delta : float
        Sample instant minus epoch instant (s).
    u6 : ndarray (6,)
        IMU inputs held at the epoch instant (IMU-aided model only).
    sound_speed_m_s : float
        Local speed of sound (IMU-aided model: Mach = airspeed / a).
    jac : ndarray (3, L)
        Overwritten by ``d(M, alpha, beta) / d(lead)`` (only with ``want_jac``).

    Returns
    -------
    mach, alpha_rad, beta_rad : float
    """
    lead = xl.shape[0]
    for i in range(3):
        for j in range(lead):
            jac[i, j] = 0.0
    if kind == KIND_RESET:
        for i in range(3):
            jac[i, i] = 1.0
        return xl[0], xl[1], xl[2]
    if kind == KIND_NCR:
        for i in range(3):
            jac[i, i] = 1.0
            jac[i, 3 + i] = delta
        return xl[0] + delta * xl[3], xl[1] + delta * xl[4], xl[2] + delta * xl[5]
    wx, wy, wz, fx, fy, fz = _corrected(xl, u6, scales)
    vx, vy, vz = xl[0], xl[1], xl[2]
    # v + delta dv/dt, dv/dt = f + g - w x v
    ux = vx + delta * (fx + xl[3] - (wy * vz - wz * vy))
    uy = vy + delta * (fy + xl[4] - (wz * vx - wx * vz))
    uz = vz + delta * (fz + xl[5] - (wx * vy - wy * vx))
    uw2 = ux * ux + uz * uz
    sp2 = uw2 + uy * uy
    speed = np.sqrt(sp2)
    uw = np.sqrt(uw2)
    mach = speed / sound_speed_m_s
    alpha = np.arctan2(uz, ux)
    beta = np.arcsin(uy / speed)
    if not want_jac:
        return mach, alpha, beta
    # d(M, alpha, beta) / d(u_t): rows of flight_jacobian
    inv = 1.0 / (speed * sound_speed_m_s)
    kb = 1.0 / (sp2 * uw)
    jf = (
        (ux * inv, uy * inv, uz * inv),
        (-uz / uw2, 0.0, ux / uw2),
        (-uy * ux * kb, uw / sp2, -uy * uz * kb),
    )
    for c in range(lead):
        # column c of d u_t / d lead
        if c < 3:
            w = _skew_col(wx, wy, wz, c)
            d0 = (1.0 if c == 0 else 0.0) - delta * w[0]
            d1 = (1.0 if c == 1 else 0.0) - delta * w[1]
            d2 = (1.0 if c == 2 else 0.0) - delta * w[2]
        elif c < 6:
            d0 = delta if c == 3 else 0.0
            d1 = delta if c == 4 else 0.0
            d2 = delta if c == 5 else 0.0
        elif c < 9 or (12 <= c < 15):
            i = (c - 6) % 3
            vc = _skew_col(vx, vy, vz, i)
            if c < 9:
                fac = -delta * (1.0 - xl[12 + i] if scales else 1.0)
            else:
                fac = -delta * (u6[i] - xl[6 + i])
            d0, d1, d2 = fac * vc[0], fac * vc[1], fac * vc[2]
        else:
            i = (c - 9) % 3
            if c < 12:
                fac = -delta * (1.0 - xl[15 + i] if scales else 1.0)
            else:
                fac = -delta * (u6[3 + i] - xl[9 + i])
            d0 = fac if i == 0 else 0.0
            d1 = fac if i == 1 else 0.0
            d2 = fac if i == 2 else 0.0
        for r in range(3):
            jac[r, c] = jf[r][0] * d0 + jf[r][1] * d1 + jf[r][2] * d2
    return mach, alpha, beta


PressureTuple = tuple[
    FloatArray, FloatArray, FloatArray, FloatArray, float, FloatArray, FloatArray, FloatArray, bool,
    FloatArray, int,
]  # fmt: skip
"""``(knots, poly, cos_phi, sin_phi, gamma, cos_lam, sin_lam, eps_knots, has_kappa,
shape_knots, n_shapes)``: the bound seven-term model (:class:`cevkf.core.cpseries.MachSplines`
arrays and the taps' clock and cone angles) and the in-flight model parameters
(:mod:`cevkf.core.modelerror`)."""


@numba.njit(cache=True)
def n_linear_terms(pm: PressureTuple) -> int:
    """Model parameters the pressure is linear in: the epsilon knots and the shape terms
    (the size of :func:`model_pressure`'s ``d_eps``)."""
    n: int = pm[7].shape[0] + pm[9].shape[0] * pm[10]
    return n


@numba.njit(cache=True)
def model_pressure(
    x: FloatArray,
    lead: int,
    j: int,
    mach: float,
    alpha: float,
    beta: float,
    p_inf_pa: float,
    pm: PressureTuple,
    d_eps: FloatArray,
) -> tuple[float, float, float, float, float]:
    """Pressure of tap ``j`` with the state's model parameters, and its partials.

    ``P(M, (1 + kappa) alpha, (1 + kappa) beta)`` of the seven-term model plus
    ``P_inf gamma/2 M^2 Cp_max(M) (eps(M) sin^2 eta + sum_k c_k(M) phi_k(cos eta))``
    (:mod:`cevkf.core.modelerror`), with ``eps``, ``kappa`` and the shape coefficients
    read from ``x`` after the lead block.

    Returns
    -------
    p_pa, dp_dmach, dp_dalpha, dp_dbeta, dp_dkappa : float
        The pressure (Pa) and its derivatives; ``d_eps`` (:func:`n_linear_terms`,)
        receives ``dp / d eps_b`` and then ``dp / d c_kb`` (shape-major).
    """
    knots, poly, cos_phi, sin_phi, gamma = pm[0], pm[1], pm[2], pm[3], pm[4]
    cos_lam, sin_lam, eps_knots, has_kappa = pm[5], pm[6], pm[7], pm[8]
    shape_knots, n_shapes = pm[9], pm[10]
    n_eps = eps_knots.shape[0]
    n_sk = shape_knots.shape[0]
    f = 1.0 + x[lead + n_eps] if has_kappa else 1.0
    a2 = f * alpha
    b2 = f * beta
    if n_eps == 0 and n_shapes * n_sk == 0:
        p, pm_, pa_, pb_ = tap_pressure_one(
            knots, poly, cos_phi, sin_phi, j, mach, a2, b2, p_inf_pa, gamma
        )
    else:
        # The series and the impact angle share the flow angles' cosines and sines.
        ca, sa, cb, sb = np.cos(a2), np.sin(a2), np.cos(b2), np.sin(b2)
        p, pm_, pa_, pb_ = tap_pressure_trig(
            knots, poly, cos_phi, sin_phi, j, mach, ca, sa, cb, sb, p_inf_pa, gamma
        )
        eps = 0.0
        deps_dm = 0.0
        for b in range(n_eps):
            w, dw = band_weight(eps_knots, b, mach)
            eps += x[lead + b] * w
            deps_dm += x[lead + b] * dw
            d_eps[b] = w
        cpm, dcpm = cp_max_one(mach, gamma)
        ce, ce_a, ce_b = impact_cosine_trig(
            ca, sa, cb, sb, cos_lam[j], sin_lam[j], cos_phi[j], sin_phi[j]
        )
        s2 = 1.0 - ce * ce
        q = 0.5 * gamma * p_inf_pa * mach * mach
        dq = gamma * p_inf_pa * mach
        corr = eps * cpm * s2
        p += q * corr
        pm_ += dq * corr + q * (deps_dm * cpm + eps * dcpm) * s2
        pa_ -= 2.0 * q * eps * cpm * ce * ce_a
        pb_ -= 2.0 * q * eps * cpm * ce * ce_b
        for b in range(n_eps):
            d_eps[b] *= q * cpm * s2
        # Shape terms: Cp_max sum_k c_k(M) phi_k(cos eta), each c_k through its own knots.
        start = lead + n_eps + (1 if has_kappa else 0)
        for k in range(n_shapes if n_sk else 0):
            phi, dphi = shape_one(k, ce)
            c = 0.0
            dc = 0.0
            for b in range(n_sk):
                w, dw = band_weight(shape_knots, b, mach)
                c += x[start + k * n_sk + b] * w
                dc += x[start + k * n_sk + b] * dw
                d_eps[n_eps + k * n_sk + b] = q * cpm * phi * w
            p += q * cpm * c * phi
            pm_ += dq * cpm * c * phi + q * (dc * cpm + c * dcpm) * phi
            pa_ += q * cpm * c * dphi * ce_a
            pb_ += q * cpm * c * dphi * ce_b
    return p, pm_, f * pa_, f * pb_, alpha * pa_ + beta * pb_


@numba.njit(cache=True)
def tap_measurement(
    kind: int,
    x: FloatArray,
    lead: int,
    cal: int,
    n_taps: int,
    j: int,
    delta: float,
    u6: FloatArray,
    sound_speed_m_s: float,
    p_inf_pa: float,
    scales: bool,
    pm: PressureTuple,
    h_row: FloatArray,
    want_jac: bool,
) -> float:
    """Predicted reading of tap ``j`` (Pa) and, with ``want_jac``, its gradient in ``h_row``.

    ``h = s_j P_j(M, alpha, beta; P_inf, model parameters) + b_j`` at the sample
    instant ``delta`` s after the epoch (see the module docstring and
    :func:`model_pressure`); ``cal`` is the index of the first scale factor.
    """
    jac = np.empty((3, lead))
    d_eps = np.empty(n_linear_terms(pm))
    return tap_measurement_into(kind, x, lead, cal, n_taps, j, delta, u6, sound_speed_m_s,
                                p_inf_pa, scales, pm, h_row, want_jac, jac, d_eps)  # fmt: skip


@numba.njit(cache=True)
def tap_measurement_into(
    kind: int,
    x: FloatArray,
    lead: int,
    cal: int,
    n_taps: int,
    j: int,
    delta: float,
    u6: FloatArray,
    sound_speed_m_s: float,
    p_inf_pa: float,
    scales: bool,
    pm: PressureTuple,
    h_row: FloatArray,
    want_jac: bool,
    jac: FloatArray,
    d_eps: FloatArray,
) -> float:
    """:func:`tap_measurement` with its scratch passed in: ``jac`` (3, lead) and ``d_eps``
    (:func:`n_linear_terms`,), overwritten (the filter's loops predict every sample: no
    allocation each)."""
    n_eps = pm[7].shape[0]
    n_sh = pm[9].shape[0] * pm[10]
    mach, alpha, beta = flight_at(kind, x[:lead], delta, u6, sound_speed_m_s, scales, jac, want_jac)
    p, dm, da, db, dk = model_pressure(x, lead, j, mach, alpha, beta, p_inf_pa, pm, d_eps)
    s = x[cal + j]
    if want_jac:
        for i in range(h_row.shape[0]):
            h_row[i] = 0.0
        for c in range(lead):
            h_row[c] = s * (dm * jac[0, c] + da * jac[1, c] + db * jac[2, c])
        for b in range(n_eps):
            h_row[lead + b] = s * d_eps[b]
        if pm[8]:
            h_row[lead + n_eps] = s * dk
        start = lead + n_eps + (1 if pm[8] else 0)
        for b in range(n_sh):
            h_row[start + b] = s * d_eps[n_eps + b]
        h_row[cal + j] = p
        h_row[cal + n_taps + j] = 1.0
    return float(s * p + x[cal + n_taps + j])


@numba.njit(cache=True)
def flight_batch(
    kind: int,
    xl: FloatArray,
    sound_speed_m_s: FloatArray,
    scales: bool,
    out: FloatArray,
    jac: FloatArray,
) -> None:
    """:func:`flight_at` at ``delta = 0`` for every row of ``xl`` (K, L): (K, 3) and (K, 3, L)."""
    u6 = np.zeros(6)
    for k in range(xl.shape[0]):
        m, a, b = flight_at(kind, xl[k], 0.0, u6, sound_speed_m_s[k], scales, jac[k])
        out[k, 0] = m
        out[k, 1] = a
        out[k, 2] = b
