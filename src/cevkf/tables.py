"""Validated reading and atomic writing of the small CSV tables cevkf uses.

Every problem is reported with the file, column and 1-based data row.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cevkf.errors import InputError, plain


def read_csv_table(
    path: str | Path,
    *,
    required: Sequence[str],
    numeric: Sequence[str] = (),
    optional: Sequence[str] = (),
    what: str = "table",
) -> pd.DataFrame:
    """Read a CSV table and check its columns and numeric content.

    Parameters
    ----------
    path : str or Path
        CSV file; lines starting with ``#`` are comments.
    required : sequence of str
        Columns that must be present.
    numeric : sequence of str
        Columns (required or optional, when present) that must be finite numbers.
    optional : sequence of str
        Columns that may be present; any other column is an error, so that a
        misspelt or unit-less name (``alpha`` for ``alpha_deg``) is caught.
    what : str
        What the table is, for messages.

    Raises
    ------
    InputError
        Missing file, empty file, missing or unknown column, non-numeric or
        non-finite value.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{what} file not found", path=p)
    try:
        df = pd.read_csv(p, comment="#", skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise InputError(f"{what} file is empty", path=p) from None
    except pd.errors.ParserError as exc:
        raise InputError(f"{what} file is not valid CSV ({exc})", path=p) from None
    df.columns = [str(c).strip() for c in df.columns]
    if len(df) == 0:
        raise InputError(f"{what} file has a header but no data rows", path=p)
    allowed = set(required) | set(optional)
    for col in required:
        if col not in df.columns:
            raise InputError(
                f"missing required column (expected columns: {', '.join(required)})",
                path=p,
                column=col,
            )
    for col in df.columns:
        if col not in allowed:
            raise InputError(
                f"unknown column (allowed: {', '.join(sorted(allowed))})", path=p, column=col
            )
    for col in numeric:
        if col not in df.columns:
            continue
        values = pd.to_numeric(df[col], errors="coerce")
        bad = ~np.isfinite(values.to_numpy(dtype=float))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(
                f"value {plain(df[col].iloc[i])!r} is not a finite number",
                path=p,
                column=col,
                row=i + 1,
            )
        df[col] = values.astype(float)
    return df


# JSON nesting no file of cevkf needs (a shot's simulator configuration is 4 deep).
MAX_JSON_DEPTH = 32
# Metadata, prior and configuration files are a few hundred kB at most.
MAX_JSON_BYTES = 50_000_000


def load_json(path: str | Path, *, what: str = "metadata", missing: str | None = None) -> Any:
    """Parse a JSON file strictly: UTF-8, bounded size and depth, finite numbers.

    Raises
    ------
    InputError
        Naming the file (and the byte offset, line or field) of the first problem.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(missing or f"{what} file not found", path=p)
    size = p.stat().st_size
    if size > MAX_JSON_BYTES:
        raise InputError(
            f"{size} bytes, larger than any {what} file (at most {MAX_JSON_BYTES})", path=p
        )
    raw = p.read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise InputError(
            f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}, line {line})",
            path=p,
        ) from None
    # Depth before parsing: the parser recurses, and a crafted '[[[[...' exhausts the stack.
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
            if deepest > MAX_JSON_DEPTH:
                raise InputError(f"JSON nested deeper than {MAX_JSON_DEPTH} levels", path=p)
        elif ch in "]}":
            depth -= 1
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON ({exc.msg}, line {exc.lineno})", path=p) from None
    except (RecursionError, ValueError) as exc:  # ValueError: int beyond the digit limit
        raise InputError(f"not valid JSON ({exc})", path=p) from None
    return doc


def json_default(obj: Any) -> Any:
    """``json.dumps``'s ``default`` for numpy values: scalars as Python numbers, arrays as
    lists; anything else is not serialisable (``TypeError``)."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj)}")


def read_json_object(path: str | Path, *, what: str, missing: str | None = None) -> dict[str, Any]:
    """Read a JSON file that must hold an object (:func:`load_json`'s checks); errors name it."""
    doc = load_json(path, what=what, missing=missing)
    if not isinstance(doc, dict):
        raise InputError("expected a JSON object", path=Path(path))
    return doc


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it over ``path`` on success.

    Nothing is left half written: on an exception the temporary file is removed
    and an existing ``path`` is untouched. A write's ``OSError`` that names no file
    (``write()`` and pyarrow's writer fail so when the disk is full) is raised again
    naming ``path``.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp creates 0600; give the file the permissions a plain open() would.
    umask = os.umask(0)
    os.umask(umask)
    tmp_path.chmod(0o666 & ~umask)
    try:
        yield tmp_path
        tmp_path.replace(target)
    except OSError as exc:
        if exc.filename is not None or not exc.errno:
            raise
        raise OSError(exc.errno, os.strerror(exc.errno), str(target)) from exc
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_csv_atomic(df: pd.DataFrame, path: str | Path, *, float_format: str = "%.17g") -> None:
    """Write ``df`` as CSV atomically, floats with round-trip precision.

    With the default format the table goes through pyarrow's CSV writer (a
    shortest round-trip representation of every float, several times faster
    than pandas' ``%.17g``); unusual content (quotes, delimiters in strings)
    falls back to pandas.
    """
    with atomic_path(path) as tmp:
        if float_format == "%.17g" and _write_csv_arrow(df, tmp):
            return
        df.to_csv(tmp, index=False, float_format=float_format)


def _write_csv_arrow(df: pd.DataFrame, path: Path) -> bool:
    import pyarrow as pa
    import pyarrow.csv as pacsv

    try:
        table = pa.Table.from_pandas(df, preserve_index=False)
        opts = pacsv.WriteOptions(quoting_style="none", quoting_header="none")
        pacsv.write_csv(table, str(path), write_options=opts)
    except (pa.ArrowInvalid, pa.ArrowTypeError, pa.ArrowNotImplementedError):
        return False
    return True
