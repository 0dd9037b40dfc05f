"""Per-tap pressure-coefficient series over Mach: the thesis's seven-term form and a harmonic one.

Two forms share one compiled kernel; the number of coefficients picks the form.

    Cp = c1 + aT (c2 + aT c3) + aT (c4 + aT c5) cos D + aT (c6 + aT c7) cos 2D

with ``D = phi - phi_w`` (the thesis writes ``phi + psi``: ``cevkf.core.thesis``) and
``c1..c7`` piecewise-cubic functions of Mach for each tap.

Regularity at ``aT = 0``. ``Cp`` must be a smooth function of the cross-flow
vector ``(sin b, sin a cos b)``. Terms ``c1, c3, c4, c7`` are smooth, ``c5``
is C1, but ``c2 aT`` (a cone) and ``c6 aT cos 2D`` have no derivative at the
origin. The default database is therefore fitted with ``c2 = c6 = 0``; for
user tables that carry them, the derivative at exactly ``aT = 0`` is the
symmetric limit (what a central difference gives), and is exact elsewhere.

The kernel is written in terms of the cross-flow components, which are smooth
everywhere, so nothing is singular at ``aT = 0``.

The **harmonic form** (ten coefficients ``h1..h10``) is a regular polynomial in
the cross-flow components ``xi = sin b``, ``zeta = sin a cos b`` and
``c0 = cos aT``. With ``s^2 = xi^2 + zeta^2``, ``c = sin aT cos D``,
``d = sin^2 aT cos 2D`` and ``e = sin^3 aT cos 3D`` (all polynomial in xi, zeta):

    Cp = h1 + h2 s^2 + h3 c0 c + h4 d + h5 s^4 + h6 c + h7 c s^2 + h8 c0 d + h9 e + h10 d s^2

Modified Newtonian theory on the forebody is exactly its first four terms
(``cos^2 eta = cos^2 lam (1 - s^2) + sin 2lam c0 c + sin^2 lam (s^2 + d) / 2``),
and so is the epsilon-Newtonian FADS model; the other six absorb the departures
of a CFD or wind-tunnel table (higher powers of the cross-flow, a third clock
harmonic). Every term is smooth through ``aT = 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike

from cevkf.core.types import FloatArray

N_COEFFS = 7
COEFF_NAMES = ("c1", "c2", "c3", "c4", "c5", "c6", "c7")
N_HARMONIC = 10
HARMONIC_NAMES = tuple(f"h{q}" for q in range(1, N_HARMONIC + 1))
# Database forms by name: their coefficient columns.
FORMS: dict[str, tuple[str, ...]] = {"series": COEFF_NAMES, "harmonic": HARMONIC_NAMES}

_Geometry = tuple[
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
]

# Fewer instants than this are evaluated on the calling thread.
_PARALLEL_MIN = 512

# Below this sin(aT) the ratios aT/sin aT and its derivative use their Taylor
# series (error ~ x^4 ~ 1e-16 there).
_SMALL = 1e-4


@dataclass(frozen=True)
class MachSplines:
    """Per-tap coefficient splines over Mach, evaluated by one compiled kernel.

    Attributes
    ----------
    knots : ndarray, shape (K,)
        Strictly increasing Mach knots.
    poly : ndarray, shape (K - 1, 4, n_taps, 7)
        Coefficients of ``a0 + a1 t + a2 t^2 + a3 t^3`` with ``t = M - knots[i]``
        on interval ``i``. Outside ``[knots[0], knots[-1]]`` the splines are
        extended linearly (value and slope of the end point), so they stay C1.
    """

    knots: FloatArray
    poly: FloatArray

    @property
    def n_taps(self) -> int:
        """Number of taps."""
        return int(self.poly.shape[2])

    @property
    def mach_range(self) -> tuple[float, float]:
        """Tabulated Mach interval ``(min, max)``."""
        return float(self.knots[0]), float(self.knots[-1])

    @property
    def n_coeffs(self) -> int:
        """Coefficients per tap: 7 (seven-term series) or 10 (harmonic form)."""
        return int(self.poly.shape[3])

    @property
    def form(self) -> str:
        """``"series"`` or ``"harmonic"``."""
        return form_of(self.n_coeffs)


def form_of(n_coeffs: int) -> str:
    """The form name of a table with ``n_coeffs`` coefficients per tap."""
    for name, cols in FORMS.items():
        if len(cols) == n_coeffs:
            return name
    raise ValueError(f"no database form has {n_coeffs} coefficients")


@numba.njit(cache=True, inline="always")
def _locate(knots: FloatArray, m: float) -> tuple[int, float, bool, bool]:
    """Interval index, local abscissa and below/above-range flags for Mach ``m``."""
    k = knots.shape[0]
    if m <= knots[0]:
        return 0, m - knots[0], True, False
    if m >= knots[k - 1]:
        return k - 2, m - knots[k - 2], False, True
    i = int(np.searchsorted(knots, m, side="right")) - 1
    return i, m - knots[i], False, False


@numba.njit(cache=True, inline="always")
def _spline_value(
    poly: FloatArray, knots: FloatArray, i: int, t: float, low: bool, high: bool, j: int, c: int
) -> tuple[float, float]:
    """Value and Mach derivative of coefficient ``c`` of tap ``j``."""
    a0 = poly[i, 0, j, c]
    a1 = poly[i, 1, j, c]
    if low:
        # Linear extension below the first knot: t = m - knots[0].
        return a0 + a1 * t, a1
    a2 = poly[i, 2, j, c]
    a3 = poly[i, 3, j, c]
    if high:
        h = knots[i + 1] - knots[i]
        v_end = a0 + h * (a1 + h * (a2 + h * a3))
        d_end = a1 + h * (2.0 * a2 + 3.0 * h * a3)
        return v_end + d_end * (t - h), d_end
    return a0 + t * (a1 + t * (a2 + t * a3)), a1 + t * (2.0 * a2 + 3.0 * t * a3)


@numba.njit(cache=True, inline="always")
def _geometry(alpha: float, beta: float) -> _Geometry:
    """Per-instant terms of the series, shared by every tap.

    Returns ``(xi, zeta, xi_b, zeta_a, zeta_b, s, s2, aT, g, g_a, g_b, wa, wb,
    c0, c0_a, c0_b)``: the cross-flow components ``xi = v/V = sin b``,
    ``zeta = w/V = sin a cos b`` and their non-zero alpha/beta derivatives
    (``d xi / d alpha = 0``), ``s = sin aT``, ``s2 = s^2``, ``aT``,
    ``g = aT / sin aT`` and its gradient, ``(wa, wb) = sin aT grad aT``, and
    ``c0 = cos aT = u/V`` with its gradient ``-(wa, wb)``.
    """
    return _geometry_trig(np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta))


@numba.njit(cache=True, inline="always")
def _geometry_trig(ca: float, sa: float, cb: float, sb: float) -> _Geometry:
    """:func:`_geometry` from the cosines and sines of alpha and beta (computed once by a
    caller that needs them too)."""
    # Cross-flow components (v/V, w/V) and their gradients in (alpha, beta).
    xi = sb
    zeta = sa * cb
    zeta_a = ca * cb
    zeta_b = -sa * sb
    c0 = ca * cb
    s2 = xi * xi + zeta * zeta
    s = np.sqrt(s2)
    at = np.arctan2(s, c0)
    # grad(aT) * sin(aT) = (sa cb, ca sb): smooth, zero at the origin.
    wa = sa * cb
    wb = ca * sb
    if s < _SMALL:
        g = 1.0 + at * at / 6.0
        h = 1.0 / 3.0 + 2.0 * at * at / 15.0
    else:
        g = at / s
        h = (s - at * c0) / (s2 * s)
    # g = aT / sin aT; grad g = h * (wa, wb).
    return xi, zeta, cb, zeta_a, zeta_b, s, s2, at, g, h * wa, h * wb, wa, wb, c0, -wa, -wb


@numba.njit(cache=True, inline="always")
def _tap_cp(
    geom: _Geometry,
    cf: float,
    sf: float,
    poly: FloatArray,
    knots: FloatArray,
    i: int,
    t: float,
    low: bool,
    high: bool,
    j: int,
) -> tuple[float, float, float, float]:
    """``Cp`` of tap ``j`` (clock angle cosine/sine ``cf, sf``) and ``dCp/d(M, alpha, beta)``.

    ``geom`` comes from :func:`_geometry`; ``(i, t, low, high)`` from :func:`_locate`.
    The form follows the coefficient count (``poly.shape[3]``).
    """
    if poly.shape[3] == N_HARMONIC:
        return _tap_cp_harmonic(geom, cf, sf, poly, knots, i, t, low, high, j)
    xi, zeta, xi_b, zeta_a, zeta_b, s, s2, at, g, g_a, g_b, wa, wb = geom[:13]
    if s > 0.0:
        at_a = wa / s
        at_b = wb / s
        s2_a = 2.0 * zeta * zeta_a
        s2_b = 2.0 * (xi * xi_b + zeta * zeta_b)
    else:
        at_a = 0.0  # symmetric limit of the cone aT at the origin
        at_b = 0.0
        s2_a = 0.0
        s2_b = 0.0
    c2f = cf * cf - sf * sf
    s2f = 2.0 * sf * cf
    # c = sin aT cos D ; d = sin^2 aT cos 2D ; both polynomial in (xi, zeta).
    c = xi * cf + zeta * sf
    c_a = zeta_a * sf
    c_b = xi_b * cf + zeta_b * sf
    d = (xi * xi - zeta * zeta) * c2f + 2.0 * xi * zeta * s2f
    d_a = -2.0 * zeta * zeta_a * c2f + 2.0 * xi * zeta_a * s2f
    d_b = 2.0 * (xi * xi_b - zeta * zeta_b) * c2f + 2.0 * (xi_b * zeta + xi * zeta_b) * s2f
    if s > 0.0:
        cos_d = c / s
        cos2_d = d / s2
    else:
        cos_d = 0.0
        cos2_d = 0.0
    # The seven basis functions and their alpha/beta gradients.
    # aT
    b1, a1, e1 = at, at_a, at_b
    # aT^2, grad = 2 aT grad aT = 2 g (wa, wb)
    b2, a2, e2 = at * at, 2.0 * g * wa, 2.0 * g * wb
    # aT cos D = g c
    b3 = g * c
    a3 = g_a * c + g * c_a
    e3 = g_b * c + g * c_b
    # aT^2 cos D = aT g c ; (g c grad aT) = g cos D (wa, wb)
    b4 = at * g * c
    a4 = g * cos_d * wa + at * a3
    e4 = g * cos_d * wb + at * e3
    # aT cos 2D = aT d / s^2 ; grad = cos2D grad aT + g (grad d - cos2D grad s^2) / s
    b5 = at * cos2_d
    if s > 0.0:
        a5 = cos2_d * at_a + g * (d_a - cos2_d * s2_a) / s
        e5 = cos2_d * at_b + g * (d_b - cos2_d * s2_b) / s
    else:
        a5 = 0.0
        e5 = 0.0
    # aT^2 cos 2D = g^2 d
    b6 = g * g * d
    a6 = 2.0 * g * d * g_a + g * g * d_a
    e6 = 2.0 * g * d * g_b + g * g * d_b
    c0v, c0d = _spline_value(poly, knots, i, t, low, high, j, 0)
    c1v, c1d = _spline_value(poly, knots, i, t, low, high, j, 1)
    c2v, c2d = _spline_value(poly, knots, i, t, low, high, j, 2)
    c3v, c3d = _spline_value(poly, knots, i, t, low, high, j, 3)
    c4v, c4d = _spline_value(poly, knots, i, t, low, high, j, 4)
    c5v, c5d = _spline_value(poly, knots, i, t, low, high, j, 5)
    c6v, c6d = _spline_value(poly, knots, i, t, low, high, j, 6)
    v = c0v + c1v * b1 + c2v * b2 + c3v * b3 + c4v * b4 + c5v * b5 + c6v * b6
    vm = c0d + c1d * b1 + c2d * b2 + c3d * b3 + c4d * b4 + c5d * b5 + c6d * b6
    va = c1v * a1 + c2v * a2 + c3v * a3 + c4v * a4 + c5v * a5 + c6v * a6
    vb = c1v * e1 + c2v * e2 + c3v * e3 + c4v * e4 + c5v * e5 + c6v * e6
    return v, vm, va, vb


@numba.njit(cache=True, inline="always")
def _tap_cp_harmonic(
    geom: _Geometry,
    cf: float,
    sf: float,
    poly: FloatArray,
    knots: FloatArray,
    i: int,
    t: float,
    low: bool,
    high: bool,
    j: int,
) -> tuple[float, float, float, float]:
    """The harmonic form of :func:`_tap_cp`: polynomial in ``(xi, zeta, c0)``."""
    xi = geom[0]
    zeta = geom[1]
    xi_b = geom[2]
    zeta_a = geom[3]
    zeta_b = geom[4]
    s2 = geom[6]
    c0 = geom[13]
    c0_a = geom[14]
    c0_b = geom[15]
    s2_a = 2.0 * zeta * zeta_a
    s2_b = 2.0 * (xi * xi_b + zeta * zeta_b)
    c2f = cf * cf - sf * sf
    s2f = 2.0 * sf * cf
    c3f = c2f * cf - s2f * sf
    s3f = sf * c2f + cf * s2f
    # First, second and third clock harmonics of the cross-flow: Re((xi + i zeta)^n e^{-i n phi}).
    c = xi * cf + zeta * sf
    c_a = zeta_a * sf
    c_b = xi_b * cf + zeta_b * sf
    d = (xi * xi - zeta * zeta) * c2f + 2.0 * xi * zeta * s2f
    d_xi = 2.0 * xi * c2f + 2.0 * zeta * s2f
    d_zeta = -2.0 * zeta * c2f + 2.0 * xi * s2f
    d_a = d_zeta * zeta_a
    d_b = d_xi * xi_b + d_zeta * zeta_b
    e = (xi * xi * xi - 3.0 * xi * zeta * zeta) * c3f + (3.0 * xi * xi * zeta - zeta**3) * s3f
    e_xi = 3.0 * (xi * xi - zeta * zeta) * c3f + 6.0 * xi * zeta * s3f
    e_zeta = -6.0 * xi * zeta * c3f + 3.0 * (xi * xi - zeta * zeta) * s3f
    e_a = e_zeta * zeta_a
    e_b = e_xi * xi_b + e_zeta * zeta_b
    # Values and alpha/beta gradients of basis terms 2..10 (term 1 is the constant).
    bv = (s2, c0 * c, d, s2 * s2, c, c * s2, c0 * d, e, d * s2)
    ba = (
        s2_a,
        c0_a * c + c0 * c_a,
        d_a,
        2.0 * s2 * s2_a,
        c_a,
        c_a * s2 + c * s2_a,
        c0_a * d + c0 * d_a,
        e_a,
        d_a * s2 + d * s2_a,
    )
    bb = (
        s2_b,
        c0_b * c + c0 * c_b,
        d_b,
        2.0 * s2 * s2_b,
        c_b,
        c_b * s2 + c * s2_b,
        c0_b * d + c0 * d_b,
        e_b,
        d_b * s2 + d * s2_b,
    )
    v, vm = _spline_value(poly, knots, i, t, low, high, j, 0)
    va = 0.0
    vb = 0.0
    for q in range(N_HARMONIC - 1):
        cv, cd = _spline_value(poly, knots, i, t, low, high, j, q + 1)
        v += cv * bv[q]
        vm += cd * bv[q]
        va += cv * ba[q]
        vb += cv * bb[q]
    return v, vm, va, vb


@numba.njit(cache=True)
def _cp_series_chunk(
    lo: int,
    hi: int,
    mach: FloatArray,
    alpha: FloatArray,
    beta: FloatArray,
    cos_phi: FloatArray,
    sin_phi: FloatArray,
    knots: FloatArray,
    poly: FloatArray,
    out: FloatArray,
) -> None:
    """Instants ``lo:hi``; ``out`` is ``(4, n, n_taps)``: Cp, dCp/dM, dCp/da, dCp/db."""
    n_taps = cos_phi.shape[0]
    for k in range(lo, hi):
        geom = _geometry(alpha[k], beta[k])
        i, t, low, high = _locate(knots, mach[k])
        for j in range(n_taps):
            v, vm, va, vb = _tap_cp(geom, cos_phi[j], sin_phi[j], poly, knots, i, t, low, high, j)
            out[0, k, j] = v
            out[1, k, j] = vm
            out[2, k, j] = va
            out[3, k, j] = vb


@numba.njit(cache=True)
def tap_pressure_one(
    knots: FloatArray,
    poly: FloatArray,
    cos_phi: FloatArray,
    sin_phi: FloatArray,
    j: int,
    mach: float,
    alpha: float,
    beta: float,
    p_inf_pa: float,
    gamma: float,
) -> tuple[float, float, float, float]:
    """Pressure of one tap at one instant and its partials: the filters' fast path.

    The same code as the vectorised kernel (:func:`cp_series`) followed by
    eq. 5.6, ``P = P_inf (1 + gamma/2 Cp M^2)``, for tap ``j`` of the splines.

    Returns
    -------
    p_pa, dp_dmach_pa, dp_dalpha_pa_per_rad, dp_dbeta_pa_per_rad : float
    """
    return tap_pressure_trig(knots, poly, cos_phi, sin_phi, j, mach, np.cos(alpha),
                             np.sin(alpha), np.cos(beta), np.sin(beta), p_inf_pa,
                             gamma)  # fmt: skip


@numba.njit(cache=True)
def tap_pressure_trig(
    knots: FloatArray,
    poly: FloatArray,
    cos_phi: FloatArray,
    sin_phi: FloatArray,
    j: int,
    mach: float,
    ca: float,
    sa: float,
    cb: float,
    sb: float,
    p_inf_pa: float,
    gamma: float,
) -> tuple[float, float, float, float]:
    """:func:`tap_pressure_one` from the cosines and sines of alpha and beta
    (``ca, sa, cb, sb``): for a caller that needs them too (the same numbers)."""
    geom = _geometry_trig(ca, sa, cb, sb)
    i, t, low, high = _locate(knots, mach)
    cp, dm, da, db = _tap_cp(geom, cos_phi[j], sin_phi[j], poly, knots, i, t, low, high, j)
    q = 0.5 * gamma * p_inf_pa
    k = q * mach * mach
    return p_inf_pa + k * cp, q * (mach * mach * dm + 2.0 * mach * cp), k * da, k * db


@numba.njit(cache=True, parallel=True)
def _cp_series_kernel(
    mach: FloatArray,
    alpha: FloatArray,
    beta: FloatArray,
    cos_phi: FloatArray,
    sin_phi: FloatArray,
    knots: FloatArray,
    poly: FloatArray,
    out: FloatArray,
) -> None:
    n = mach.shape[0]
    # Chunks so that each thread allocates its scratch once.
    n_chunks = max(1, min(n // 256, 64))
    for c in numba.prange(n_chunks):
        lo = c * n // n_chunks
        hi = (c + 1) * n // n_chunks
        _cp_series_chunk(lo, hi, mach, alpha, beta, cos_phi, sin_phi, knots, poly, out)


def cp_series(
    splines: MachSplines,
    clock_rad: ArrayLike,
    mach: ArrayLike,
    alpha_rad: ArrayLike,
    beta_rad: ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Pressure coefficient of every tap and its partial derivatives.

    Parameters
    ----------
    splines : MachSplines
        Per-tap coefficient splines (``n_taps`` taps).
    clock_rad : array_like, shape (n_taps,)
        Tap clock angles (rad).
    mach, alpha_rad, beta_rad : array_like
        Flight condition; broadcast together to shape ``S``.

    Returns
    -------
    cp, dcp_dmach, dcp_dalpha, dcp_dbeta : ndarray, shape S + (n_taps,)
        ``Cp`` and its derivatives (per unit Mach, per rad).
    """
    m, a, b = np.broadcast_arrays(
        np.asarray(mach, dtype=float),
        np.asarray(alpha_rad, dtype=float),
        np.asarray(beta_rad, dtype=float),
    )
    shape = m.shape
    phi = np.asarray(clock_rad, dtype=float).reshape(-1)
    if phi.shape[0] != splines.n_taps:
        raise ValueError(f"{phi.shape[0]} clock angles for {splines.n_taps} taps")
    mf = np.ascontiguousarray(m, dtype=float).reshape(-1)
    af = np.ascontiguousarray(a, dtype=float).reshape(-1)
    bf = np.ascontiguousarray(b, dtype=float).reshape(-1)
    n = mf.shape[0]
    out = np.empty((4, n, phi.shape[0]))
    if n < _PARALLEL_MIN:
        # Waking the thread pool costs more than a few instants take on one core.
        _cp_series_chunk(0, n, mf, af, bf, np.cos(phi), np.sin(phi), splines.knots, splines.poly,
                         out)  # fmt: skip
    else:
        _cp_series_kernel(mf, af, bf, np.cos(phi), np.sin(phi), splines.knots, splines.poly, out)
    full = (*shape, phi.shape[0])
    return (out[0].reshape(full), out[1].reshape(full), out[2].reshape(full), out[3].reshape(full))


