"""Parametric corrections of the pressure model that flight data can calibrate (compiled).

Two families of global parameters describe how the tabulated pressure model
may differ from the vehicle's real forebody pressures (issue 9; flush-air-data
practice, Whitmore et al.):

* **FADS epsilon** per Mach band: ``Cp -> Cp + eps(M) Cp_max(M) sin^2 eta`` with
  ``cos eta = n . V/|V|`` the tap's Newtonian impact cosine; ``eps(M)`` passes
  through its values at Mach knots, a cubic Hermite interpolant between them
  (continuously differentiable; constant beyond the end knots). This is
  exactly the difference between modified Newtonian and epsilon-Newtonian
  theory, the flush-air-data calibration of blunt forebodies.
* **Stagnation-point shift** ``kappa``: the pressures are those of flow angles
  ``(1 + kappa) (alpha, beta)``: the stagnation point lies ``kappa`` times further
  from the axis than the flow direction says.
* **Shape terms** of no preferred form: ``Cp -> Cp + Cp_max(M) sum_k c_k(M) phi_k(cos eta)``,
  each ``c_k(M)`` the same Hermite interpolant through its values at Mach knots
  of its own (coarser than epsilon's). ``phi_0(u) = u^2`` is the **nose level**:
  a scale of ``Cp_max`` (Newtonian ``Cp`` is ``Cp_max u^2``), the departure at the
  stagnation point, which the pressures cannot tell from Mach (the estimators
  consider it, :mod:`cevkf.pipeline.models.model_error`). ``phi_k(u) = u^2 (1 - u^2)
  P_(k-1)(2 u^2 - 1)`` for ``k >= 1`` (Legendre polynomials in ``cos^2 eta``) are
  shapes that vanish at the stagnation point and towards the shadow; with
  epsilon's ``sin^2 eta`` and the level they span ``1, cos^2 eta, ...,
  cos^(2K) eta``: a smooth departure of the table's dependence on the impact
  angle, with an a priori from the database's uncertainty
  (:class:`cevkf.aerodb.ModelUncertainty`). Nothing on the lee side (``u <= 0``).

Everything here is a scalar function for the filter loops, with vectorised
twins for the batch method.
"""

from __future__ import annotations

import numba
import numpy as np

from cevkf.core.types import FloatArray


@numba.njit(cache=True)
def cp_max_one(mach: float, gamma: float) -> tuple[float, float]:
    """Stagnation ``Cp_max(M)`` and ``dCp_max/dM`` for one Mach number.

    The same relations as :func:`cevkf.core.flow.cp_max_and_derivative`:
    isentropic below Mach 1, Rayleigh pitot at and above it.
    """
    m2 = mach * mach
    g = gamma
    if mach >= 1.0:
        d = 4.0 * g * m2 - 2.0 * (g - 1.0)
        a = (g + 1.0) ** 2 * m2 / d
        b = (1.0 - g + 2.0 * g * m2) / (g + 1.0)
        e = g / (g - 1.0)
        r = a**e * b
        da = -4.0 * (g - 1.0) * (g + 1.0) ** 2 * mach / (d * d)
        db = 4.0 * g * mach / (g + 1.0)
        dr = r * (e * da / a + db / b)
    else:
        base = 1.0 + 0.5 * (g - 1.0) * m2
        r = base ** (g / (g - 1.0))
        dr = g * mach * base ** (1.0 / (g - 1.0))
    cp = 2.0 * (r - 1.0) / (g * m2)
    dcp = 2.0 * dr / (g * m2) - 4.0 * (r - 1.0) / (g * m2 * mach)
    return cp, dcp


@numba.njit(cache=True)
def impact_cosine_one(
    alpha: float, beta: float, cos_lam: float, sin_lam: float, cos_phi: float, sin_phi: float
) -> tuple[float, float, float]:
    """``cos eta = n . V/|V|`` of one tap and its alpha and beta derivatives."""
    return impact_cosine_trig(
        np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta), cos_lam, sin_lam, cos_phi, sin_phi
    )


