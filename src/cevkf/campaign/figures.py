"""The campaign's summary figures (matplotlib, non-interactive backend).

Each function returns a figure; :mod:`cevkf.campaign.report` embeds it in the page.

- :func:`error_figure`: distribution over runs of each run's RMS error of M,
  alpha and beta, per pressure truth and estimator;
- :func:`coverage_figure`: coverage at 1 and 3 sigma against the nominal
  0.683 and 0.997;
- :func:`consistency_figure`: the run-averaged NEES (filter, smoother) and NIS
  (filter) at every epoch against their 95 % chi-square bands, per truth;
- :func:`calibration_figure`: each run's calibration NEES against the
  chi-square 2n band of a single run.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from cevkf.campaign.summary import epoch_arrays
from cevkf.pipeline.quality.metrics import NOMINAL_COVERAGE, chi2_ppf, pooled_chi2

COLOURS = {"batch": "tab:blue", "filter": "tab:orange", "smoother": "tab:green"}


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _ok(table: pd.DataFrame) -> pd.DataFrame:
    return table[table["status"] == "ok"]


def error_figure(table: pd.DataFrame) -> Any:
    """Box plots of the per-run RMS errors (M; alpha, beta in degrees) by truth and estimator."""
    plt = _plt()
    ok = _ok(table)
    truths = list(dict.fromkeys(table["truth"]))
    ests = list(dict.fromkeys(table["estimator"]))
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    width = 0.8 / max(len(ests), 1)
    for ax, (col, label) in zip(axes, (("rms_mach", "Mach RMS error"),
                                       ("rms_alpha_deg", "alpha RMS error (deg)"),
                                       ("rms_beta_deg", "beta RMS error (deg)")),
                                strict=True):  # fmt: skip
        for j, e in enumerate(ests):
            data = [ok[(ok["truth"] == t) & (ok["estimator"] == e)][col].to_numpy() for t in truths]
            pos = np.arange(len(truths)) + (j - (len(ests) - 1) / 2) * width
            keep = [k for k, d in enumerate(data) if d.size]
            if not keep:
                continue
            bp = ax.boxplot([data[k] for k in keep], positions=pos[keep], widths=width * 0.9,
                            patch_artist=True, showfliers=True)  # fmt: skip
            for patch in bp["boxes"]:
                patch.set_facecolor(COLOURS.get(e, "grey"))
                patch.set_alpha(0.6)
            ax.plot([], [], "s", color=COLOURS.get(e, "grey"), label=e)
        ax.set_xticks(np.arange(len(truths)), truths)
        ax.set_yscale("log")
        ax.set_title(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Per-run RMS error, by pressure truth")
    fig.tight_layout()
    return fig


def coverage_figure(summary: pd.DataFrame) -> Any:
    """Coverage at 1 and 3 sigma per truth and estimator, against the nominal values."""
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
    truths = list(dict.fromkeys(summary["truth"]))
    ests = list(dict.fromkeys(summary["estimator"]))
    x = np.arange(len(truths))
    for i, k in enumerate((1, 3)):
        for j, q in enumerate(("mach", "alpha", "beta")):
            ax = axes[i, j]
            for m, e in enumerate(ests):
                s = summary[summary["estimator"] == e].set_index("truth").reindex(truths)
                ax.plot(x + 0.1 * (m - 1), s[f"cover{k}_{q}"], "o", color=COLOURS.get(e, "grey"),
                        label=e)  # fmt: skip
            ax.axhline(NOMINAL_COVERAGE[k], color="k", lw=1, ls="--", label="nominal")
            ax.set_ylim(0, 1.02)
            ax.set_title(f"{q}: fraction within {k} sigma")
            ax.set_xticks(x, truths)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Coverage of the reported sigmas (nominal: dashed)")
    fig.tight_layout()
    return fig


def consistency_figure(table: pd.DataFrame, records: list[dict[str, Any]]) -> Any:
    """Run-averaged NEES and NIS per epoch against their 95 % bands, one column per truth."""
    plt = _plt()
    truths = list(dict.fromkeys(table["truth"]))
    rows = [("filter", "nees"), ("smoother", "nees"), ("filter", "nis")]
    fig, axes = plt.subplots(len(rows), len(truths), figsize=(3.6 * len(truths) + 1, 8.5),
                             squeeze=False, sharex=True)  # fmt: skip
    for c, t in enumerate(truths):
        for r, (e, what) in enumerate(rows):
            ax = axes[r, c]
            arr = epoch_arrays(records, t, e)
            stat = arr.get(what, [])
            if not stat:
                ax.text(0.5, 0.5, "no data", ha="center", transform=ax.transAxes)
                continue
            k = min(a.shape[0] for a in stat)
            s = np.array([a[:k] for a in stat])
            if what == "nees":
                p = pooled_chi2(s, 3.0)
                scale, label = 3.0, f"{e} NEES (run average)"
            else:
                p = pooled_chi2(s, np.array([a[:k] for a in arr["nis_dof"]]))
                scale, label = 1.0, "filter NIS / dof"
            epoch = np.arange(p.ratio.shape[0])
            ax.fill_between(epoch, scale * p.lo, scale * p.hi, color="grey", alpha=0.3,
                            label="95 % band")  # fmt: skip
            ax.plot(epoch, scale * p.ratio, lw=0.7, color=COLOURS.get(e, "k"))
            ax.axhline(scale, color="k", lw=0.8, ls="--")
            ax.set_yscale("log")
            ax.set_title(f"{t}: {label}\n{p.inside:.0%} of epochs in band, R = {s.shape[0]}",
                         fontsize=9)  # fmt: skip
            ax.grid(alpha=0.3)
        axes[-1, c].set_xlabel("epoch")
    fig.suptitle("NEES and NIS against their chi-square bounds")
    fig.tight_layout()
    return fig


def calibration_figure(table: pd.DataFrame) -> Any:
    """Each run's calibration NEES per truth and estimator, with the single-run 95 % band."""
    plt = _plt()
    ok = _ok(table)
    truths = list(dict.fromkeys(table["truth"]))
    ests = list(dict.fromkeys(table["estimator"]))
    fig, ax = plt.subplots(figsize=(9, 4.2))
    rng = np.random.default_rng(0)  # horizontal jitter of the points only
    for m, e in enumerate(ests):
        for i, t in enumerate(truths):
            v = ok[(ok["truth"] == t) & (ok["estimator"] == e)]["cal_nees"].to_numpy()
            x = i + 0.25 * (m - 1) + rng.uniform(-0.05, 0.05, v.shape[0])
            ax.plot(x, v, ".", color=COLOURS.get(e, "grey"), label=e if i == 0 else None)
    if len(ok):
        dof = float(ok["cal_dof"].iloc[0])
        lo, hi = float(chi2_ppf(0.025, dof)), float(chi2_ppf(0.975, dof))
        ax.axhspan(lo, hi, color="grey", alpha=0.3, label=f"95 % band, chi2 {dof:g} dof")
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(truths)), truths)
    ax.set_ylabel("calibration NEES")
    ax.set_title("Tap scale/bias calibration NEES per run")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


__all__ = ["calibration_figure", "consistency_figure", "coverage_figure", "error_figure"]
