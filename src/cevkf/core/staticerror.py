"""What a transducer's static error does to its in-flight calibration.

A pressure transducer's static error ``e(P)`` (combined non-linearity,
hysteresis and repeatability, bounded by a data sheet's ``±E`` figure) is a
fixed, smooth function of the pressure it reads. Over the pressure range one
shot covers, it is nearly a straight line ``e(P) ~ d_b + d_s P``, which a
scale-and-bias calibration cannot tell from the transducer's own scale and bias:
the flight determines the *local* line ``(s + d_s, b + d_b)``. Its difference
from the transducer's nominal line has the covariance computed here.

Model: ``e`` is a zero-mean Gaussian process over ``P`` with a squared-exponential
covariance of standard deviation ``E / sqrt(3)`` (the variance of a uniform
error within ``±E``) and correlation length ``full_scale / 8`` (a curve that
turns a few times over the calibrated range). ``(d_s, d_b)`` is the
least-squares line through ``e`` at the pressures the shot reads, a linear map
``L`` of ``e``, so ``Cov = L K L^T`` exactly.

What the line leaves, the curve's *shape* over the pressures read, is expanded in
Legendre polynomials of degrees 2 to :data:`SHAPE_MAX_DEGREE` of the reading
scaled to [-1, 1]; the covariance of those coefficients is again exact (the same
least-squares map), and its eigenvectors are independent *shape components*,
each a one-sigma curve (:func:`shape_components`). The first is nearly the
quadratic of :func:`curvature_basis`; on a wide reading range the cubic one
carries a few per cent of the variance, which a shot's many samples resolve.
"""

from __future__ import annotations

import numpy as np

from cevkf.core.types import FloatArray

STATIC_ERROR_SIGMA_PER_BOUND = 1.0 / np.sqrt(3.0)
STATIC_ERROR_LENGTH_PER_FULL_SCALE = 1.0 / 8.0


def static_error_kernel(p_pa: FloatArray, bound_pa: float, full_scale_pa: float) -> FloatArray:
    """Prior covariance (Pa^2) of the static error at pressures ``p_pa`` (m,)."""
    sig = STATIC_ERROR_SIGMA_PER_BOUND * bound_pa
    ell = STATIC_ERROR_LENGTH_PER_FULL_SCALE * full_scale_pa
    d = (p_pa[:, None] - p_pa[None, :]) / ell
    out: FloatArray = sig * sig * np.exp(-0.5 * d * d)
    return out


def local_line_covariance(p_pa: FloatArray, bound_pa: float, full_scale_pa: float) -> FloatArray:
    """Covariance of the static error's least-squares line over the pressures read.

    Parameters
    ----------
    p_pa : ndarray (m,)
        Pressures the transducer read during the shot (Pa), e.g. quantiles of its
        samples; at least two distinct values.
    bound_pa : float
        Data-sheet static error bound ``E`` (Pa); 0 gives a zero matrix.
    full_scale_pa : float
        Full-scale range (Pa), which sets the curve's correlation length.

    Returns
    -------
    ndarray (2, 2)
        Covariance of ``(d_s, d_b)``: slope (dimensionless, a scale-factor error)
        and intercept at zero reading (Pa).
    """
    p = np.asarray(p_pa, dtype=float)
    if bound_pa <= 0.0 or p.shape[0] < 2 or np.ptp(p) <= 0.0:
        return np.zeros((2, 2))
    # Centre and scale the design matrix for conditioning, then map back.
    mid, half = 0.5 * (p.max() + p.min()), 0.5 * np.ptp(p)
    a = np.column_stack([(p - mid) / half, np.ones_like(p)])
    q, r = np.linalg.qr(a)
    lmap = np.linalg.solve(r, q.T)  # (2, m): the least-squares line of a curve
    # (slope per unit u, value at mid) -> (slope per Pa, intercept at P = 0).
    back = np.array([[1.0 / half, 0.0], [-mid / half, 1.0]])
    full = back @ lmap
    out: FloatArray = full @ static_error_kernel(p, bound_pa, full_scale_pa) @ full.T
    return 0.5 * (out + out.T)


def curvature_basis(p_pa: FloatArray, mid_pa: float, half_pa: float) -> FloatArray:
    """The quadratic the static error leaves beyond its local line: ``u^2 - 1/3``.

    ``u = (p - mid) / half`` spans [-1, 1] over the pressures a tap read; the
    basis is orthogonal to straight lines over that span.
    """
    u = (np.asarray(p_pa, dtype=float) - mid_pa) / half_pa
    out: FloatArray = u * u - 1.0 / 3.0
    return out


def curvature_sigma(
    p_pa: FloatArray, bound_pa: float, full_scale_pa: float
) -> tuple[float, float, float]:
    """Standard deviation (Pa) of the static error's curvature over the pressures read.

    The coefficient ``c`` of :func:`curvature_basis` in the least-squares fit of a
    line plus that quadratic to the static error at ``p_pa`` (the line is absorbed
    by the scale and bias; the curvature is what is left, correlated over the
    whole shot). Returns ``(sigma_c, mid, half)``.
    """
    p = np.asarray(p_pa, dtype=float)
    if p.shape[0] < 3 or np.ptp(p) <= 0.0:
        return 0.0, float(np.mean(p)) if p.size else 0.0, 1.0
    mid, half = 0.5 * (p.max() + p.min()), 0.5 * np.ptp(p)
    if bound_pa <= 0.0:
        return 0.0, float(mid), float(half)
    u = (p - mid) / half
    a = np.column_stack([u, np.ones_like(p), curvature_basis(p, mid, half)])
    q, r = np.linalg.qr(a)
    row = np.linalg.solve(r, q.T)[2]
    var = float(row @ static_error_kernel(p, bound_pa, full_scale_pa) @ row)
    return float(np.sqrt(max(var, 0.0))), float(mid), float(half)