@numba.njit(cache=True)
def impact_cosine_trig(
    ca: float,
    sa: float,
    cb: float,
    sb: float,
    cos_lam: float,
    sin_lam: float,
    cos_phi: float,
    sin_phi: float,
) -> tuple[float, float, float]:
    """:func:`impact_cosine_one` from the cosines and sines of alpha and beta."""
    ce = cos_lam * ca * cb + sin_lam * (cos_phi * sb + sin_phi * sa * cb)
    ce_a = -cos_lam * sa * cb + sin_lam * sin_phi * ca * cb
    ce_b = -cos_lam * ca * sb + sin_lam * (cos_phi * cb - sin_phi * sa * sb)
    return ce, ce_a, ce_b


@numba.njit(cache=True)
def _tangent_weight(knots: FloatArray, i: int, b: int) -> float:
    """``d m_i / d eps_b``: the tangent at knot ``i`` is ``(eps_{i+1} - eps_{i-1}) /
    (M_{i+1} - M_{i-1})`` inside, zero at the end knots (``eps`` constant beyond them)."""
    k = knots.shape[0]
    if i <= 0 or i >= k - 1:
        return 0.0
    span = float(knots[i + 1] - knots[i - 1])
    if b == i + 1:
        return 1.0 / span
    if b == i - 1:
        return -1.0 / span
    return 0.0


@numba.njit(cache=True)
def band_weight(knots: FloatArray, b: int, mach: float) -> tuple[float, float]:
    """Weight of Mach knot ``b`` in ``eps(M)`` and its Mach derivative.

    ``eps(M)`` is the cubic Hermite interpolant of the knot values with
    Catmull-Rom tangents (central differences of the neighbouring knots' values;
    zero at the end knots, beyond which ``eps`` is constant): it passes through the
    knot values, reproduces a linear ``eps`` between interior knots, and is
    continuously differentiable in Mach. A piecewise-linear ``eps`` would put a
    kink in every tap pressure at every knot, where Gauss-Newton iterations, whose
    model of the cost assumes a smooth one, stall.
    """
    k = knots.shape[0]
    if k == 1:
        return 1.0, 0.0
    if mach <= knots[0]:
        return (1.0 if b == 0 else 0.0), 0.0
    if mach >= knots[k - 1]:
        return (1.0 if b == k - 1 else 0.0), 0.0
    i = 0
    while i < k - 2 and mach >= knots[i + 1]:
        i += 1
    if b < i - 1 or b > i + 2:
        return 0.0, 0.0
    h = knots[i + 1] - knots[i]
    t = (mach - knots[i]) / h
    t2 = t * t
    t3 = t2 * t
    h00, h10, h01, h11 = 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2
    d00, d10, d01, d11 = 6 * t2 - 6 * t, 3 * t2 - 4 * t + 1, -6 * t2 + 6 * t, 3 * t2 - 2 * t
    ti = _tangent_weight(knots, i, b)
    tj = _tangent_weight(knots, i + 1, b)
    vi = 1.0 if b == i else 0.0
    vj = 1.0 if b == i + 1 else 0.0
    w = h00 * vi + h01 * vj + h * (h10 * ti + h11 * tj)
    dw = (d00 * vi + d01 * vj) / h + d10 * ti + d11 * tj
    return w, dw