def series_basis(
    alpha_t_rad: ArrayLike, delta_clock_rad: ArrayLike, form: str = "series"
) -> FloatArray:
    """The basis functions of a form, ``(..., 7)`` or ``(..., 10)``: ``dCp/dc_k``.

    Parameters
    ----------
    alpha_t_rad : array_like
        Total angle of attack (rad).
    delta_clock_rad : array_like
        Tap clock angle relative to the wind, ``phi - phi_w`` (rad).
    form : {"series", "harmonic"}
        Eq. 5.3's seven terms, or the harmonic form (module docstring).
    """
    at = np.asarray(alpha_t_rad, dtype=float)
    dd = np.asarray(delta_clock_rad, dtype=float)
    at, dd = np.broadcast_arrays(at, dd)
    c1 = np.cos(dd)
    c2 = np.cos(2.0 * dd)
    if form == "harmonic":
        s = np.sin(at)
        c0 = np.cos(at)
        s2 = s * s
        c = s * c1
        d = s2 * c2
        e = s2 * s * np.cos(3.0 * dd)
        one = np.ones_like(at)
        return np.stack([one, s2, c0 * c, d, s2 * s2, c, c * s2, c0 * d, e, d * s2], axis=-1)
    if form != "series":
        raise ValueError(f"unknown database form {form!r}; known: {', '.join(FORMS)}")
    return np.stack(
        [np.ones_like(at), at, at * at, at * c1, at * at * c1, at * c2, at * at * c2], axis=-1
    )


