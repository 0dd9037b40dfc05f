"""A shot's report: the sections of the page from the loaded result sets and shot tables."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from cevkf.report import figures as fg
from cevkf.report.page import Figure, Section, Table, Text, figure_png, render_page
from cevkf.report.results import ReportInputs, ResultSet
from cevkf.report.shotdata import ShotTables
from cevkf.report.stats import error_summary, has_correlations, residual_spectrum

COLORS = {"filter": "C1", "smoother": "C0", "batch": "C2"}
SETTING_KEYS = (
    "method",
    "engine",
    "process_model",
    "nis_gate",
    "mach_prior_source",
    "prior_file",
    "shot_dir",
    "shot_dir_abs",
    "iterations",
    "converged",
    "smoother_iterations",
    "smoother_converged",
    "cevkf_version",
    "python",
    "total_time_s",
)


def flight_series(inputs: ReportInputs) -> list[fg.Series]:
    """Filter, smoother and batch estimates, in that order (those present)."""
    out = []
    sm, ba = inputs.smoother, inputs.batch
    if sm is not None and sm.filtered is not None:
        out.append(fg.Series(sm.filter_label, COLORS["filter"], sm.filtered))
    if sm is not None:
        out.append(fg.Series(sm.label, COLORS["smoother"], sm.estimates))
    if ba is not None:
        out.append(fg.Series(ba.label, COLORS["batch"], ba.estimates))
    return out


def _num(x: Any, fmt: str) -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return "—"
    return "—" if not math.isfinite(v) else format(v, fmt)


def _by_tap(df: pd.DataFrame, columns: tuple[str, ...]) -> dict[str, dict[str, float]]:
    """``{tap: {column: value}}`` of a per-tap table."""
    return {str(tap): {c: float(df[c].iloc[i]) for c in columns} for i, tap in enumerate(df["tap"])}


def calibration_table(inputs: ReportInputs, truth_taps: pd.DataFrame | None) -> Table:
    """Scale and bias of every tap with sigma per estimator, and the truth when known.

    Cells of an estimate more than 3 sigma from the truth are flagged.
    """
    sets = [r for r in (inputs.batch, inputs.smoother) if r is not None]
    cols = ["tap"]
    for r in sets:
        cols += [f"scale, {r.label}", "σ"]
    if truth_taps is not None:
        cols.append("scale, truth")
    for r in sets:
        cols += [f"bias (Pa), {r.label}", "σ (Pa)"]
    if truth_taps is not None:
        cols.append("bias (Pa), truth")
    tap_ids = [str(t) for t in sets[0].taps["tap"]]
    true = None if truth_taps is None else _by_tap(truth_taps, ("scale", "bias_pa"))
    rows: list[list[str]] = []
    flagged: set[tuple[int, int]] = set()
    tables = [_by_tap(r.taps, ("scale", "scale_sigma", "bias_pa", "bias_sigma_pa")) for r in sets]
    for i, tap in enumerate(tap_ids):
        row = [tap]
        for key, fmt, sig in (("scale", ".5f", "scale_sigma"), ("bias_pa", ".0f", "bias_sigma_pa")):
            for t in tables:
                if tap not in t:
                    row += ["—", "—"]
                    continue
                v, s = t[tap][key], t[tap][sig]
                if true is not None and tap in true and abs(v - true[tap][key]) > 3 * s:
                    flagged.add((i, len(row)))
                row += [_num(v, fmt), _num(s, fmt)]
            if true is not None:
                row.append(_num(true[tap][key], fmt) if tap in true else "—")
        rows.append(row)
    cap = "Scale factor (1) and bias (Pa) of every transducer, with one sigma (taps.csv)."
    if true is not None:
        cap += " Highlighted: more than 3σ from the truth."
    return Table(cols, rows, cap, frozenset(flagged))


def error_table(series: Sequence[fg.Series], truth: pd.DataFrame) -> Table:
    """RMS error, share within 3 sigma and mean NEES per estimator."""
    rows = []
    for s in series:
        sc = error_summary(s.table, truth)
        rows.append([
            s.label,
            _num(sc.rms[0], ".4f"), _num(sc.rms[1], ".3f"), _num(sc.rms[2], ".3f"),
            *(_num(100 * f, ".1f") for f in sc.within_3sigma),
            _num(sc.mean_nees, ".2f"),
        ])  # fmt: skip
    cols = ["estimator", "Mach RMS", "α RMS (deg)", "β RMS (deg)", "Mach within 3σ (%)",
            "α within 3σ (%)", "β within 3σ (%)", "mean NEES (3 for consistency)"]  # fmt: skip
    return Table(cols, rows, "Errors against the shot's truth, every instant.")


def consistency_table(inputs: ReportInputs) -> Table:
    """The shot-level consistency numbers of the summaries."""
    rows: list[list[str]] = []
    flagged: set[tuple[int, int]] = set()
    sm, ba = inputs.smoother, inputs.batch
    if sm is not None and isinstance(sm.summary.get("nis"), dict):
        nis = sm.summary["nis"]
        lo, hi = (nis.get("nis_per_dof_95_interval") or [math.nan, math.nan])[:2]
        expected = f"χ² 95 % interval [{_num(lo, '.4f')}, {_num(hi, '.4f')}]"
        allowed = sm.summary.get("nis_allowed")
        if isinstance(allowed, dict) and allowed.get("nis_per_dof_interval"):
            # The interval cevkf check accepts (noise tolerance, static error's share).
            lo, hi = allowed["nis_per_dof_interval"][:2]
            share = float(allowed.get("static_error_share") or 0.0)
            expected = (f"in [{_num(lo, '.4f')}, {_num(hi, '.4f')}]: χ² 95 % ±2 % for the "
                        f"noise figure, +{share:.1%} for the static error")  # fmt: skip
        ratio = nis.get("nis_per_dof")
        if isinstance(ratio, int | float) and math.isfinite(lo + hi) and not lo <= ratio <= hi:
            flagged.add((len(rows), 1))
        rows.append([f"{sm.filter_label}: NIS / dof over the shot",
                     _num(nis.get("nis_per_dof"), ".4f"), expected])  # fmt: skip
        rows.append([f"{sm.filter_label}: instants with NIS in 95 % bounds",
                     _num(nis.get("fraction_of_epochs_in_95_bounds"), ".3f"),
                     "about 0.95"])  # fmt: skip
    if ba is not None and "chi2_per_dof" in ba.summary:
        rows.append([f"{ba.label}: χ² / dof of the fit", _num(ba.summary["chi2_per_dof"], ".4f"),
                     f"{ba.summary.get('dof', '?')} degrees of freedom"])  # fmt: skip
    cap = "From summary.json; highlighted: outside its interval."
    return Table(["quantity", "value", "expected"], rows, cap, frozenset(flagged))


def model_error_table(inputs: ReportInputs) -> Table | None:
    """What each estimator did about the pressure model's error (``summary.json``)."""
    rows: list[list[str]] = []
    for r in (inputs.smoother, inputs.batch):
        me = None if r is None else r.summary.get("model_error")
        if r is None or not isinstance(me, dict) or not me.get("parameters"):
            continue
        probs = me.get("model_probability") or {}
        fe = me.get("flight_effect") or {}
        rows.append([
            r.label,
            str(me.get("outcome", "—")),
            f"{_num(me.get('correction_chi2'), '.1f')} / {me.get('correction_dof', '?')}",
            ", ".join(f"{k} {_num(v, '.2f')}" for k, v in probs.items()) or "—",
            " / ".join(_num(fe.get(k), f) for k, f in (("mach_rms", ".4f"),
                       ("alpha_rms_deg", ".3f"), ("beta_rms_deg", ".3f"))) if fe else "—",
            " / ".join(_num(fe.get(k), f) for k, f in (("mach_max", ".4f"),
                       ("alpha_max_deg", ".3f"), ("beta_max_deg", ".3f"))) if fe else "—",
        ])  # fmt: skip
    if not rows:
        return None
    cap = (
        "The pressure model's in-flight calibration (model.csv per parameter): the "
        "correction's chi-square test, each group's probability (its model's evidence; "
        "the results are the models' average), and what the correction does to the "
        "flight: the reported Mach / α / β minus the same run's with the table as it is."
    )
    cols = ["estimator", "outcome", "correction χ² / dof", "model probability",
            "effect RMS (M / α° / β°)", "largest effect"]  # fmt: skip
    return Table(cols, rows, cap)


