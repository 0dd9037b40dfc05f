"""Compressible-flow relations for a calorically perfect gas (NACA Report 1135).

All functions are vectorised over Mach number ``mach`` and ratio of specific
heats ``gamma``. The stagnation pressure a forward-facing tap sees is the
isentropic one below Mach 1 and the Rayleigh pitot value (total pressure
behind a normal shock) above it; the two agree at Mach 1 up to the second
derivative, because the total-pressure loss of a weak shock is third order in
``M - 1``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cevkf.core.types import FloatArray

GAMMA_AIR = 1.4


def isentropic_pressure_ratio(mach: ArrayLike, gamma: ArrayLike = GAMMA_AIR) -> FloatArray:
    """Static-to-total pressure ratio ``p / p0`` of isentropic flow.

    Parameters
    ----------
    mach : array_like
        Mach number (dimensionless).
    gamma : array_like, optional
        Ratio of specific heats.

    Returns
    -------
    ndarray
        ``p / p0 = (1 + (gamma - 1)/2 M^2)^(-gamma/(gamma - 1))``.
    """
    m = np.asarray(mach, dtype=float)
    g = np.asarray(gamma, dtype=float)
    return np.asarray((1.0 + 0.5 * (g - 1.0) * m * m) ** (-g / (g - 1.0)), dtype=float)


def normal_shock_total_pressure_ratio(mach: ArrayLike, gamma: ArrayLike = GAMMA_AIR) -> FloatArray:
    """Total-pressure ratio ``p02 / p01`` across a normal shock, for ``mach >= 1``.

    Parameters
    ----------
    mach : array_like
        Upstream Mach number (>= 1).
    gamma : array_like, optional
        Ratio of specific heats.

    Returns
    -------
    ndarray
        ``p02 / p01``; 1 at Mach 1.
    """
    m = np.asarray(mach, dtype=float)
    g = np.asarray(gamma, dtype=float)
    m2 = m * m
    a = ((g + 1.0) * m2 / ((g - 1.0) * m2 + 2.0)) ** (g / (g - 1.0))
    b = ((g + 1.0) / (2.0 * g * m2 - (g - 1.0))) ** (1.0 / (g - 1.0))
    return np.asarray(a * b, dtype=float)


def _pitot_ratio_and_derivative(
    m: NDArray[np.float64], g: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rayleigh pitot ``p02/p_inf`` and its Mach derivative (supersonic branch)."""
    m2 = m * m
    d = 4.0 * g * m2 - 2.0 * (g - 1.0)
    a = (g + 1.0) ** 2 * m2 / d
    b = (1.0 - g + 2.0 * g * m2) / (g + 1.0)
    e = g / (g - 1.0)
    r = a**e * b
    da = -4.0 * (g - 1.0) * (g + 1.0) ** 2 * m / (d * d)
    db = 4.0 * g * m / (g + 1.0)
    return r, r * (e * da / a + db / b)


