"""The transducers' static error in a shot's reported calibration.

The estimators fit each tap's *local* line (scale and bias over the pressures
this shot read); a transducer's static error curve shifts that line from the
transducer's own by an amount no flight can separate
(:mod:`cevkf.core.staticerror`). Reported scale and bias are compared with the
transducer's calibration, so their covariance gets that shift's covariance
added; the flight parameters are unaffected (the local line is what the
pressures obey).

What is left beyond the local line, the curve's shape over the shot's
pressures, is an error correlated over the whole shot that more samples do not
average away. It is carried as consider covariance: each tap's independent
shape components (:func:`cevkf.core.staticerror.shape_components`: nearly the
quadratic, then the cubic) are parameters the estimators do not estimate, and
their effect on every output is the estimators' own linear response to them,
measured by running them once more on the readings with one component's
one-sigma curve added to its tap (:func:`shape_terms`,
:func:`perturbed_readings`, :func:`outer_sum`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from cevkf.core.staticerror import (
    local_line_covariance,
    shape_basis,
    shape_components,
    shape_line_covariance,
)
from cevkf.core.types import FloatArray
from cevkf.estimators.batch import Prior
from cevkf.layouts import TapLayout
from cevkf.shot.model import Calibration


@dataclass(frozen=True)
class ShapeTerm:
    """One one-sigma shape component of a tap's static error beyond its local line.

    ``e(p) = sum_d c_d P_d(u)`` over Legendre degrees ``d = 2 ..``,
    ``u = (p - mid) / half`` (:func:`cevkf.core.staticerror.shape_basis`).
    """

    tap: int
    mid_pa: float
    half_pa: float
    coefficients_pa: FloatArray
    # Covariance of the component's unit amplitude with the tap's local-line shift
    # (d_s, d_b) (:func:`cevkf.core.staticerror.shape_line_covariance`).
    line_cov: FloatArray = dataclasses.field(default_factory=lambda: np.zeros(2))

    def __call__(self, p_pa: FloatArray) -> FloatArray:
        """The component's error (Pa) at readings ``p_pa`` (Pa)."""
        return shape_basis(p_pa, self.mid_pa, self.half_pa, self.coefficients_pa)


# Quantiles of a tap's readings that stand for its samples in the line fit.
N_QUANTILES = 65


def instant_readings(y_pa: FloatArray, weight: FloatArray) -> list[FloatArray]:
    """Usable readings (Pa) of every tap from per-instant tables (N, n); weight 0 is unusable."""
    return [y_pa[weight[:, j] > 0, j] for j in range(y_pa.shape[1])]


def _reading_quantiles(readings: FloatArray, minimum: int) -> FloatArray | None:
    """:data:`N_QUANTILES` quantiles of a tap's finite readings; None below ``minimum``."""
    r = np.asarray(readings, dtype=float)
    r = r[np.isfinite(r)]
    if r.shape[0] < minimum:
        return None
    out: FloatArray = np.quantile(r, np.linspace(0.0, 1.0, N_QUANTILES))
    return out


def static_error_covariance(
    layout: TapLayout, cal: Calibration, readings: Sequence[FloatArray]
) -> FloatArray:
    """Covariance (2n, 2n) of the local lines' shift, in the order (s_1..s_n, b_1..b_n).

    Parameters
    ----------
    layout : TapLayout
        The taps (full scale of each).
    cal : Calibration
        Their static error bounds (the default where the shot gives none).
    readings : sequence of ndarray
        What each tap read during the shot (Pa); a tap with fewer than two
        distinct readings gets no term.
    """
    n = layout.n_taps
    bounds = cal.static_error_bounds(layout.full_scale_pa)
    out = np.zeros((2 * n, 2 * n))
    for j in range(n):
        q = _reading_quantiles(readings[j], 2)
        if q is None:
            continue
        c = local_line_covariance(q, float(bounds[j]), float(layout.full_scale_pa[j]))
        idx = np.array([j, n + j])
        out[np.ix_(idx, idx)] = c
    return out


def local_prior(prior: Prior, static_cov: FloatArray) -> Prior:
    """The a priori of the local lines: the transducers' calibration ``G`` plus the shift's
    covariance ``S``, correlations and all (each tap's scale and bias shift along one
    direction: -0.85 to -0.9); :func:`nominal_calibration` undoes exactly this widening.

    Taps without a finite calibration prior keep none (``S`` is not added to them).
    """
    g = prior.g_covariance()
    finite = np.isfinite(np.diag(g))
    if not np.any(static_cov) or not np.all(finite):
        var = prior.g_sigma**2 + np.diag(static_cov)
        return dataclasses.replace(prior, g_sigma=np.sqrt(var), g_cov=None)
    cov = g + static_cov
    return dataclasses.replace(prior, g_sigma=np.sqrt(np.diag(cov)), g_cov=cov)


