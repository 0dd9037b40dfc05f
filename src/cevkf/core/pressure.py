"""From pressure coefficient to tap pressure (thesis eq. 5.6) with derivatives.

    P = P_inf (1 + (gamma / 2) Cp M^2)

needs only the ambient static pressure and gamma, not temperature or density.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from cevkf.core.types import FloatArray


def pressure_from_cp(
    cp: FloatArray,
    dcp_dmach: FloatArray,
    dcp_dalpha: FloatArray,
    dcp_dbeta: FloatArray,
    mach: ArrayLike,
    p_inf_pa: ArrayLike,
    gamma: ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Tap pressures and their derivatives from ``Cp`` and its derivatives.

    Parameters
    ----------
    cp, dcp_dmach, dcp_dalpha, dcp_dbeta : ndarray, shape S + (n_taps,)
        Pressure coefficient and its partials (per unit Mach, per rad).
    mach, p_inf_pa, gamma : array_like
        Broadcastable to ``S``: Mach, ambient static pressure (Pa), gamma.

    Returns
    -------
    p_pa, dp_dmach_pa, dp_dalpha_pa_per_rad, dp_dbeta_pa_per_rad : ndarray
    """
    dm, da, db = (np.array(a, dtype=float, copy=True) for a in (dcp_dmach, dcp_dalpha, dcp_dbeta))
    p = pressure_from_cp_inplace(cp, dm, da, db, mach, p_inf_pa, gamma)
    return p, dm, da, db


def pressure_from_cp_inplace(
    cp: FloatArray,
    dcp_dmach: FloatArray,
    dcp_dalpha: FloatArray,
    dcp_dbeta: FloatArray,
    mach: ArrayLike,
    p_inf_pa: ArrayLike,
    gamma: ArrayLike,
) -> FloatArray:
    """As :func:`pressure_from_cp`, overwriting the three derivative arrays.

    The derivative arrays become ``dP/dM``, ``dP/dalpha``, ``dP/dbeta`` (Pa);
    the pressure is returned as a new array and ``cp`` is left unchanged. This
    saves the allocations that dominate on large batches.
    """
    m = np.asarray(mach, dtype=float)[..., None]
    pinf = np.asarray(p_inf_pa, dtype=float)[..., None]
    g = np.asarray(gamma, dtype=float)[..., None]
    q_over = 0.5 * g * pinf
    k = q_over * m * m
    dcp_dmach *= m * m
    dcp_dmach += (2.0 * m) * cp
    dcp_dmach *= q_over
    dcp_dalpha *= k
    dcp_dbeta *= k
    p: FloatArray = cp * k
    p += pinf
    return p


def cp_from_pressure(
    p_pa: ArrayLike, mach: ArrayLike, p_inf_pa: ArrayLike, gamma: ArrayLike
) -> FloatArray:
    """Inverse of eq. 5.6: ``Cp = (P - P_inf) / (gamma/2 P_inf M^2)``."""
    p = np.asarray(p_pa, dtype=float)
    m = np.asarray(mach, dtype=float)
    pinf = np.asarray(p_inf_pa, dtype=float)
    g = np.asarray(gamma, dtype=float)
    return np.asarray((p - pinf) / (0.5 * g * pinf * m * m), dtype=float)