# Legendre degrees of the shape beyond the line: 2 .. SHAPE_MAX_DEGREE.
SHAPE_MAX_DEGREE = 6
# Shape components are kept, largest first, until they carry this share of the shape's
# variance (the rest is below a per-mille of it), at most SHAPE_MAX_TERMS of them.
SHAPE_SHARE = 0.999
SHAPE_MAX_TERMS = 3


def shape_basis(
    p_pa: FloatArray, mid_pa: float, half_pa: float, coefficients: FloatArray
) -> FloatArray:
    """``sum_d c_d P_d(u)`` over Legendre degrees ``d = 2 ..``, ``u = (p - mid) / half``.

    ``coefficients[i]`` multiplies the Legendre polynomial of degree ``i + 2``.
    """
    u = (np.asarray(p_pa, dtype=float) - mid_pa) / half_pa
    c = np.concatenate([[0.0, 0.0], np.asarray(coefficients, dtype=float)])
    out: FloatArray = np.asarray(np.polynomial.legendre.legval(u, c), dtype=float)
    return out


def shape_components(
    p_pa: FloatArray,
    bound_pa: float,
    full_scale_pa: float,
    *,
    max_degree: int = SHAPE_MAX_DEGREE,
    share: float = SHAPE_SHARE,
    max_terms: int = SHAPE_MAX_TERMS,
) -> tuple[float, float, FloatArray]:
    """Independent one-sigma shapes of the static error beyond its line, largest first.

    The coefficients ``c`` of Legendre degrees 2 .. ``max_degree`` (of ``u``, the
    reading scaled to [-1, 1] over ``p_pa``) in the least-squares fit of a line
    plus those polynomials to the static error at ``p_pa`` are a linear map ``R``
    of the curve, so ``Cov(c) = R K R^T`` exactly. Its eigenvectors scaled by the
    square roots of their eigenvalues are independent one-sigma shapes; those that
    carry ``share`` of the trace are returned (at most ``max_terms``).

    Returns
    -------
    mid_pa, half_pa : float
        Centre and half-width of the readings (Pa): ``u = (p - mid) / half``.
    components : ndarray (k, max_degree - 1)
        Row ``i``: Legendre coefficients (Pa) of degrees 2 .. ``max_degree`` of
        component ``i`` (see :func:`shape_basis`); ``k = 0`` without a bound or a
        range.
    """
    p = np.asarray(p_pa, dtype=float)
    nd = max_degree - 1
    if p.shape[0] < max_degree + 1 or np.ptp(p) <= 0.0:
        mid = float(np.mean(p)) if p.size else 0.0
        return mid, 1.0, np.zeros((0, nd))
    mid, half = 0.5 * (p.max() + p.min()), 0.5 * np.ptp(p)
    if bound_pa <= 0.0:
        return float(mid), float(half), np.zeros((0, nd))
    u = (p - mid) / half
    a = np.polynomial.legendre.legvander(u, max_degree)
    q, r = np.linalg.qr(a)
    rows = np.linalg.solve(r, q.T)[2:]
    cov = rows @ static_error_kernel(p, bound_pa, full_scale_pa) @ rows.T
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    order = np.argsort(w)[::-1]
    w, v = np.clip(w[order], 0.0, None), v[:, order]
    total = float(np.sum(w))
    if total <= 0.0:
        return float(mid), float(half), np.zeros((0, nd))
    k = int(np.searchsorted(np.cumsum(w) / total, share) + 1)
    k = min(k, max_terms, nd)
    comps: FloatArray = (v[:, :k] * np.sqrt(w[:k])).T
    return float(mid), float(half), comps


def shape_line_covariance(
    p_pa: FloatArray, bound_pa: float, full_scale_pa: float, components: FloatArray
) -> FloatArray:
    """Covariance of each shape component's unit amplitude with the local line (k, 2).

    The local line ``(d_s, d_b)`` (:func:`local_line_covariance`) and the shape
    coefficients (:func:`shape_components`) are two least-squares maps of the same
    curve, so they are correlated (``|rho|`` 0.3-0.7 on a shot's readings): with
    ``L`` and ``R`` the maps and ``K`` the curve's covariance, ``Cov(d, c) = L K R^T``,
    and component ``i`` (``c = sum_i z_i comp_i``, ``z_i`` of unit variance) has
    ``Cov(d, z_i) = L K R^T comp_i / |comp_i|^2``. Row ``i``: ``(Cov(d_s, z_i),
    Cov(d_b, z_i))``.
    """
    comps = np.asarray(components, dtype=float)
    k = comps.shape[0]
    p = np.asarray(p_pa, dtype=float)
    if k == 0 or bound_pa <= 0.0 or np.ptp(p) <= 0.0:
        return np.zeros((k, 2))
    mid, half = 0.5 * (p.max() + p.min()), 0.5 * np.ptp(p)
    u = (p - mid) / half
    a_line = np.column_stack([u, np.ones_like(p)])
    q, r = np.linalg.qr(a_line)
    back = np.array([[1.0 / half, 0.0], [-mid / half, 1.0]])
    line_map = back @ np.linalg.solve(r, q.T)  # (2, m)
    a = np.polynomial.legendre.legvander(u, comps.shape[1] + 1)
    q2, r2 = np.linalg.qr(a)
    rows = np.linalg.solve(r2, q2.T)[2:]  # (nd, m): the shape coefficients
    cross = line_map @ static_error_kernel(p, bound_pa, full_scale_pa) @ rows.T  # (2, nd)
    norm2 = np.sum(comps * comps, axis=1)
    out: FloatArray = (cross @ comps.T / norm2).T
    return out
