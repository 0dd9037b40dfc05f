"""Streamed estimates: JSON lines or CSV, one line per estimate, flushed as it is written.

Numbers are written as ``%.12g`` writes them, 12 significant digits, far
beyond any estimate's sigma (a whole number without a decimal point: JSON
has one number type); integers exactly; non-finite numbers and missing
values as ``null`` (JSON) or an empty field (CSV). A line is formatted by one ``%``
template per combination of column types (cached), which is three times
faster than ``json.dumps`` of a dict with ``repr`` of every float: at 200
lines per second of shot the formatting was a third of what a replay at 30
times real speed may spend.
"""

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


FLOAT_FORMAT = "%.12g"


def _json_value(value: Any) -> str:
    """One value as JSON text, numbers as the templates write them."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "null"
    if isinstance(value, float):
        return FLOAT_FORMAT % value
    return json.dumps(value)


def _csv_field(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return FLOAT_FORMAT % value if isinstance(value, float) else str(value)


# Types a template formats directly (bool, a subclass of int, is not one of them).
_DIRECT = {float: FLOAT_FORMAT, int: "%d"}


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
        # Column types -> (template, indexes of the values it takes); None: no template.
        self._templates: dict[tuple[type, ...], tuple[str, list[int]] | None] = {}
        if fmt == "csv":
            fh.write(",".join(columns) + "\n")
            fh.flush()

    def _template(self, types: tuple[type, ...]) -> tuple[str, list[int]] | None:
        """The line template for values of these types, and which values it takes.

        None when some type is not written directly (the general path then runs).
        """
        parts = []
        idx = []
        jsonl = self.fmt == "jsonl"
        for i, (col, tp) in enumerate(zip(self.columns, types, strict=True)):
            if tp is type(None):
                spec = "null" if jsonl else ""
            elif tp in _DIRECT:
                spec = _DIRECT[tp]
                idx.append(i)
            else:
                return None
            # A '%' in a tap's name must not be read as a conversion.
            parts.append(json.dumps(col).replace("%", "%%") + ": " + spec if jsonl else spec)
        text = "{" + ", ".join(parts) + "}" if jsonl else ",".join(parts)
        return text + "\n", idx

    def format(self, row: dict[str, Any]) -> str:
        """The line of ``row`` (with its newline)."""
        vals: list[Any] = [row.get(c) for c in self.columns]
        types = tuple(map(type, vals))
        if types not in self._templates:
            self._templates[types] = self._template(types)
        found = self._templates[types]
        if found is not None:
            tmpl, idx = found
            args = tuple([vals[i] for i in idx])
            try:
                total = sum(args)
            except OverflowError:  # an int beyond any float
                total = math.inf
            if total - total == 0.0:  # every number finite (a sum of modest values)
                return tmpl % args
        # The same text value by value: non-finite numbers, other types.
        if self.fmt == "csv":
            return ",".join(_csv_field(v) for v in vals) + "\n"
        pairs = (
            f"{json.dumps(c)}: {_json_value(v)}" for c, v in zip(self.columns, vals, strict=True)
        )
        return "{" + ", ".join(pairs) + "}\n"

    def write(self, row: dict[str, Any]) -> None:
        """One estimate, flushed."""
        self.fh.write(self.format(row))
        self.fh.flush()
        self.lines += 1


__all__ = ["FORMATS", "EstimateWriter", "format_for"]