def band_weights(knots: FloatArray, mach: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Every knot's weight in ``eps(M)`` and its Mach derivative, vectorised: (S, m) each.

    The same interpolant as :func:`band_weight` (constant beyond the end knots).
    """
    kn = np.asarray(knots, dtype=float)
    m = np.asarray(mach, dtype=float)
    k = kn.shape[0]
    w = np.zeros((*m.shape, k))
    dw = np.zeros_like(w)
    if k <= 1:
        w[...] = 1.0
        return w, dw
    inside = (m > kn[0]) & (m < kn[-1])
    mc = np.clip(m, kn[0], kn[-1])
    i = np.clip(np.searchsorted(kn, mc, side="right") - 1, 0, k - 2)
    h = kn[i + 1] - kn[i]
    t = (mc - kn[i]) / h
    t2, t3 = t * t, t * t * t
    h00, h10, h01, h11 = 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2
    d00, d10, d01, d11 = 6 * t2 - 6 * t, 3 * t2 - 4 * t + 1, -6 * t2 + 6 * t, 3 * t2 - 2 * t

    def tangent(at: np.ndarray, b: int) -> FloatArray:
        interior = (at > 0) & (at < k - 1)
        lo, hi = np.clip(at - 1, 0, k - 1), np.clip(at + 1, 0, k - 1)
        span = np.where(interior, kn[hi] - kn[lo], 1.0)
        out: FloatArray = np.where(interior, ((b == at + 1) * 1.0 - (b == at - 1) * 1.0) / span,
                                   0.0)  # fmt: skip
        return out

    for b in range(k):
        ti, tj = tangent(i, b), tangent(i + 1, b)
        vi, vj = (i == b) * 1.0, (i + 1 == b) * 1.0
        wb = h00 * vi + h01 * vj + h * (h10 * ti + h11 * tj)
        db = (d00 * vi + d01 * vj) / h + d10 * ti + d11 * tj
        w[..., b] = np.where(inside, wb, np.where(m <= kn[0], b == 0, b == k - 1) * 1.0)
        dw[..., b] = np.where(inside, db, 0.0)
    return w, dw


def shape_names(n_shapes: int, n_knots: int) -> tuple[str, ...]:
    """Names of the model-error shape coefficients, shape-major: the nose level
    (``nose_level_b``), then ``model_shape_k_b`` (:func:`cevkf.core.modelerror.shape_one`)."""
    return tuple(
        f"nose_level_{b}" if k == 0 else f"model_shape_{k}_{b}"
        for k in range(n_shapes)
        for b in range(n_knots)
    )


# Shape functions the estimators support: the nose level and three shapes; all by default.
MAX_SHAPES = 4
DEFAULT_SHAPES = 4


@numba.njit(cache=True)
def _legendre(k: int, x: float) -> tuple[float, float]:
    """``P_k(x)`` and ``P_k'(x)`` for ``k`` in 0..2."""
    if k == 0:
        return 1.0, 0.0
    if k == 1:
        return x, 1.0
    return 0.5 * (3.0 * x * x - 1.0), 3.0 * x


@numba.njit(cache=True)
def shape_one(k: int, u: float) -> tuple[float, float]:
    """``phi_k(u)`` and ``d phi_k / du`` (the module docstring); zero for ``u <= 0``.

    ``u = cos eta`` is the tap's Newtonian impact cosine; ``k`` in
    ``0 .. MAX_SHAPES - 1``: ``phi_0 = u^2`` (the nose level), ``phi_k = u^2 (1 - u^2)
    P_(k-1)(2 u^2 - 1)``. Every ``phi_k`` and its derivative vanish at ``u = 0``, so
    the term is continuously differentiable into the lee side.
    """
    if u <= 0.0:
        return 0.0, 0.0
    u2 = u * u
    if k == 0:
        return u2, 2.0 * u
    p, dp = _legendre(k - 1, 2.0 * u2 - 1.0)
    g = u2 * (1.0 - u2)
    dg = 2.0 * u - 4.0 * u2 * u
    return g * p, dg * p + g * dp * 4.0 * u


def shape_values(k: int, u: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:func:`shape_one` vectorised over ``u`` (any shape)."""
    if not 0 <= k < MAX_SHAPES:
        raise ValueError(f"shape {k}: at most {MAX_SHAPES} shapes")
    u = np.asarray(u, dtype=float)
    u2 = u * u
    if k == 0:
        phi, dphi = u2, 2.0 * u
    else:
        x = 2.0 * u2 - 1.0
        p, dp = [(np.ones_like(x), np.zeros_like(x)), (x, np.ones_like(x)),
                 (0.5 * (3.0 * x * x - 1.0), 3.0 * x)][k - 1]  # fmt: skip
        g = u2 * (1.0 - u2)
        dg = 2.0 * u - 4.0 * u2 * u
        phi, dphi = g * p, dg * p + g * dp * 4.0 * u
    on = u > 0.0
    return np.where(on, phi, 0.0), np.where(on, dphi, 0.0)
