"""The report's figures (matplotlib, non-interactive), from loaded tables.

Each function returns a matplotlib ``Figure`` (tests read the drawn data back
from it; :func:`cevkf.report.page.figure_png` embeds it). Time axes are shared
within a figure and labelled "time after muzzle exit (s)"; every line names
its estimator in the legend; angles are in degrees (the files' unit).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from cevkf.core.types import FloatArray
from cevkf.report.stats import (
    QUANTITIES,
    Spectrum,
    chi2_interval,
    flight_errors,
    nees,
    running_mean,
)

TIME_LABEL = "time after muzzle exit (s)"
TRUTH_STYLE = {"color": "k", "ls": "--", "lw": 1.0}
NIS_WINDOW = 50  # epochs in the running mean of NIS


@dataclass(frozen=True)
class Series:
    """One estimator's estimates table, as a figure draws it.

    ``label`` names it in legends (``smoother (ekf)``), ``color`` is a matplotlib colour.
    """

    label: str
    color: str
    table: pd.DataFrame


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _axis_label(name: str, unit: str) -> str:
    return f"{name} ({unit})" if unit else name


def _median(values: pd.Series) -> float:
    v = values.to_numpy(dtype=float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else 0.0


def _robust_limits(values: Sequence[FloatArray], pad: float = 0.08) -> tuple[float, float] | None:
    """Limits holding 0.5-99.5 % of every array (a filter's first sigmas do not set them)."""
    lo, hi = [], []
    for v in values:
        v = v[np.isfinite(v)]
        if v.size:
            lo.append(float(np.percentile(v, 0.5)))
            hi.append(float(np.percentile(v, 99.5)))
    if not lo:
        return None
    a, b = min(lo), max(hi)
    span = b - a if b > a else max(abs(a), 1e-6)
    return a - pad * span, b + pad * span


def flight_figure(series: Sequence[Series], truth: pd.DataFrame | None) -> Any:
    """Mach, alpha, beta against time: each estimator with its ±3σ band, and the truth.

    The band of an estimator is ``value ± 3 sigma`` from its table's sigma columns.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(12, 8.4), sharex=True)
    for ax, (col, sig, name, unit) in zip(axes, QUANTITIES, strict=True):
        shown = []
        # The widest band at the back, so that the narrower ones stay visible on top of it.
        for z, s in enumerate(sorted(series, key=lambda s: -_median(s.table[sig]))):
            t = s.table["t_s"].to_numpy(dtype=float)
            v = s.table[col].to_numpy(dtype=float)
            e = 3.0 * s.table[sig].to_numpy(dtype=float)
            ax.fill_between(t, v - e, v + e, color=s.color, alpha=0.22, lw=0, zorder=2 * z,
                            label=f"{s.label} ±3σ")  # fmt: skip
            ax.plot(t, v, color=s.color, lw=0.9, label=s.label, zorder=2 * z + 1)
            shown.append(v)
        if truth is not None:
            ax.plot(truth["t_s"], truth[col], label="truth", zorder=100, **TRUTH_STYLE)
            shown.append(truth[col].to_numpy(dtype=float))
        lim = _robust_limits(shown)
        if lim is not None:
            ax.set_ylim(*lim)
        ax.set_ylabel(_axis_label(name, unit))
        ax.grid(alpha=0.3)
    handles = dict(zip(*reversed(axes[0].get_legend_handles_labels()), strict=True))
    order = [x for s in series for x in (s.label, f"{s.label} ±3σ")] + ["truth"]
    names = [n for n in order if n in handles]
    axes[0].legend([handles[n] for n in names], names, ncol=4, fontsize=8, loc="upper right")
    axes[-1].set_xlabel(TIME_LABEL)
    fig.suptitle("Flight parameters with ±3σ bands")
    fig.tight_layout()
    return fig


def error_figure(series: Sequence[Series], truth: pd.DataFrame) -> Any:
    """Error against truth of each estimator (columns) in Mach, alpha, beta (rows), ±3σ around 0."""
    plt = _pyplot()
    n = len(series)
    fig, axes = plt.subplots(3, n, figsize=(4.2 * n + 1.2, 8.0), sharex=True, squeeze=False)
    for j, s in enumerate(series):
        err = flight_errors(s.table, truth)
        t = err["t_s"].to_numpy()
        for i, (col, sig, name, unit) in enumerate(QUANTITIES):
            ax = axes[i, j]
            e = err[col].to_numpy()
            b = 3.0 * s.table[sig].to_numpy(dtype=float)
            ax.fill_between(t, -b, b, color=s.color, alpha=0.22, lw=0, label="±3σ reported")
            ax.plot(t, e, color=s.color, lw=0.8, label="error")
            ax.axhline(0.0, color="k", lw=0.5)
            inside = np.isfinite(e) & np.isfinite(b)
            frac = float(np.mean(np.abs(e[inside]) <= b[inside])) if inside.any() else np.nan
            lim = _robust_limits([e, b, -b], pad=0.1)
            if lim is not None:
                ax.set_ylim(*lim)
            ax.set_title(f"{s.label}: {frac:.1%} within 3σ", fontsize=9)
            ax.set_ylabel(_axis_label(f"{name} error", unit))
            ax.grid(alpha=0.3)
            if i == 0:
                ax.legend(fontsize=7, loc="upper right")
        axes[-1, j].set_xlabel(TIME_LABEL)
    fig.suptitle("Estimate minus truth, with the reported ±3σ")
    fig.tight_layout()
    return fig


def residuals_figure(series: Sequence[Series], taps: Sequence[str]) -> Any:
    """Pressure residual (reading minus model, Pa) per tap against time, one panel per tap.

    ``series`` tables are residual tables (``t_s``, ``<tap>_residual_pa``).
    """
    plt = _pyplot()
    ncol = 3
    nrow = -(-len(taps) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(12, 2.3 * nrow + 0.8), sharex=True,
                             sharey=True, squeeze=False)  # fmt: skip
    flat = axes.ravel()
    for k, tap in enumerate(taps):
        ax = flat[k]
        for s in series:
            r = s.table[f"{tap}_residual_pa"].to_numpy(dtype=float)
            ok = np.isfinite(r)
            rms = float(np.sqrt(np.mean(r[ok] ** 2))) if ok.any() else np.nan
            ax.plot(s.table["t_s"], r, color=s.color, lw=0.5, alpha=0.8,
                    label=f"{s.label} (RMS {rms:.0f} Pa)")  # fmt: skip
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_title(f"tap {tap}", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
    for k in range(len(taps), flat.size):
        flat[k].set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel("residual (Pa)")
    for j in range(ncol):
        bottom = min(nrow - 1, (len(taps) - 1 - j) // ncol)
        axes[bottom, j].set_xlabel(TIME_LABEL)
        axes[bottom, j].xaxis.set_tick_params(labelbottom=True)
    fig.suptitle("Pressure residuals per tap: reading minus the fitted model")
    fig.tight_layout()
    return fig


def spectrum_figure(spectra: Sequence[tuple[str, Spectrum]], taps: Sequence[str]) -> Any:
    """Power spectral density of each tap's residual (Pa²/Hz), one panel per estimator."""
    plt = _pyplot()
    n = len(spectra)
    fig, axes = plt.subplots(1, n, figsize=(6.0 * n, 4.2), sharex=True, sharey=True,
                             squeeze=False)  # fmt: skip
    for ax, (label, sp) in zip(axes[0], spectra, strict=True):
        for k, tap in enumerate(taps):
            ax.semilogy(sp.freq_hz[1:], sp.psd_pa2_hz[k, 1:], lw=0.8, color=f"C{k % 10}",
                        label=f"tap {tap}")  # fmt: skip
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("frequency (Hz)")
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].set_ylabel("residual PSD (Pa²/Hz)")
    axes[0, -1].legend(fontsize=7, ncol=2, loc="upper right")
    fig.suptitle("Residual spectra: white noise is flat; peaks are model error at the body rates")
    fig.tight_layout()
    return fig