def settings_table(inputs: ReportInputs) -> Table:
    """Options and versions of each run, side by side."""
    sets = inputs.results
    keys: list[str] = []
    for r in sets:
        for k in r.summary.get("settings") or {}:
            if k not in keys:
                keys.append(k)
    keys += [k for k in SETTING_KEYS if k not in keys and any(k in r.summary for r in sets)]

    def value(r: ResultSet, k: str) -> str:
        settings = r.summary.get("settings") or {}
        v = settings[k] if k in settings else r.summary.get(k, "—")
        return json.dumps(v) if not isinstance(v, str) else v

    rows = [[k, *(value(r, k) for r in sets)] for k in keys]
    return Table(["setting", *(r.label for r in sets)], rows, "summary.json of each result set.")


def _headline(inputs: ReportInputs, shot: ShotTables | None) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = [(inputs.shot_id, "shot")]
    if shot is not None:
        out.append((f"{shot.source}, {shot.layout}", "source, layout"))
    best = inputs.smoother or inputs.batch
    assert best is not None
    est = best.estimates
    out.append((f"{est['mach'].max():.2f} → {est['mach'].min():.2f}", "Mach over the record"))
    truth = None if shot is None else shot.truth
    for s in flight_series(inputs):
        t = s.table
        med = [float(np.nanmedian(t[c])) for c in ("mach_sigma", "alpha_sigma_deg",
                                                   "beta_sigma_deg")]  # fmt: skip
        out.append((f"σM {med[0]:.4f}, σα {med[1]:.3f}°, σβ {med[2]:.3f}°", f"median σ, {s.label}"))
        if truth is not None:
            sc = error_summary(t, truth)
            cov = "/".join(_num(100 * c, ".0f") for c in sc.within_3sigma)
            out.append((
                f"M {_num(sc.rms[0], '.4f')}, α {_num(sc.rms[1], '.3f')}°, "
                f"β {_num(sc.rms[2], '.3f')}°; {cov} %",
                f"RMS error; M/α/β within 3σ, {s.label}",
            ))  # fmt: skip
    if inputs.smoother is not None and isinstance(inputs.smoother.summary.get("nis"), dict):
        nis = inputs.smoother.summary["nis"]
        out.append((_num(nis.get("nis_per_dof"), ".3f"), "NIS / dof of the filter (1 ideal)"))
    return out


