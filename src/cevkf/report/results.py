"""Reading result sets of ``cevkf batch`` and ``cevkf smooth`` (and run directories of both).

A *result set* is a directory with ``summary.json``, ``estimates.csv`` and
``taps.csv`` (and, from the smoother, ``filtered.csv`` and ``nis.csv``;
``residuals.csv`` from both). A *run directory* (``cevkf run``) holds one of
each in ``batch/`` and ``smooth/``. Every problem is an
:class:`~cevkf.errors.InputError` naming the file, and the column and row.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cevkf.errors import InputError
from cevkf.tables import read_csv_table, read_json_object

FLIGHT_COLUMNS = (
    "t_s",
    "mach",
    "alpha_deg",
    "beta_deg",
    "mach_sigma",
    "alpha_sigma_deg",
    "beta_sigma_deg",
)
CORRELATION_COLUMNS = ("mach_alpha_corr", "mach_beta_corr", "alpha_beta_corr")
TAP_COLUMNS = ("tap", "scale", "scale_sigma", "bias_pa", "bias_sigma_pa")
NIS_COLUMNS = ("t_s", "nis", "nis_dof")
BATCH, SMOOTHER = "batch", "smoother"


@dataclass(frozen=True)
class ResultSet:
    """One estimator's result set, as read from its directory.

    Attributes
    ----------
    kind : {"batch", "smoother"}
    path : Path
        The result directory.
    summary : dict
        ``summary.json``.
    estimates : DataFrame
        ``estimates.csv``: Mach, ``alpha_deg``, ``beta_deg`` and their sigmas at ``t_s`` (s);
        the smoothed estimates for a smoother result set.
    taps : DataFrame
        ``taps.csv``: scale (1) and ``bias_pa`` (Pa) per tap, with sigmas.
    residuals : DataFrame or None
        ``residuals.csv``: ``<tap>_residual_pa`` per instant (Pa), NaN where unused.
    filtered : DataFrame or None
        ``filtered.csv`` (smoother only): the causal filter's estimates.
    nis : DataFrame or None
        ``nis.csv`` (smoother only): the filter's NIS and its degrees of freedom per instant.
    """

    kind: str
    path: Path
    summary: dict[str, Any]
    estimates: pd.DataFrame
    taps: pd.DataFrame
    residuals: pd.DataFrame | None = None
    filtered: pd.DataFrame | None = None
    nis: pd.DataFrame | None = None

    @property
    def label(self) -> str:
        """How figures name the estimator (``batch minvar``, ``smoother (ekf)``)."""
        method = str(self.summary.get("method", ""))
        return f"batch {method}".strip() if self.kind == BATCH else f"smoother ({method})"

    @property
    def filter_label(self) -> str:
        """How figures name the causal filter of a smoother result set (``filter (ekf)``)."""
        return f"filter ({self.summary.get('method', '')})"


@dataclass(frozen=True)
class ReportInputs:
    """What a report is built from: a batch and/or a smoother result set.

    ``notes`` are what was noticed while reading (a missing optional file).
    """

    path: Path
    batch: ResultSet | None = None
    smoother: ResultSet | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def results(self) -> list[ResultSet]:
        """The result sets present, smoother first."""
        return [r for r in (self.smoother, self.batch) if r is not None]

    @property
    def shot_id(self) -> str:
        """The shot both result sets came from."""
        return str(self.results[0].summary.get("shot", "?"))


def _header(path: Path) -> list[str]:
    try:
        return list(pd.read_csv(path, nrows=0, comment="#").columns)
    except (pd.errors.EmptyDataError, pd.errors.ParserError):
        return []


def read_table(
    path: Path, *, required: tuple[str, ...], numeric: tuple[str, ...], what: str
) -> pd.DataFrame:
    """A result table: required columns present, numeric ones finite (other columns kept)."""
    extra = [c for c in _header(path) if c not in required] if path.is_file() else []
    return read_csv_table(path, required=required, numeric=numeric, optional=extra, what=what)


def _nullable_numbers(df: pd.DataFrame, columns: list[str], path: Path) -> None:
    """Columns that may be empty (NaN) but hold numbers where they are not."""
    for col in columns:
        values = pd.to_numeric(df[col], errors="coerce")
        bad = values.isna() & df[col].notna()
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            raise InputError(f"value {df[col].iloc[i]!r} is not a number", path=path,
                             column=col, row=i + 1)  # fmt: skip
        df[col] = values.astype(float)


def _flight_table(path: Path, what: str) -> pd.DataFrame:
    df = read_table(path, required=FLIGHT_COLUMNS, numeric=("t_s",), what=what)
    present = [c for c in CORRELATION_COLUMNS if c in df.columns]
    _nullable_numbers(df, list(FLIGHT_COLUMNS[1:]) + present, path)
    t = df["t_s"].to_numpy()
    if t.shape[0] > 1 and not np.all(np.diff(t) > 0):
        i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 2
        raise InputError("times must increase", path=path, column="t_s", row=i)
    return df


def _residuals(path: Path, taps: list[str]) -> pd.DataFrame:
    cols = tuple(f"{t}_residual_pa" for t in taps)
    df = read_table(path, required=("t_s", *cols), numeric=("t_s",), what="residuals")
    _nullable_numbers(df, list(cols), path)
    return df


def read_result_set(directory: str | Path) -> ResultSet:
    """Read one ``cevkf batch`` or ``cevkf smooth`` result directory.

    Raises
    ------
    InputError
        No ``summary.json``, or a table missing, malformed, or disagreeing with another.
    """
    d = Path(directory)
    summary = read_json_object(
        d / "summary.json",
        what="summary",
        missing="not a result set of cevkf batch or cevkf smooth, nor a run directory of "
        "cevkf run (no summary.json)",
    )
    kind = SMOOTHER if (d / "filtered.csv").is_file() or "engine" in summary else BATCH
    est = _flight_table(d / "estimates.csv", "estimates")
    taps = read_table(d / "taps.csv", required=TAP_COLUMNS, numeric=TAP_COLUMNS[1:], what="taps")
    tap_ids = [str(t) for t in taps["tap"]]
    res = _residuals(d / "residuals.csv", tap_ids) if (d / "residuals.csv").is_file() else None
    filtered = nis = None
    if kind == SMOOTHER:
        filtered = _flight_table(d / "filtered.csv", "filtered estimates")
        if (d / "nis.csv").is_file():
            nis = read_table(d / "nis.csv", required=NIS_COLUMNS, numeric=("t_s", "nis_dof"),
                             what="NIS")  # fmt: skip
            _nullable_numbers(nis, ["nis"], d / "nis.csv")
    for name, table in (("residuals.csv", res), ("filtered.csv", filtered), ("nis.csv", nis)):
        if table is not None and len(table) != len(est):
            raise InputError(
                f"{len(table)} rows where estimates.csv has {len(est)}: not the same result set",
                path=d / name,
            )
    return ResultSet(kind, d, summary, est, taps, res, filtered, nis)


def read_report_inputs(directory: str | Path) -> ReportInputs:
    """A run directory (``batch/`` and ``smooth/``) or a single result set.

    Raises
    ------
    InputError
        Neither, or two result sets of different shots.
    """
    d = Path(directory)
    if not d.is_dir():
        raise InputError("not a directory (expected a result set or a run directory)", path=d)
    notes: list[str] = []
    if (d / "summary.json").is_file():
        one = read_result_set(d)
        if one.kind == BATCH:
            return ReportInputs(d, batch=one, notes=notes)
        return ReportInputs(d, smoother=one, notes=notes)
    parts = {
        name: d / name for name in ("batch", "smooth") if (d / name / "summary.json").is_file()
    }
    if not parts:
        raise InputError(
            "not a result set of cevkf batch or cevkf smooth, nor a run directory of cevkf run "
            "(no summary.json, batch/summary.json or smooth/summary.json)",
            path=d,
        )
    batch = read_result_set(parts["batch"]) if "batch" in parts else None
    smoother = read_result_set(parts["smooth"]) if "smooth" in parts else None
    for name in ("batch", "smooth"):
        if name not in parts:
            notes.append(f"{d / name} has no result set: its estimator is not shown")
    if batch is not None and smoother is not None:
        a, b = batch.summary.get("shot"), smoother.summary.get("shot")
        if a != b:
            raise InputError(f"result set of shot {b!r} where batch/ has shot {a!r}",
                             path=parts["smooth"] / "summary.json", field="shot")  # fmt: skip
    return ReportInputs(d, batch=batch, smoother=smoother, notes=notes)


__all__ = [
    "BATCH",
    "SMOOTHER",
    "ReportInputs",
    "ResultSet",
    "read_report_inputs",
    "read_result_set",
]
