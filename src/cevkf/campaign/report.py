"""A finished campaign's products: ``results.csv``, ``summary.csv``, ``summary.json``,
``report.html`` (the table, the aggregates and the figures), each written atomically."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cevkf.campaign import figures
from cevkf.campaign.store import Campaign
from cevkf.campaign.summary import campaign_summary, results_table
from cevkf.report.page import Figure, Section, Table, Text, figure_png, render_page
from cevkf.tables import atomic_path, write_csv_atomic

RESULTS = "results.csv"
SUMMARY_CSV = "summary.csv"
SUMMARY_JSON = "summary.json"
REPORT = "report.html"

_SHOWN = [
    "truth", "estimator", "runs", "failed", "rms_mach", "rms_alpha_deg", "rms_beta_deg",
    "cover1_alpha", "cover1_beta", "cover3_mach", "cover3_alpha", "cover3_beta", "nees_mean",
    "nees_band", "nis_per_dof", "nis_band", "cal_nees", "cal_dof", "time_s_median",
]  # fmt: skip


def load_records(campaign: Campaign) -> list[dict[str, Any]]:
    """Every finished run's record among the campaign's runs, by run index."""
    done = sorted(i for i in campaign.finished() if i < campaign.runs)
    return [campaign.read_run(i) for i in done]


def _clean(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, float | np.floating):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def _cell(value: Any, float_format: str) -> str:
    """A table cell as ``DataFrame.to_html`` shows it: floats formatted, missing empty."""
    if value is None or value is pd.NA:
        return ""
    if isinstance(value, float | np.floating):
        return "" if math.isnan(value) else float_format.format(value)
    return str(value)


def _frame(df: pd.DataFrame, float_format: str = "{:.4g}") -> Table:
    """A data frame as a page table (no index)."""
    rows = [[_cell(v, float_format) for v in row] for row in df.itertuples(index=False)]
    return Table([str(c) for c in df.columns], rows)


def _figure(fig: Any, alt: str) -> Figure:
    """A figure embedded without caption (the section's text says what it shows)."""
    return Figure(figure_png(fig, dpi=90), "", alt)


def write_products(
    campaign: Campaign, records: list[dict[str, Any]], timing: dict[str, Any]
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Write the table, the aggregates and the page; return (table, summary)."""
    out = campaign.out
    table = results_table(records)
    summary = campaign_summary(table, records)
    write_csv_atomic(table, out / RESULTS)
    write_csv_atomic(summary.drop(columns=["nees_band_95", "cal_nees_band_95"]), out / SUMMARY_CSV)
    doc = {
        "runs": campaign.runs,
        "runs_in_table": len(records),
        "complete": len(records) == campaign.runs,
        "settings": campaign.settings.to_dict() | {"base_config": "(see campaign.json)"},
        "timing": timing,
        "groups": summary.to_dict(orient="records"),
    }
    with atomic_path(out / SUMMARY_JSON) as tmp:
        tmp.write_text(json.dumps(_clean(doc), indent=2) + "\n")
    s = campaign.settings
    intro = (
        f"{len(records)} of {campaign.runs} runs, seeds {s.first_seed} to "
        f"{s.first_seed + campaign.runs - 1}, layout {s.layout}, {s.duration_s:g} s records at "
        f"{s.rate_hz:g} Hz from {s.record_start_s:g} s after muzzle exit; pressure truths "
        f"{', '.join(s.truths)} in turn; estimators {', '.join(s.estimators)} ({s.method}, "
        f"model calibration {'on' if s.model_cal else 'off'}, consider "
        f"{'on' if s.consider else 'off'}, {s.model_shapes} model-error shape terms)"
        + (
            f"; the perturbed truth's departure "
            f"{s.base_config.get('pressure', {}).get('model_error_pct_cp_max', float('nan')):g} "
            "% of Cp_max"
            if "perturbed" in s.truths
            else ""
        )
        + ". Randomised (uniform): "
        + (", ".join(f"{k} {lo:g} to {hi:g}" for k, (lo, hi) in s.ranges.items()) or "nothing")
        + ". Files: results.csv (one row per run and estimator), summary.csv, campaign.json."
    )
    note = (
        "rms_*: RMS error over every epoch of every run. cover1/cover3: fraction of epochs "
        "with the truth within 1 / 3 reported sigmas (nominal 0.683 / 0.997). nees_mean: "
        "run-averaged NEES of (M, alpha, beta), 3 when consistent; nees_band: fraction of "
        "epochs inside its 95 % chi-square band (3R dof). nis_per_dof, nis_band: the "
        "filter's NIS the same way (1 when consistent). cal_nees: mean calibration NEES "
        "(cal_dof when consistent). time_s_median: estimator time per run (s)."
    )
    sections = [
        Section("Campaign", [Text(intro)]),
        Section("Summary by pressure truth and estimator", [Text(note), _frame(summary[_SHOWN])]),
        Section(
            "Error distributions",
            [
                Text("Each run's RMS error."),
                _figure(figures.error_figure(table), "Error distributions"),
            ],
        ),
        Section(
            "Coverage against the nominal",
            [_figure(figures.coverage_figure(summary), "Coverage against the nominal")],
        ),
        Section(
            "NEES and NIS against their bounds",
            [
                Text(
                    "Run-averaged statistics per epoch, cut to the shortest run; grey: the 95 % "
                    "band of the average of R consistent runs."
                ),
                _figure(
                    figures.consistency_figure(table, records), "NEES and NIS against their bounds"
                ),
            ],
        ),
        Section(
            "Calibration NEES", [_figure(figures.calibration_figure(table), "Calibration NEES")]
        ),
    ]
    page = render_page("cevkf Monte Carlo campaign", sections, warnings=None)
    with atomic_path(Path(out) / REPORT) as tmp:
        tmp.write_text(page, encoding="utf-8")
    return table, summary


__all__ = ["REPORT", "RESULTS", "SUMMARY_CSV", "SUMMARY_JSON", "load_records", "write_products"]