def _fig(fig: Any, caption: str, alt: str) -> Figure:
    return Figure(figure_png(fig), caption, alt)


def report_sections(inputs: ReportInputs, shot: ShotTables | None) -> list[Section]:
    """The sections of a shot's report."""
    series = flight_series(inputs)
    truth = None if shot is None else shot.truth
    sections = []
    cap = ("Mach, angle of attack α and sideslip β against time. Lines: estimates; shaded: "
           "±3σ as reported by each estimator (the causal filter, its RTS smoother, and the "
           "batch solution).")  # fmt: skip
    if truth is not None:
        cap += " Dashed black: the simulated truth."
    flight = _fig(fg.flight_figure(series, truth), cap, "Mach, alpha and beta against time")
    sections.append(Section("Flight parameters", [flight]))
    if truth is not None:
        sections.append(Section("Errors against truth", [
            _fig(fg.error_figure(series, truth),
                 "Estimate minus truth per estimator (columns) with the ±3σ it reported; the "
                 "title gives the share of instants inside.", "errors against truth"),
            error_table(series, truth),
        ]))  # fmt: skip
    nis = inputs.smoother.nis if inputs.smoother is not None else None
    blocks: list[Any] = []
    if nis is not None or truth is not None:
        label = inputs.smoother.filter_label if inputs.smoother is not None else "filter"
        blocks.append(_fig(fg.consistency_figure(nis, label, series, truth),
                           "Top: the filter's NIS per instant divided by its degrees of freedom "
                           "(the taps used), with χ² 95 % bounds, and its running mean with the "
                           "bounds of that mean. Bottom (with truth): NEES of (M, α, β) with the "
                           "χ²(3) 95 % bounds; the smoother's errors are correlated in time, so "
                           "its NEES wanders more slowly than the filter's.",
                           "NIS and NEES against chi-square bounds"))  # fmt: skip
        if truth is not None and not all(has_correlations(s.table) for s in series):
            blocks.append(Text("NEES from the sigma columns only: this result set has no "
                               "correlation columns (written by older versions)."))  # fmt: skip
    blocks.append(consistency_table(inputs))
    sections.append(Section("Consistency: NIS and NEES", blocks))
    me = model_error_table(inputs)
    if me is not None:
        sections.append(Section("Pressure-model error", [me]))
    sections.append(Section("Scale and bias per tap", [
        calibration_table(inputs, None if shot is None else shot.truth_taps)]))  # fmt: skip
    res = [
        (r.label, COLORS["smoother" if r.kind == "smoother" else "batch"], r.residuals)
        for r in (inputs.smoother, inputs.batch)
        if r is not None and r.residuals is not None
    ]
    if res:
        taps = [str(t) for t in inputs.results[0].taps["tap"]]
        rs = [fg.Series(lab, col, tab) for lab, col, tab in res]
        spectra = [(s.label, residual_spectrum(s.table, taps)) for s in rs]
        sections.append(Section("Pressure residuals", [
            _fig(fg.residuals_figure(rs, taps),
                 "Reading minus the pressure predicted from the estimates and the tap's scale "
                 "and bias, per tap; the legend gives the RMS.", "pressure residuals per tap"),
            _fig(fg.spectrum_figure(spectra, taps),
                 f"Welch power spectral density of each tap's residual (instants at "
                 f"{spectra[0][1].rate_hz:.0f} Hz). White measurement noise gives a flat "
                 "spectrum; peaks at the roll or pitch frequencies are pressure-model or "
                 "calibration error.", "residual spectra"),
        ]))  # fmt: skip
    if shot is not None and shot.mach_sources is not None:
        ms = [s for s in series if not s.label.startswith("filter")]
        sections.append(Section("Mach: nose tap and radar", [
            _fig(fg.mach_sources_figure(shot.mach_sources, shot.radar_points, ms),
                 "Left: Mach from the nose tap read as a stagnation pressure (a priori "
                 "calibration), from the radar speed, and as estimated. Right: nose-tap Mach "
                 "against radar Mach (thesis figure 7.3); the nose tap reads low at incidence.",
                 "nose-tap Mach against radar Mach"),
        ]))  # fmt: skip
    sections.append(Section("Settings and versions", [settings_table(inputs)]))
    return sections


