"""Scoring estimates against the truth of simulated shots: errors, coverage, NEES.

Used by the accuracy and consistency tools and by Monte Carlo campaigns, so
that every figure in a note is computed one way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cevkf.core.types import FloatArray
from cevkf.shot.model import Shot


def chi2_ppf(q: float, dof: ArrayLike) -> FloatArray:
    """Quantile ``q`` of the chi-square distribution with ``dof`` degrees of freedom.

    ``2 P^-1(dof / 2, q)`` with the inverse regularised lower incomplete gamma
    function, so that commands need not import :mod:`scipy.stats` (a second).
    """
    from scipy.special import gammaincinv

    out: FloatArray = np.asarray(
        2.0 * gammaincinv(0.5 * np.asarray(dof, dtype=float), q), dtype=float
    )
    return out


def truth_flight(shot: Shot, t_s: FloatArray) -> FloatArray:
    """True (Mach, alpha rad, beta rad) interpolated to ``t_s``, (K, 3)."""
    if shot.truth is None:
        raise ValueError("the shot has no truth")
    tr = shot.truth
    return np.column_stack(
        [np.interp(t_s, tr.t_s, v) for v in (tr.mach, tr.alpha_rad, tr.beta_rad)]
    )


@dataclass(frozen=True)
class FlightScore:
    """RMS errors, coverage and NEES of one estimator on one shot.

    Attributes
    ----------
    rms : ndarray (3,)
        RMS error of Mach, alpha (rad), beta (rad).
    within_3sigma : ndarray (3,)
        Fraction of instants whose error is within three reported sigmas.
    nees : ndarray (K,)
        ``e^T P^-1 e`` of (M, alpha, beta) at every instant (chi-square, 3 dof).
    within_1sigma : ndarray (3,)
        Fraction of instants whose error is within one reported sigma (0.683 nominal).
    """

    rms: FloatArray
    within_3sigma: FloatArray
    nees: FloatArray
    within_1sigma: FloatArray

    @property
    def mean_nees(self) -> float:
        """Average NEES (3 for a consistent estimator)."""
        return float(np.mean(self.nees))


def score_flight(x: FloatArray, cov: FloatArray, truth: FloatArray, skip: int = 0) -> FlightScore:
    """Score (K, 3) estimates with covariances (K, 3, 3) against truth, from instant ``skip``."""
    e = (x - truth)[skip:]
    c = cov[skip:]
    ok = np.all(np.isfinite(e), axis=1) & np.all(np.isfinite(c), axis=(1, 2))
    e, c = e[ok], c[ok]
    sig = np.sqrt(np.maximum(np.einsum("kii->ki", c), 0.0))
    nees = np.einsum("ki,ki->k", e, np.linalg.solve(c, e[..., None])[..., 0])
    return FlightScore(
        np.sqrt(np.mean(e * e, axis=0)),
        np.mean(np.abs(e) <= 3.0 * sig, axis=0),
        nees,
        np.mean(np.abs(e) <= sig, axis=0),
    )


# Fraction of a normal variable within k sigma: erf(k / sqrt 2).
NOMINAL_COVERAGE = {1: 0.6826894921370859, 3: 0.9973002039367398}


def pooled_rms(rms: ArrayLike) -> FloatArray:
    """RMS over runs of equal length from each run's RMS, (R, ...) -> (...).

    The square root of the mean of the mean squares: every instant of every run
    weighs the same (the runs have the same number of instants).
    """
    r = np.asarray(rms, dtype=float)
    out: FloatArray = np.sqrt(np.mean(r * r, axis=0))
    return out


@dataclass(frozen=True)
class PooledChi2:
    """A chi-square statistic pooled over Monte Carlo runs, epoch by epoch.

    Following Bar-Shalom, Li and Kirubarajan (2001, s.5.4): at each epoch the
    sum over the R runs of a statistic that is chi-square with ``d_r`` degrees of
    freedom in run r is chi-square with ``sum d_r``; divided by that sum it is
    about 1, inside ``[chi2(lo), chi2(hi)] / sum d_r`` with the band's probability.

    Attributes
    ----------
    ratio : ndarray (K,)
        Pooled statistic over pooled degrees of freedom at each epoch kept.
    lo, hi : ndarray (K,)
        Two-sided band of ``ratio`` at each epoch.
    dof : ndarray (K,)
        Pooled degrees of freedom at each epoch (epochs with none are dropped).
    """

    ratio: FloatArray
    lo: FloatArray
    hi: FloatArray
    dof: FloatArray

    @property
    def inside(self) -> float:
        """Fraction of epochs whose pooled ratio lies inside its band (the band's level)."""
        if self.ratio.size == 0:
            return float("nan")
        return float(np.mean((self.ratio >= self.lo) & (self.ratio <= self.hi)))

    @property
    def mean_ratio(self) -> float:
        """Time average of the pooled ratio (1 when consistent)."""
        return float(np.mean(self.ratio)) if self.ratio.size else float("nan")


def pooled_chi2(stat: ArrayLike, dof: ArrayLike, level: float = 0.95) -> PooledChi2:
    """Pool a per-run, per-epoch chi-square statistic over runs (:class:`PooledChi2`).

    Parameters
    ----------
    stat : array_like (R, K)
        The statistic (NEES, NIS) of run r at epoch k; runs cut to a common K.
    dof : array_like (R, K) or scalar
        Its degrees of freedom (3 for the NEES of M, alpha, beta; the measurements
        used for the NIS).
    level : float
        Probability of the two-sided band.
    """
    s = np.atleast_2d(np.asarray(stat, dtype=float))
    d = np.broadcast_to(np.asarray(dof, dtype=float), s.shape)
    tot = d.sum(axis=0)
    ok = tot > 0
    tot = tot[ok]
    ratio = s.sum(axis=0)[ok] / tot
    tail = 0.5 * (1.0 - level)
    lo = chi2_ppf(tail, tot) / tot
    hi = chi2_ppf(1.0 - tail, tot) / tot
    return PooledChi2(ratio, lo, hi, tot)


def calibration_nees(
    g: FloatArray, g_cov: FloatArray, true_scale: FloatArray, true_bias_pa: FloatArray
) -> float:
    """``e^T Cov^-1 e`` of the tap scales and biases (chi-square with 2n dof)."""
    e = g - np.concatenate([true_scale, true_bias_pa])
    free = np.diag(g_cov) > 0
    e, cv = e[free], g_cov[np.ix_(free, free)]
    return float(e @ np.linalg.solve(cv, e))