def _isentropic_ratio_and_derivative(
    m: NDArray[np.float64], g: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Isentropic ``p0/p_inf`` and its Mach derivative (subsonic branch)."""
    base = 1.0 + 0.5 * (g - 1.0) * m * m
    r = base ** (g / (g - 1.0))
    return r, g * m * base ** (1.0 / (g - 1.0))


def stagnation_pressure_ratio_and_derivative(
    mach: ArrayLike, gamma: ArrayLike = GAMMA_AIR
) -> tuple[FloatArray, FloatArray]:
    """Stagnation-to-ambient pressure ratio a forward tap sees, with ``d/dM``.

    Isentropic ``p0/p_inf`` below Mach 1, Rayleigh pitot ``p02/p_inf`` at and
    above Mach 1.

    Parameters
    ----------
    mach : array_like
        Free-stream Mach number (> 0).
    gamma : array_like, optional
        Ratio of specific heats.

    Returns
    -------
    ratio, dratio_dmach : ndarray
        ``p_stag / p_inf`` and its derivative with respect to Mach.
    """
    m, g = np.broadcast_arrays(np.asarray(mach, dtype=float), np.asarray(gamma, dtype=float))
    sup = m >= 1.0
    r_sub, d_sub = _isentropic_ratio_and_derivative(m, g)
    # Evaluate the pitot branch only at M >= 1 values to avoid spurious warnings.
    m_sup = np.where(sup, m, 1.0)
    r_sup, d_sup = _pitot_ratio_and_derivative(m_sup, g)
    return np.where(sup, r_sup, r_sub), np.where(sup, d_sup, d_sub)


def stagnation_pressure_ratio(mach: ArrayLike, gamma: ArrayLike = GAMMA_AIR) -> FloatArray:
    """Stagnation-to-ambient pressure ratio ``p_stag / p_inf`` (see above)."""
    return stagnation_pressure_ratio_and_derivative(mach, gamma)[0]


def cp_max_and_derivative(
    mach: ArrayLike, gamma: ArrayLike = GAMMA_AIR
) -> tuple[FloatArray, FloatArray]:
    """Stagnation pressure coefficient ``Cp_max(M)`` and ``dCp_max/dM``.

    ``Cp_max = 2 (p_stag/p_inf - 1) / (gamma M^2)``.

    Parameters
    ----------
    mach : array_like
        Free-stream Mach number (> 0).
    gamma : array_like, optional
        Ratio of specific heats.

    Returns
    -------
    cp_max, dcp_max_dmach : ndarray
    """
    m = np.asarray(mach, dtype=float)
    g = np.asarray(gamma, dtype=float)
    r, dr = stagnation_pressure_ratio_and_derivative(m, g)
    cp = 2.0 * (r - 1.0) / (g * m * m)
    dcp = 2.0 * dr / (g * m * m) - 4.0 * (r - 1.0) / (g * m**3)
    return np.asarray(cp, dtype=float), np.asarray(dcp, dtype=float)


def cp_max(mach: ArrayLike, gamma: ArrayLike = GAMMA_AIR) -> FloatArray:
    """Stagnation pressure coefficient ``Cp_max(M)``; see :func:`cp_max_and_derivative`."""
    return cp_max_and_derivative(mach, gamma)[0]


def mach_from_stagnation_ratio(
    ratio: ArrayLike,
    gamma: ArrayLike = GAMMA_AIR,
    *,
    tol: float = 1e-13,
    max_iter: int = 60,
) -> FloatArray:
    """Invert :func:`stagnation_pressure_ratio`: Mach from ``p_stag / p_inf``.

    The subsonic branch inverts in closed form; the supersonic branch (ratio at
    or above the sonic value) by safeguarded Newton iteration on the Rayleigh
    pitot formula, which is monotone in Mach.

    Parameters
    ----------
    ratio : array_like
        ``p_stag / p_inf`` (>= 1). Values below 1 are not physical and give NaN.
    gamma : array_like, optional
        Ratio of specific heats.
    tol : float, optional
        Relative tolerance on Mach for the Newton iteration.
    max_iter : int, optional
        Iteration cap.

    Returns
    -------
    ndarray
        Mach number; NaN where ``ratio < 1`` or not finite.
    """
    r, g = np.broadcast_arrays(np.asarray(ratio, dtype=float), np.asarray(gamma, dtype=float))
    r = r.astype(float, copy=True)
    g = g.astype(float, copy=True)
    bad = ~np.isfinite(r) | (r < 1.0)
    r_safe = np.where(bad, 1.0, r)
    e = (g - 1.0) / g
    m_sub = np.sqrt(np.maximum(2.0 / (g - 1.0) * (r_safe**e - 1.0), 0.0))
    r_sonic = (0.5 * (g + 1.0)) ** (g / (g - 1.0))
    sup = r_safe >= r_sonic
    # Supersonic start: r(M) = C M^2 (1 - k/M^2)^(1 - gamma/(gamma-1)) > C M^2
    # with C its large-Mach limit, so sqrt(r/C) lies above the root; Newton on
    # the convex, increasing r(M) then converges monotonically from above.
    c_lim = ((g + 1.0) ** 2 / (4.0 * g)) ** (g / (g - 1.0)) * 2.0 * g / (g + 1.0)
    m = np.where(sup, np.maximum(np.sqrt(r_safe / c_lim), 1.0), 1.0)
    for _ in range(max_iter):
        f, df = _pitot_ratio_and_derivative(m, g)
        step = np.where(sup, (f - r_safe) / df, 0.0)
        m = np.maximum(m - step, 1.0)
        if np.all(np.abs(step) <= tol * m):
            break
    out = np.where(sup, m, m_sub)
    return np.asarray(np.where(bad, np.nan, out), dtype=float)