def evaluate_coefficients(splines: MachSplines, mach: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Coefficients of every tap at Mach ``mach`` and their Mach derivatives.

    Returns
    -------
    coeffs, dcoeffs_dmach : ndarray, shape mach.shape + (n_taps, n_coeffs)
    """
    m = np.asarray(mach, dtype=float)
    flat = np.ascontiguousarray(m.reshape(-1))
    out = np.empty((2, flat.shape[0], splines.n_taps, splines.n_coeffs))
    _coefficients_kernel(flat, splines.knots, splines.poly, out)
    tail = (splines.n_taps, splines.n_coeffs)
    return out[0].reshape(*m.shape, *tail), out[1].reshape(*m.shape, *tail)


@numba.njit(cache=True)
def _coefficients_kernel(
    mach: FloatArray, knots: FloatArray, poly: FloatArray, out: FloatArray
) -> None:
    """Coefficient values and Mach derivatives, the same spline code as the Cp kernel."""
    for k in range(mach.shape[0]):
        i, t, low, high = _locate(knots, mach[k])
        for j in range(poly.shape[2]):
            for q in range(poly.shape[3]):
                out[0, k, j, q], out[1, k, j, q] = _spline_value(poly, knots, i, t, low, high, j, q)


def splines_from_table(mach_knots: ArrayLike, values: ArrayLike) -> MachSplines:
    """Build C2 cubic splines (not-a-knot) through tabulated coefficients.

    Parameters
    ----------
    mach_knots : array_like, shape (K,)
        Strictly increasing Mach grid, ``K >= 4``.
    values : array_like, shape (K, n_taps, n_coeffs)
        Coefficients at the grid (7 for the series, 10 for the harmonic form).
    """
    from scipy.interpolate import CubicSpline

    x = np.asarray(mach_knots, dtype=float)
    y = np.asarray(values, dtype=float)
    cs = CubicSpline(x, y, axis=0, bc_type="not-a-knot", extrapolate=True)
    # scipy stores c[k, i] for (x - x_i)^(3-k); reorder to ascending powers.
    poly = np.ascontiguousarray(np.moveaxis(cs.c[::-1], 0, 1))
    return MachSplines(knots=np.ascontiguousarray(x), poly=poly)
