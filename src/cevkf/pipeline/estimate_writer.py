"""Streamed estimates: JSON lines or CSV, one line per estimate, flushed as it is written."""

from __future__ import annotations

import json
import math
from typing import Any, TextIO

FORMATS = ("jsonl", "csv")
_SUFFIXES = {".jsonl": "jsonl", ".ndjson": "jsonl", ".json": "jsonl", ".csv": "csv"}


def format_for(target: str, explicit: str | None) -> str:
    """The stream format: ``explicit``, else from the file name (``-``: JSON lines).

    Raises
    ------
    ValueError
        The name has another suffix and no format was given.
    """
    if explicit is not None:
        return explicit
    if target == "-":
        return "jsonl"
    for suffix, fmt in _SUFFIXES.items():
        if target.lower().endswith(suffix):
            return fmt
    raise ValueError(
        f"cannot tell the format of {target!r} from its name (.jsonl, .ndjson, .json or "
        ".csv): give --format"
    )


def _plain(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _csv_field(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


class EstimateWriter:
    """Write estimate rows to an open text stream, flushing after every line.

    Parameters
    ----------
    fh : text stream
    fmt : {"jsonl", "csv"}
    columns : list of str
        The fields of every row, in order (CSV header; JSON key order).
    """

    def __init__(self, fh: TextIO, fmt: str, columns: list[str]) -> None:
        if fmt not in FORMATS:
            raise ValueError(f"format must be one of {FORMATS}")
        self.fh = fh
        self.fmt = fmt
        self.columns = columns
        self.lines = 0
        if fmt == "csv":
            fh.write(",".join(columns) + "\n")
            fh.flush()

    def write(self, row: dict[str, Any]) -> None:
        """One estimate, flushed."""
        if self.fmt == "csv":
            line = ",".join(_csv_field(row.get(c)) for c in self.columns)
        else:
            line = json.dumps({c: _plain(row.get(c)) for c in self.columns})
        self.fh.write(line + "\n")
        self.fh.flush()
        self.lines += 1


__all__ = ["FORMATS", "EstimateWriter", "format_for"]
