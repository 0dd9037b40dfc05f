"""Exact modified-Newtonian and FADS-style epsilon-Newtonian pressure coefficients.

    cos eta = cos aT cos lambda + sin aT sin lambda cos(phi - phi_w)
            = n . V/|V|
    Cp      = Cp_max(M) (max(cos eta, 0)^2 + eps(M) sin^2 eta)

``eps = 0`` is modified Newtonian theory; a Mach-dependent ``eps`` is the
flush-air-data (FADS) calibration of Whitmore and co-workers, used here as an
independent "truth" model so that the estimator's fitted seven-term table
carries real model error. ``max(cos eta, 0)^2`` is C1 at the shadow boundary.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from cevkf.core.flow import GAMMA_AIR, cp_max_and_derivative
from cevkf.core.types import FloatArray

EpsilonFn = Callable[[FloatArray], tuple[FloatArray, FloatArray]]
"""``eps(M) -> (eps, d eps / dM)``, vectorised over Mach."""


def fads_epsilon(mach: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Default Mach-dependent FADS calibration ``eps(M)`` and its derivative.

    ``eps(M) = 0.02 + 0.06 exp(-((M - 1) / 0.45)^2)``: small and positive, as
    flush-air-data calibrations on blunt forebodies are, largest through the
    transonic range where Newtonian theory is worst and tending to 0.02 in the
    hypersonic limit. It is a stand-in for a vehicle-specific calibration, chosen
    so that simulated shots carry model error of the order the thesis reports
    between CFD and its fitted model (1-3 % of Cp).
    """
    m = np.asarray(mach, dtype=float)
    x = (m - 1.0) / 0.45
    bump = 0.06 * np.exp(-x * x)
    return 0.02 + bump, bump * (-2.0 * x / 0.45)


def zero_epsilon(mach: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``eps = 0``: plain modified Newtonian theory."""
    z = np.zeros_like(np.asarray(mach, dtype=float))
    return z, z.copy()


def impact_cosine(
    alpha_rad: ArrayLike, beta_rad: ArrayLike, cone_rad: ArrayLike, clock_rad: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Each tap's Newtonian impact cosine ``cos eta = n . V/|V|`` and its alpha, beta partials.

    ``alpha_rad, beta_rad`` broadcast to ``S``; ``cone_rad, clock_rad`` (n_taps,); the
    results have shape ``S + (n_taps,)``.
    """
    a = np.asarray(alpha_rad, dtype=float)[..., None]
    b = np.asarray(beta_rad, dtype=float)[..., None]
    lam = np.asarray(cone_rad, dtype=float).reshape(-1)
    phi = np.asarray(clock_rad, dtype=float).reshape(-1)
    cl, sl = np.cos(lam), np.sin(lam)
    cf, sf = np.cos(phi), np.sin(phi)
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    # n . V/|V| with V/|V| = (ca cb, sb, sa cb)
    ce = cl * ca * cb + sl * (cf * sb + sf * sa * cb)
    ce_a = cl * (-sa * cb) + sl * sf * ca * cb
    ce_b = cl * (-ca * sb) + sl * (cf * cb - sf * sa * sb)
    return ce, ce_a, ce_b


def newtonian_cp(
    mach: ArrayLike,
    alpha_rad: ArrayLike,
    beta_rad: ArrayLike,
    cone_rad: ArrayLike,
    clock_rad: ArrayLike,
    *,
    gamma: ArrayLike = GAMMA_AIR,
    epsilon: EpsilonFn = zero_epsilon,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Epsilon-Newtonian ``Cp`` of each tap and its partial derivatives.

    Parameters
    ----------
    mach, alpha_rad, beta_rad : array_like
        Flight condition, broadcast to shape ``S``.
    cone_rad, clock_rad : array_like, shape (n_taps,)
        Tap cone and clock angles (rad).
    gamma : array_like, optional
        Ratio of specific heats (broadcast with ``S``).
    epsilon : callable, optional
        ``eps(M)`` model; default plain Newtonian.

    Returns
    -------
    cp, dcp_dmach, dcp_dalpha, dcp_dbeta : ndarray, shape S + (n_taps,)
    """
    m = np.asarray(mach, dtype=float)[..., None]
    g = np.asarray(gamma, dtype=float)[..., None]
    ce, ce_a, ce_b = impact_cosine(alpha_rad, beta_rad, cone_rad, clock_rad)
    cmax, dcmax = cp_max_and_derivative(m, g)
    eps, deps = epsilon(np.asarray(m, dtype=float))
    pos = np.maximum(ce, 0.0)
    f = pos * pos + eps * (1.0 - ce * ce)
    df_dce = 2.0 * pos - 2.0 * eps * ce
    cp = cmax * f
    dcp_dm = dcmax * f + cmax * deps * (1.0 - ce * ce)
    dcp_da = cmax * df_dce * ce_a
    dcp_db = cmax * df_dce * ce_b
    shape = np.broadcast_shapes(cp.shape, dcp_dm.shape, dcp_da.shape, dcp_db.shape)
    return (
        np.broadcast_to(cp, shape).copy(),
        np.broadcast_to(dcp_dm, shape).copy(),
        np.broadcast_to(dcp_da, shape).copy(),
        np.broadcast_to(dcp_db, shape).copy(),
    )


def newtonian_cp_total(
    mach: ArrayLike,
    alpha_t_rad: ArrayLike,
    delta_clock_rad: ArrayLike,
    cone_rad: ArrayLike,
    *,
    gamma: ArrayLike = GAMMA_AIR,
    epsilon: EpsilonFn = zero_epsilon,
) -> FloatArray:
    """Epsilon-Newtonian ``Cp`` from total angle of attack and clock angle relative to wind.

    All arguments broadcast together; this is the form the table fit samples.
    """
    at = np.asarray(alpha_t_rad, dtype=float)
    dd = np.asarray(delta_clock_rad, dtype=float)
    lam = np.asarray(cone_rad, dtype=float)
    m = np.asarray(mach, dtype=float)
    ce = np.cos(at) * np.cos(lam) + np.sin(at) * np.sin(lam) * np.cos(dd)
    cmax, _ = cp_max_and_derivative(m, gamma)
    eps, _ = epsilon(m)
    pos = np.maximum(ce, 0.0)
    return np.asarray(cmax * (pos * pos + eps * (1.0 - ce * ce)), dtype=float)
