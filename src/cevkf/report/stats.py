"""The numbers behind the report's figures: errors against truth, NEES, NIS bounds, spectra.

Pure functions of loaded tables (:mod:`cevkf.report.results`); angles arrive in
degrees from the files and leave in degrees, the NEES is computed in radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from cevkf.core.types import FloatArray

QUANTITIES = (
    ("mach", "mach_sigma", "Mach", ""),
    ("alpha_deg", "alpha_sigma_deg", "α", "deg"),
    ("beta_deg", "beta_sigma_deg", "β", "deg"),
)
CORR = {(0, 1): "mach_alpha_corr", (0, 2): "mach_beta_corr", (1, 2): "alpha_beta_corr"}


def chi2_interval(q_low: float, q_high: float, dof: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Quantiles ``q_low`` and ``q_high`` of chi-square with ``dof`` degrees of freedom."""
    from scipy.special import gammaincinv

    d = 0.5 * np.asarray(dof, dtype=float)
    lo = np.asarray(2.0 * gammaincinv(d, q_low), dtype=float)
    hi = np.asarray(2.0 * gammaincinv(d, q_high), dtype=float)
    return lo, hi


def truth_at(truth: pd.DataFrame, t_s: FloatArray) -> pd.DataFrame:
    """Truth (``mach``, ``alpha_deg``, ``beta_deg``) interpolated to ``t_s`` (s)."""
    tt = truth["t_s"].to_numpy(dtype=float)
    out = {"t_s": t_s}
    for col, _, _, _ in QUANTITIES:
        out[col] = np.interp(t_s, tt, truth[col].to_numpy(dtype=float))
    return pd.DataFrame(out)


def flight_errors(est: pd.DataFrame, truth: pd.DataFrame) -> pd.DataFrame:
    """Estimate minus truth at the estimates' ``t_s``: ``mach``, ``alpha_deg``, ``beta_deg``."""
    t = est["t_s"].to_numpy(dtype=float)
    tr = truth_at(truth, t)
    return pd.DataFrame(
        {"t_s": t, **{c: est[c].to_numpy(dtype=float) - tr[c].to_numpy() for c, *_ in QUANTITIES}}
    )


def covariances(est: pd.DataFrame) -> FloatArray:
    """(K, 3, 3) covariances of (Mach, alpha rad, beta rad) from sigmas and correlations.

    Without the correlation columns (older result sets) the covariance is diagonal.
    """
    sig = np.column_stack(
        [est["mach_sigma"].to_numpy(dtype=float)]
        + [np.radians(est[s].to_numpy(dtype=float)) for _, s, _, _ in QUANTITIES[1:]]
    )
    k = sig.shape[0]
    corr = np.broadcast_to(np.eye(3), (k, 3, 3)).copy()
    for (i, j), name in CORR.items():
        if name in est.columns:
            corr[:, i, j] = corr[:, j, i] = est[name].to_numpy(dtype=float)
    out: FloatArray = corr * sig[:, :, None] * sig[:, None, :]
    return out


def has_correlations(est: pd.DataFrame) -> bool:
    """Whether the table carries the correlations of (M, alpha, beta)."""
    return all(name in est.columns for name in CORR.values())


def nees(est: pd.DataFrame, truth: pd.DataFrame) -> FloatArray:
    """``e^T P^-1 e`` of (M, alpha, beta) at every instant (chi-square, 3 dof); NaN if unknown."""
    err = flight_errors(est, truth)
    e = np.column_stack(
        [err["mach"].to_numpy(), np.radians(err["alpha_deg"]), np.radians(err["beta_deg"])]
    )
    cov = covariances(est)
    out = np.full(e.shape[0], np.nan)
    ok = np.all(np.isfinite(e), axis=1) & np.all(np.isfinite(cov), axis=(1, 2))
    ok &= np.linalg.det(np.where(ok[:, None, None], cov, np.eye(3))) > 0
    if ok.any():
        sol = np.linalg.solve(cov[ok], e[ok][..., None])[..., 0]
        out[ok] = np.einsum("ki,ki->k", e[ok], sol)
    return out


@dataclass(frozen=True)
class ErrorSummary:
    """RMS error (Mach, deg, deg), fraction within 3 sigma, and mean NEES of one estimator."""

    rms: tuple[float, float, float]
    within_3sigma: tuple[float, float, float]
    mean_nees: float


def error_summary(est: pd.DataFrame, truth: pd.DataFrame) -> ErrorSummary:
    """Scores of one estimates table against truth (instants with a finite estimate)."""
    err = flight_errors(est, truth)
    rms, inside = [], []
    for col, sig, _, _ in QUANTITIES:
        e = err[col].to_numpy()
        s = est[sig].to_numpy(dtype=float)
        ok = np.isfinite(e) & np.isfinite(s)
        rms.append(float(np.sqrt(np.mean(e[ok] ** 2))) if ok.any() else float("nan"))
        inside.append(float(np.mean(np.abs(e[ok]) <= 3.0 * s[ok])) if ok.any() else float("nan"))
    n = nees(est, truth)
    mean = float(np.nanmean(n)) if np.isfinite(n).any() else float("nan")
    return ErrorSummary((rms[0], rms[1], rms[2]), (inside[0], inside[1], inside[2]), mean)


def running_mean(values: FloatArray, window: int) -> FloatArray:
    """Centred running mean over ``window`` samples, NaN-aware (NaN where all are NaN)."""
    v = np.asarray(values, dtype=float)
    ok = np.isfinite(v)
    kernel = np.ones(window)
    s = np.convolve(np.where(ok, v, 0.0), kernel, mode="same")
    n = np.convolve(ok.astype(float), kernel, mode="same")
    out: FloatArray = np.where(n > 0, s / np.where(n > 0, n, 1.0), np.nan)
    return out


@dataclass(frozen=True)
class Spectrum:
    """Power spectral density of each tap's residual.

    ``freq_hz`` (F,), ``psd_pa2_hz`` (n_taps, F) in Pa²/Hz, ``rate_hz`` the instant rate.
    """

    freq_hz: FloatArray
    psd_pa2_hz: FloatArray
    rate_hz: float


def residual_spectrum(residuals: pd.DataFrame, taps: list[str]) -> Spectrum:
    """Welch spectra of the residuals per tap (unused samples taken as zero, mean removed).

    The instants are treated as uniformly spaced at their median interval.
    """
    from scipy.signal import welch

    t = residuals["t_s"].to_numpy(dtype=float)
    dt = float(np.median(np.diff(t))) if t.shape[0] > 1 else 1.0
    rate = 1.0 / dt
    rows = []
    n = t.shape[0]
    seg = max(8, min(n, 256))
    freq = np.zeros(0)
    for tap in taps:
        r = residuals[f"{tap}_residual_pa"].to_numpy(dtype=float)
        ok = np.isfinite(r)
        x = np.where(ok, r - (np.mean(r[ok]) if ok.any() else 0.0), 0.0)
        freq, p = welch(x, fs=rate, nperseg=min(seg, n))
        rows.append(p)
    return Spectrum(np.asarray(freq, dtype=float), np.asarray(rows, dtype=float), rate)


__all__ = [
    "QUANTITIES",
    "ErrorSummary",
    "Spectrum",
    "chi2_interval",
    "covariances",
    "error_summary",
    "flight_errors",
    "has_correlations",
    "nees",
    "residual_spectrum",
    "running_mean",
    "truth_at",
]