def nominal_calibration(
    g_local: FloatArray,
    cov_local: FloatArray,
    prior: Prior,
    static_cov: FloatArray,
    estimated: np.ndarray,
    nominal_sigma: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """The transducers' own scale and bias from the estimated local lines.

    With ``g' = g + d``, ``g ~ N(mu, G)`` (the transducers' calibration) and the
    shift ``d ~ N(0, S)`` independent of it, the data inform ``g'`` only, so

        E[g | data] = mu + K (g'_hat - mu),   Cov = G - K G + K P' K^T,
        K = G (G + S)^-1,

    exact for the linear-Gaussian problem whose prior on ``g'`` is ``G + S``.

    Parameters
    ----------
    g_local, cov_local : ndarray (2n,), (2n, 2n)
        The estimated local lines and their covariance ``P'``.
    prior : Prior
        The a priori the estimator used (:func:`local_prior`: ``G + diag S``).
    static_cov : ndarray (2n, 2n)
        ``S`` (:func:`static_error_covariance`).
    estimated : ndarray of bool (2n,)
        Parameters the estimator fitted; the others (held at the prior mean) get
        the transducers' own prior variance.
    nominal_sigma : ndarray (2n,), optional
        The transducers' own a priori sigma, ``sqrt(G)`` (default: recovered from
        ``prior`` as ``sqrt(prior.g_sigma^2 - diag S)``).
    """
    est = np.asarray(estimated, dtype=bool)
    keep = np.flatnonzero(est)
    g, cov = np.array(g_local, dtype=float), np.array(cov_local, dtype=float)
    # Held at the prior: the transducers' calibration itself, with its own variance.
    held = np.flatnonzero(~est)
    g_var = (
        prior.g_sigma**2 - np.diag(static_cov)
        if nominal_sigma is None
        else np.asarray(nominal_sigma, dtype=float) ** 2
    )
    # The estimators' prior must be G + S (local_prior): the same S is undone here.
    cov[held, held] = g_var[held]
    if keep.size == 0 or not np.any(static_cov[np.ix_(keep, keep)]):
        return g, cov
    if not np.all(np.isfinite(prior.g_sigma[keep])):
        # No prior on some: K = I, the shift's covariance simply adds.
        return g, against_nominal(cov, static_cov, est)
    s = static_cov[np.ix_(keep, keep)]
    gam = np.diag(g_var[keep])
    # K^T = (G + S)^-1 G by a Cholesky solve (G + S is a covariance).
    kt = cho_solve(cho_factor(gam + s), gam)
    k = kt.T
    mu = prior.g_mean[keep]
    g[keep] = mu + k @ (g[keep] - mu)
    # Rows and columns of the fitted parameters map by K; those held at the prior stay.
    m = np.eye(g.shape[0])
    m[np.ix_(keep, keep)] = k
    cov = m @ cov @ m.T
    cov[np.ix_(keep, keep)] += gam - k @ gam
    return g, 0.5 * (cov + cov.T)


def against_nominal(g_cov: FloatArray, static_cov: FloatArray, estimated: np.ndarray) -> FloatArray:
    """Covariance of the estimated calibration against the transducers' own lines.

    Parameters not estimated (held at their prior) are the transducers' prior
    calibration already and get nothing added.
    """
    keep = np.asarray(estimated, dtype=bool)
    add = static_cov * keep[:, None] * keep[None, :]
    out: FloatArray = g_cov + add
    return out


def local_line_columns(
    local: tuple[FloatArray, FloatArray] | None, cal: Calibration, layout: TapLayout
) -> dict[str, FloatArray]:
    """``taps.csv`` columns of the local lines (the fit itself) and the static error bound."""
    n = layout.n_taps
    nan = np.full(2 * n, np.nan)
    g, cov = (nan, np.diag(nan)) if local is None else local
    sig = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return {
        "scale_local": g[:n],
        "scale_local_sigma": sig[:n],
        "bias_local_pa": g[n:],
        "bias_local_sigma_pa": sig[n:],
        "static_error_pa": cal.static_error_bounds(layout.full_scale_pa),
    }


def shape_terms(
    layout: TapLayout, cal: Calibration, readings: Sequence[FloatArray]
) -> list[ShapeTerm]:
    """Every tap's static-error shape components (taps without a static error have none)."""
    bounds = cal.static_error_bounds(layout.full_scale_pa)
    out = []
    for j in range(layout.n_taps):
        q = _reading_quantiles(readings[j], 3)
        if q is None:
            continue
        fs = float(layout.full_scale_pa[j])
        mid, half, comps = shape_components(q, float(bounds[j]), fs)
        cross = shape_line_covariance(q, float(bounds[j]), fs, comps)
        out += [ShapeTerm(j, mid, half, c, cross[i]) for i, c in enumerate(comps)]
    return out


def line_shape_cross(
    terms: Sequence[ShapeTerm], responses: Sequence[FloatArray], n_taps: int
) -> FloatArray:
    """The calibration's covariance terms between the local lines' shift and the shapes.

    A shape component of amplitude ``z_i`` moves the estimated local lines by
    ``z_i r_i`` (its response) and is correlated with the lines' own shift ``d``
    (``Cov(d, z_i)``, :attr:`ShapeTerm.line_cov`): the error of the lines against
    the transducers' own carries ``sum_i (Cov(d, z_i) r_i^T + r_i Cov(z_i, d))``
    beyond the two parts' own covariances (2n, 2n), in the order (s..., b...).
    """
    out = np.zeros((2 * n_taps, 2 * n_taps))
    for term, r in zip(terms, responses, strict=True):
        c = np.zeros(2 * n_taps)
        c[term.tap], c[n_taps + term.tap] = term.line_cov
        out += np.outer(c, r) + np.outer(r, c)
    return out


def perturbed_readings(values: FloatArray, tap: np.ndarray, term: ShapeTerm) -> FloatArray:
    """``values`` with ``term``'s one-sigma shape added to its tap's samples."""
    out = np.array(values, dtype=float)
    mine = tap == term.tap
    out[mine] += term(out[mine])
    return out


def outer_sum(deltas: Sequence[FloatArray]) -> FloatArray:
    """``sum_j d_j d_j^T`` over the last axis: the consider covariance of the responses."""
    first = np.asarray(deltas[0])
    out = np.zeros((*first.shape, first.shape[-1]))
    for d in deltas:
        out += d[..., :, None] * d[..., None, :]
    return out