def consistency_figure(
    nis: pd.DataFrame | None,
    nis_label: str,
    series: Sequence[Series],
    truth: pd.DataFrame | None,
) -> Any:
    """NIS of the filter (per instant and running mean, normalised by its degrees of freedom)
    with chi-square 95 % bounds; with truth, NEES of (M, alpha, beta) with chi-square(3) bounds.
    """
    plt = _pyplot()
    rows = int(nis is not None) + int(truth is not None and len(series) > 0)
    fig, axes = plt.subplots(max(rows, 1), 1, figsize=(12, 3.6 * max(rows, 1) + 0.6),
                             sharex=True, squeeze=False)  # fmt: skip
    k = 0
    if nis is not None:
        ax = axes[k, 0]
        k += 1
        t = nis["t_s"].to_numpy(dtype=float)
        v = nis["nis"].to_numpy(dtype=float)
        m = nis["nis_dof"].to_numpy(dtype=float)
        use = (m > 0) & np.isfinite(v)
        per = np.full_like(v, np.nan)
        per[use] = v[use] / m[use]
        lo, hi = chi2_interval(0.025, 0.975, np.where(use, m, 1.0))
        inside = float(np.mean((v[use] >= lo[use]) & (v[use] <= hi[use]))) if use.any() else np.nan
        ax.plot(t[use], per[use], ".", ms=2, color="0.55",
                label=f"{nis_label}: NIS/dof per instant ({inside:.1%} in bounds)")  # fmt: skip
        ax.plot(t, np.where(use, lo / np.where(use, m, 1.0), np.nan), color="0.3", lw=0.8,
                ls=":", label="χ² 95 % bounds, one instant")  # fmt: skip
        ax.plot(t, np.where(use, hi / np.where(use, m, 1.0), np.nan), color="0.3", lw=0.8, ls=":")
        w = min(NIS_WINDOW, max(1, int(use.sum())))
        sum_v = running_mean(np.where(use, v, np.nan), w)
        sum_m = running_mean(np.where(use, m, np.nan), w)
        ax.plot(t, sum_v / sum_m, color="C1", lw=1.4, label=f"running mean over {w} instants")
        # Degrees of freedom in each window (fewer instants at the record's ends).
        dof_w = sum_m * np.convolve(use.astype(float), np.ones(w), mode="same")
        rlo, rhi = chi2_interval(0.025, 0.975, np.nan_to_num(dof_w, nan=1.0))
        ax.fill_between(t, rlo / dof_w, rhi / dof_w, color="C1", alpha=0.2, lw=0,
                        label=f"χ² 95 % bounds of the {w}-instant mean")  # fmt: skip
        ax.set_yscale("log")
        ax.set_ylabel("NIS / dof")
        ax.legend(fontsize=8, loc="upper right")
        ax.grid(alpha=0.3, which="both")
        ax.set_title("Normalised innovations squared of the causal filter", fontsize=10)
    if truth is not None and series:
        ax = axes[k, 0]
        lo3, hi3 = chi2_interval(0.025, 0.975, np.array([3.0]))
        for s in series:
            n = nees(s.table, truth)
            ok = np.isfinite(n)
            frac = float(np.mean((n[ok] >= lo3[0]) & (n[ok] <= hi3[0]))) if ok.any() else np.nan
            ax.plot(s.table["t_s"], n, lw=0.7, color=s.color,
                    label=f"{s.label}: mean {np.nanmean(n):.2f}, {frac:.1%} in bounds")  # fmt: skip
        ax.axhline(lo3[0], color="k", lw=0.8, ls=":", label="χ²(3) 95 % bounds")
        ax.axhline(hi3[0], color="k", lw=0.8, ls=":")
        ax.axhline(3.0, color="k", lw=0.6, alpha=0.5)
        ax.set_yscale("log")
        ax.set_ylabel("NEES of (M, α, β)")
        ax.legend(fontsize=8, loc="upper right")
        ax.grid(alpha=0.3, which="both")
        ax.set_title("Normalised estimation error squared against truth (3 dof)", fontsize=10)
    axes[-1, 0].set_xlabel(TIME_LABEL)
    fig.tight_layout()
    return fig