def truth_warnings(inputs: ReportInputs, shot: ShotTables | None) -> list[str]:
    """With truth, the estimators whose sigmas do not describe their errors, for the result
    sets whose jobs did not already say so (the batch method's; older smoother results)."""
    from cevkf.pipeline.quality.consistency import truth_notes

    if shot is None or shot.truth is None:
        return []
    out: list[str] = []
    sm, ba = inputs.smoother, inputs.batch
    tables: list[tuple[str, pd.DataFrame | None, ResultSet | None]] = [
        (sm.filter_label, sm.filtered, sm) if sm is not None else ("", None, None),
        (sm.label, sm.estimates, sm) if sm is not None else ("", None, None),
        (ba.label, ba.estimates, ba) if ba is not None else ("", None, None),
    ]
    for label, table, owner in tables:
        if table is None or owner is None or "consistency" in owner.summary:
            continue
        sc = error_summary(table, shot.truth)
        score = {"within_3sigma": dict(zip(("mach", "alpha", "beta"), sc.within_3sigma,
                                           strict=True)), "mean_nees": sc.mean_nees}  # fmt: skip
        out += truth_notes({label: score})
    return out


def report_warnings(
    inputs: ReportInputs, notes: Sequence[str] = (), shot: ShotTables | None = None
) -> list[str]:
    """The runs' warnings (summary.json), then what was noticed making the report."""
    out: list[str] = []
    for r in inputs.results:
        for w in r.summary.get("warnings") or []:
            line = f"{r.label}: {w}"
            if line not in out:
                out.append(line)
    return out + truth_warnings(inputs, shot) + list(inputs.notes) + list(notes)


def _versions() -> str:
    """Python and the numerical libraries' versions, for the footer."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    out = [f"Python {platform.python_version()}"]
    for name in ("numpy", "scipy", "numba", "pandas", "matplotlib"):
        try:
            out.append(f"{name} {version(name)}")
        except PackageNotFoundError:  # pragma: no cover - a broken environment
            out.append(f"{name} ?")
    return ", ".join(out)


def build_report(
    inputs: ReportInputs, shot: ShotTables | None, *, notes: Sequence[str] = ()
) -> str:
    """The HTML page of a shot's results (see ``docs/report.md``)."""
    from cevkf import __version__

    kinds = " and ".join(r.label for r in inputs.results)
    return render_page(
        f"cevkf report: shot {inputs.shot_id}",
        report_sections(inputs, shot),
        subtitle=f"{kinds}; from {inputs.path}",
        headline=_headline(inputs, shot),
        warnings=report_warnings(inputs, notes, shot),
        footer=f"Made by cevkf {__version__} (cevkf report) with {_versions()}.",
    )


__all__ = [
    "build_report",
    "calibration_table",
    "flight_series",
    "report_sections",
    "report_warnings",
]