def mach_sources_figure(
    sources: pd.DataFrame, radar_points: pd.DataFrame | None, series: Sequence[Series]
) -> Any:
    """Nose-tap Mach against radar Mach (the thesis's figure 7.3), and the estimators' Mach."""
    plt = _pyplot()
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.4), gridspec_kw={"width_ratios": [2, 1]})
    t = sources["t_s"].to_numpy(dtype=float)
    nose = sources["mach_nose_tap"].to_numpy(dtype=float)
    radar = sources["mach_radar"].to_numpy(dtype=float)
    a.plot(t, nose, color="C4", lw=0.8, label="nose tap as stagnation probe")
    if radar_points is not None and len(radar_points):
        a.plot(radar_points["t_s"], radar_points["mach_radar"], "o", ms=3, color="C3",
               label="radar (speed / speed of sound)")  # fmt: skip
    for s in series:
        a.plot(s.table["t_s"], s.table["mach"], color=s.color, lw=0.9, label=s.label)
    a.set_xlabel(TIME_LABEL)
    a.set_ylabel("Mach")
    a.legend(fontsize=8)
    a.grid(alpha=0.3)
    ok = np.isfinite(radar) & np.isfinite(nose)
    if ok.any():
        b.plot(radar[ok], nose[ok], ".", ms=2, color="C4", label="instants")
        lo = float(min(radar[ok].min(), nose[ok].min()))
        hi = float(max(radar[ok].max(), nose[ok].max()))
        b.plot([lo, hi], [lo, hi], color="k", lw=0.8, ls="--", label="equal")
        b.legend(fontsize=8)
    else:
        b.text(0.5, 0.5, "no radar in this shot", ha="center", va="center", transform=b.transAxes)
    b.set_xlabel("radar Mach")
    b.set_ylabel("nose-tap Mach")
    b.grid(alpha=0.3)
    fig.suptitle("Mach from the nose tap and from the radar (thesis figure 7.3)")
    fig.tight_layout()
    return fig


__all__ = [
    "TIME_LABEL",
    "Series",
    "consistency_figure",
    "error_figure",
    "flight_figure",
    "mach_sources_figure",
    "residuals_figure",
    "spectrum_figure",
]
