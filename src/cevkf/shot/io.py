"""Reading and writing shot directories (see ``docs/shot_format.md``).

A shot directory holds ``shot.json`` (metadata and the channel list), one
table per group of channels (CSV or Parquet), ``radar.*`` and, for simulated
shots, ``truth.csv`` and ``truth_taps.csv``. The reader validates everything
and names the file, column and row of the first problem; the writer builds the
whole directory beside the target and renames it into place.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cevkf.errors import InputError, is_number, plain
from cevkf.layouts import LAYOUT_COLUMNS, TapLayout, layout_from_frame
from cevkf.shot.fileformat import (
    _FORMATS,
    _NUMERIC_SECTIONS,
    _UNIT_TOKENS,
    FORMAT_NAME,
    FORMAT_VERSION,
    MAX_COLUMNS,
    MAX_HEADER_BYTES,
    MAX_POSITION_M,
    MAX_PRESSURE_PA,
    MAX_SCALE,
    MAX_SPEED_M_S,
    MAX_TIME_S,
    METADATA_FILE,
    RADAR_COLUMNS,
    TRUTH_REQUIRED,
)
from cevkf.shot.model import (
    CHANNEL_KINDS,
    Calibration,
    Channel,
    RadarTrack,
    Shot,
    ShotMetadata,
    TapTruth,
    Truth,
)
from cevkf.shot.schema import validate_document
from cevkf.shot.write import write_shot
from cevkf.tables import load_json


def _require(
    doc: dict[str, Any], key: str, kind: type | tuple[type, ...], path: Path, where: str = ""
) -> Any:
    full = f"{where}{key}"
    if key not in doc:
        raise InputError("missing metadata field", path=path, field=full)
    value = doc[key]
    if not isinstance(value, kind) or (
        isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,))
    ):
        name = kind.__name__ if isinstance(kind, type) else "/".join(k.__name__ for k in kind)
        raise InputError(f"expected {name}, got {type(value).__name__}", path=path, field=full)
    return value


def _csv_tail(path: Path, n_rows: int) -> str | None:
    """Check the last line of a CSV table against its header.

    A last line with fewer fields than the header is a truncated file (an
    error). A last line without a line end may have had its last value cut:
    returned as a note.
    """
    with path.open("rb") as fh:
        header = b""
        for line in fh:
            if not line.lstrip().startswith(b"#") and line.strip():
                header = line
                break
        fh.seek(0, 2)
        size = fh.tell()
        fh.seek(max(0, size - 65536))
        tail = fh.read()
    body = tail.rstrip(b"\r\n")
    if not body:
        return None
    last = body.rsplit(b"\n", 1)[-1]
    n_header = header.count(b",") + 1
    n_last = last.count(b",") + 1
    if n_last < n_header:
        raise InputError(
            f"the last line has {n_last} of the header's {n_header} fields: the file is truncated",
            path=path,
            row=n_rows,
        )
    if not tail.endswith(b"\n"):
        return (
            f"{path}, row {n_rows}: the last line has no line end; the file may be truncated "
            "and its last value cut"
        )
    return None


def _csv_header(path: Path) -> list[str]:
    """The CSV header's column names, read alone first (bounded in bytes and columns)."""
    with path.open("rb") as fh:
        for n_line, line in enumerate(fh, start=1):
            if len(line) > MAX_HEADER_BYTES:
                raise InputError(
                    f"header line {n_line} is longer than {MAX_HEADER_BYTES} bytes", path=path
                )
            if not line.strip() or line.lstrip().startswith(b"#"):
                continue
            text = _decode(line, path, n_line - 1)
            names = [c.strip() for c in text.rstrip("\r\n").split(",")]
            if len(names) > MAX_COLUMNS:
                raise InputError(
                    f"the header has {len(names)} columns, more than the {MAX_COLUMNS} a shot's "
                    "table can have",
                    path=path,
                    row=0,
                )
            return names
    raise InputError("file has no header line", path=path)


def _decode(raw: bytes, path: Path, row: int) -> str:
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(
            f"not UTF-8 text (byte 0x{raw[exc.start]:02x}; a UTF-16 or binary file?)",
            path=path,
            row=row,
        ) from None


def _first_bad_utf8_row(path: Path) -> tuple[int, int]:
    """Data row (1-based, header row 0) and byte of the first line that is not UTF-8."""
    row = -1
    with path.open("rb") as fh:
        for line in fh:
            if line.strip() and not line.lstrip().startswith(b"#"):
                row += 1
            try:
                line.decode("utf-8")
            except UnicodeDecodeError as exc:
                return max(row, 0), line[exc.start]
    return 0, 0


def _read_parquet(path: Path) -> pd.DataFrame:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        schema = pq.read_schema(path)
    except Exception as exc:  # pyarrow raises several types for damaged files
        raise InputError(
            f"not a valid Parquet file, truncated or corrupt ({exc})", path=path
        ) from None
    if len(schema.names) > MAX_COLUMNS:
        raise InputError(
            f"{len(schema.names)} columns, more than the {MAX_COLUMNS} a shot's table can have",
            path=path,
        )
    for f in schema:
        t = f.type
        if not (pa.types.is_floating(t) or pa.types.is_integer(t) or pa.types.is_string(t)
                or pa.types.is_large_string(t) or pa.types.is_dictionary(t)):  # fmt: skip
            raise InputError(
                f"column of type {t}: a shot's columns hold numbers (float or integer)",
                path=path,
                column=f.name,
            )
    try:
        df = pd.read_parquet(path, engine="pyarrow")
    except Exception as exc:  # pyarrow raises several types for damaged files
        raise InputError(
            f"not a valid Parquet file, truncated or corrupt ({exc})", path=path
        ) from None
    return df


def _read_table(path: Path, what: str, notes: list[str] | None = None) -> pd.DataFrame:
    if not path.is_file():
        raise InputError(f"{what} file is missing", path=path)
    if path.stat().st_size == 0:
        raise InputError(f"{what} file is empty", path=path)
    if path.suffix == ".parquet":
        df = _read_parquet(path)
        if len(df) == 0:
            raise InputError(f"{what} file has no data rows", path=path)
        return df
    header = _csv_header(path)
    dup = sorted({c for c in header if header.count(c) > 1})
    if dup:
        raise InputError("column appears more than once in the header", path=path, column=dup[0])
    try:
        df = pd.read_csv(path, comment="#", encoding="utf-8")
    except pd.errors.EmptyDataError:
        raise InputError(f"{what} file is empty", path=path) from None
    except pd.errors.ParserError as exc:
        raise InputError(f"not valid CSV ({exc})", path=path) from None
    except UnicodeDecodeError:
        row, byte = _first_bad_utf8_row(path)
        raise InputError(f"not UTF-8 text (byte 0x{byte:02x})", path=path, row=row) from None
    if len(df) == 0:
        raise InputError(f"{what} file has a header but no data rows", path=path)
    note = _csv_tail(path, len(df))
    if note is not None and notes is not None:
        notes.append(note)
    return df


def _numeric_column(df: pd.DataFrame, col: str, path: Path) -> np.ndarray:
    if col not in df.columns:
        raise InputError(
            f"missing column (has: {', '.join(map(str, df.columns))})", path=path, column=col
        )
    raw = df[col]
    if pd.api.types.is_bool_dtype(raw):
        raise InputError(
            f"wrong type: {plain(raw.iloc[0])!r} is a boolean, not a number",
            path=path,
            column=col,
            row=1,
        )
    if pd.api.types.is_numeric_dtype(raw):
        vals = raw.to_numpy(dtype=float)
    else:
        kinds = raw.map(type)
        odd = np.flatnonzero(~kinds.isin([str, int, float]).to_numpy() & raw.notna().to_numpy())
        if odd.size:
            i = int(odd[0])
            raise InputError(
                f"wrong type: {plain(raw.iloc[i])!r} ({type(raw.iloc[i]).__name__}) is not a "
                "plain number",
                path=path,
                column=col,
                row=i + 1,
            )
        coerced = pd.to_numeric(raw, errors="coerce")
        vals = coerced.to_numpy(dtype=float)
        bad = np.flatnonzero(np.isnan(vals) & raw.notna().to_numpy())
        if bad.size:
            i = int(bad[0])
            raise InputError(
                f"wrong type: {plain(raw.iloc[i])!r} is not a number",
                path=path,
                column=col,
                row=i + 1,
            )
    nan = np.flatnonzero(~np.isfinite(vals))
    if nan.size:
        i = int(nan[0])
        hint = " (file truncated?)" if i == len(vals) - 1 else ""
        raise InputError(f"missing or non-finite value{hint}", path=path, column=col, row=i + 1)
    return vals


def _check_time(t: np.ndarray, col: str, path: Path) -> None:
    d = np.diff(t)
    bad = np.flatnonzero(d <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        what = "duplicated" if d[bad[0]] == 0 else "unsorted (goes back in time)"
        raise InputError(
            f"time is {what}: {float(t[i - 1])!r} then {float(t[i])!r}",
            path=path,
            column=col,
            row=i + 1,
        )


def _time_window(doc: dict[str, Any]) -> tuple[float, float]:
    """Times a shot's tables may hold (s after muzzle exit).

    Never before muzzle exit; with ``telemetry.record_start_s`` and
    ``duration_s``, never later than the record's end by more than its own
    length (or 1 s); without them, within :data:`MAX_TIME_S`. The radar may
    start before the telemetry (it tracks from the muzzle).
    """
    tel = doc.get("telemetry", {})
    start, dur = tel.get("record_start_s"), tel.get("duration_s")
    if is_number(start) and is_number(dur):
        return 0.0, float(start) + 2.0 * float(dur) + 1.0
    return 0.0, MAX_TIME_S


def _check_time_range(t: np.ndarray, col: str, path: Path, window: tuple[float, float]) -> None:
    lo, hi = window
    bad = np.flatnonzero((t < lo) | (t > hi))
    if bad.size:
        i = int(bad[0])
        what = (
            "before muzzle exit (times count seconds after it)"
            if t[i] < lo
            else f"after the record's end (times within [{lo:g}, {hi:g}] s)"
        )
        raise InputError(f"time {plain(t[i])!r} s is {what}", path=path, column=col, row=i + 1)


def _check_rows_agree(
    channels: dict[str, Channel], tpaths: dict[str, Path], time_columns: dict[str, str]
) -> None:
    """The channels of one table were sampled in one frame per row: their times agree."""
    by_table: dict[str, list[Channel]] = {}
    for ch in channels.values():
        by_table.setdefault(ch.table, []).append(ch)
    for name, chans in by_table.items():
        if len(chans) < 2 or chans[0].t_s.shape[0] < 3:
            continue
        t = np.stack([c.t_s for c in chans])
        period = float(np.median(np.diff(t[0])))
        centre = np.median(t, axis=0)
        off = np.abs(t - centre)
        bad = np.flatnonzero(off.max(axis=0) > 2.0 * period + 1e-9)
        if bad.size:
            i = int(bad[0])
            j = int(np.argmax(off[:, i]))
            raise InputError(
                f"time {plain(t[j, i])!r} s is {plain(off[j, i])!r} s from the other channels "
                f"of its row (one frame is {period:.3g} s): a corrupted time",
                path=tpaths[name],
                column=time_columns[chans[j].name],
                row=i + 1,
            )


def _inside(root: Path, name: str, meta_path: Path, field: str) -> Path:
    """``root / name`` if it stays inside the shot directory (symlinks resolved)."""
    p = root / name
    if Path(name).is_absolute():
        raise InputError(
            "an absolute path: tables and truth files are named relative to the shot directory",
            path=meta_path,
            field=field,
        )
    try:
        inside = p.resolve().is_relative_to(root.resolve())
    except (OSError, RuntimeError, ValueError):  # a symlink loop; a NUL in the name
        raise InputError("the path cannot be resolved (a symlink loop?)", path=meta_path,
                         field=field) from None  # fmt: skip
    if not inside:
        raise InputError(
            "names a file outside the shot directory (after resolving '..' and symlinks)",
            path=meta_path,
            field=field,
        )
    return p


def _check_magnitudes(vals: np.ndarray, col: str, path: Path, limit: float, unit: str) -> None:
    bad = np.flatnonzero(np.abs(vals) > limit)
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{plain(vals[i])!r} {unit} is beyond any physical value (|value| <= {limit:g})",
            path=path,
            column=col,
            row=i + 1,
        )


def _layout(doc: dict[str, Any], path: Path) -> tuple[TapLayout, Calibration]:
    lay = _require(doc, "layout", dict, path)
    taps = _require(lay, "taps", list, path, "layout.")
    if not taps:
        raise InputError("layout has no taps", path=path, field="layout.taps")
    for i, t in enumerate(taps):
        if not isinstance(t, dict):
            raise InputError("expected an object", path=path, field=f"layout.taps[{i}]")
        for key in LAYOUT_COLUMNS:
            if key not in t:
                raise InputError(
                    "missing metadata field", path=path, field=f"layout.taps[{i}].{key}"
                )
            if key != "tap" and not is_number(t[key]):
                raise InputError(
                    f"expected a number, got {t[key]!r}", path=path, field=f"layout.taps[{i}].{key}"
                )
    frame = pd.DataFrame(taps)
    layout = layout_from_frame(frame, name=str(lay.get("name", "shot")), path=path)
    n = layout.n_taps

    def col(name: str, default: float) -> np.ndarray:
        if name not in frame.columns:
            return np.full(n, default)
        v = pd.to_numeric(frame[name], errors="coerce").to_numpy(dtype=float)
        if np.any(~np.isfinite(v)):
            i = int(np.flatnonzero(~np.isfinite(v))[0])
            raise InputError("not a finite number", path=path, field=f"layout.taps[{i}].{name}")
        return v

    cal = Calibration(
        col("scale_prior", 1.0),
        col("scale_sigma", 0.01),
        col("bias_prior_pa", 0.0),
        col("bias_sigma_pa", 0.005 * float(np.max(layout.full_scale_pa))),
        col("static_error_pa", 0.0) if "static_error_pa" in frame.columns else None,
    )
    # Signs and ranges are the schema's (cevkf.shot.schema); a column some taps lack is
    # NaN above and refused there.
    return layout, cal


def _unit_in_name(key: str) -> bool:
    return "_" in key and key.rsplit("_", 1)[1] in _UNIT_TOKENS


def _check_metadata_numbers(doc: dict[str, Any], path: Path) -> None:
    """Fields with a unit in their name hold numbers (``mass_kg: "1.3 kg"`` is an error)."""
    for section in _NUMERIC_SECTIONS:
        sec = doc.get(section, {})
        if not isinstance(sec, dict):
            raise InputError(
                f"expected an object, got {type(sec).__name__}", path=path, field=section
            )
        for key, value in sec.items():
            where = f"{section}.{key}"
            if not _unit_in_name(key):
                continue
            values = value if isinstance(value, list) else [value]
            for v in values:
                if not is_number(v) or not np.isfinite(v):
                    raise InputError(
                        f"expected a number (the unit is in the name), got {v!r}",
                        path=path,
                        field=where,
                    )


def read_shot(
    directory: str | Path,
    *,
    document: dict[str, Any] | None = None,
    frames: Mapping[str, pd.DataFrame] | None = None,
) -> Shot:
    """Read and validate a shot directory, or a shot held in memory.

    Parameters
    ----------
    directory : str or Path
        The shot directory. With ``document`` and ``frames`` it is only the
        name used in messages (e.g. where live telemetry came from).
    document : dict, optional
        The metadata (the content of ``shot.json``) instead of the file.
    frames : mapping of table name to DataFrame, optional
        The tables (file columns and units, as in the table files) instead of
        the files ``tables`` names; the truth files are then not read.
        Everything else is validated as for files.

    Raises
    ------
    InputError
        With the file, column (or metadata field) and row of the first problem.
    """
    root = Path(directory)
    meta_path = root / METADATA_FILE
    if document is None:
        if not root.is_dir():
            raise InputError("shot directory not found", path=root)
        doc = load_json(
            meta_path, what="metadata", missing="missing metadata file (every shot needs shot.json)"
        )
        if not isinstance(doc, dict):
            raise InputError("expected a JSON object", path=meta_path)
    else:
        doc = document
    if _require(doc, "format", str, meta_path) != FORMAT_NAME:
        raise InputError(f"not a {FORMAT_NAME} file", path=meta_path, field="format")
    version = _require(doc, "format_version", int, meta_path)
    if version > FORMAT_VERSION:
        raise InputError(
            f"format version {version} is newer than this cevkf reads ({FORMAT_VERSION})",
            path=meta_path,
            field="format_version",
        )
    validate_document(doc, meta_path)
    layout, calibration = _layout(doc, meta_path)
    _check_metadata_numbers(doc, meta_path)
    tables = _require(doc, "tables", dict, meta_path)
    chan_docs = _require(doc, "channels", list, meta_path)
    loaded: dict[str, tuple[pd.DataFrame, Path]] = {}
    notes: list[str] = []

    def table(name: str, where: str) -> tuple[pd.DataFrame, Path]:
        if name not in tables:
            raise InputError(
                f"table {name!r} is not listed in 'tables'", path=meta_path, field=where
            )
        if name not in loaded:
            fname = tables[name]
            if not isinstance(fname, str) or Path(fname).suffix[1:] not in _FORMATS:
                raise InputError(
                    "table file must be a .csv or .parquet name",
                    path=meta_path,
                    field=f"tables.{name}",
                )
            p = _inside(root, fname, meta_path, f"tables.{name}")
            if frames is None:
                loaded[name] = (_read_table(p, f"table {name!r}", notes), p)
            elif name in frames:
                loaded[name] = (frames[name], p)
            else:
                raise InputError(f"table {name!r} was not received", path=p)
        return loaded[name]

    channels: dict[str, Channel] = {}
    window = _time_window(doc)
    tpaths: dict[str, Path] = {}
    time_columns: dict[str, str] = {}
    for i, c in enumerate(chan_docs):
        where = f"channels[{i}]."
        if not isinstance(c, dict):
            raise InputError("expected an object", path=meta_path, field=f"channels[{i}]")
        name = _require(c, "name", str, meta_path, where)
        kind = _require(c, "kind", str, meta_path, where)
        if kind not in CHANNEL_KINDS:
            raise InputError(
                f"unknown channel kind {kind!r} (known: {', '.join(CHANNEL_KINDS)})",
                path=meta_path,
                field=f"{where}kind",
            )
        if name in channels:
            raise InputError(f"duplicate channel {name!r}", path=meta_path, field=f"{where}name")
        _, file_unit, factor, suffix = CHANNEL_KINDS[kind]
        unit = _require(c, "unit", str, meta_path, where)
        if unit != file_unit:
            raise InputError(
                f"wrong unit {unit!r} for a {kind} channel (expected {file_unit!r})",
                path=meta_path,
                field=f"{where}unit",
            )
        tcol = _require(c, "time_column", str, meta_path, where)
        vcol = _require(c, "value_column", str, meta_path, where)
        if not tcol.endswith("_s"):
            raise InputError(
                "time column name must end in '_s'", path=meta_path, field=f"{where}time_column"
            )
        if not vcol.endswith(suffix):
            raise InputError(
                f"value column {vcol!r} of a {kind} channel must end in {suffix!r}",
                path=meta_path,
                field=f"{where}value_column",
            )
        tap = c.get("tap")
        if kind == "pressure":
            tap = name if tap is None else tap
            if tap not in layout.tap_ids:
                raise InputError(
                    f"unknown tap {tap!r} (layout has {', '.join(layout.tap_ids)})",
                    path=meta_path,
                    field=f"{where}tap",
                )
        tname = _require(c, "table", str, meta_path, where)
        df, tpath = table(tname, f"{where}table")
        t = _numeric_column(df, tcol, tpath)
        v = _numeric_column(df, vcol, tpath)
        _check_time(t, tcol, tpath)
        _check_time_range(t, tcol, tpath, window)
        tpaths[tname] = tpath
        time_columns[name] = tcol
        lo = c.get("range_lo")
        hi = c.get("range_hi")
        for key, val in (("range_lo", lo), ("range_hi", hi)):
            if val is not None and not is_number(val):
                raise InputError(
                    f"expected a number or null, got {val!r}", path=meta_path, field=where + key
                )
        if lo is not None and hi is not None and not lo < hi:
            raise InputError(
                f"range_lo {lo} is not below range_hi {hi}",
                path=meta_path,
                field=where + "range_hi",
            )
        res = c.get("resolution")
        if res is not None and not (is_number(res) and res > 0):
            raise InputError(
                f"expected a positive number, got {res!r}",
                path=meta_path,
                field=where + "resolution",
            )
        channels[name] = Channel(
            name,
            kind,
            t,
            v * factor,
            axis=c.get("axis"),
            tap=tap,
            range_lo=-np.inf if lo is None else float(lo) * factor,
            range_hi=np.inf if hi is None else float(hi) * factor,
            table=tname,
            resolution=float("nan") if res is None else float(res) * factor,
        )
    _check_consistency(doc, channels, layout, meta_path)
    _check_rows_agree(channels, tpaths, time_columns)
    radar = _read_radar(doc, root, tables, meta_path, notes, frames, window)
    truth, truth_taps = (
        _read_truth(doc, root, layout, meta_path, notes, window) if frames is None else (None, None)
    )
    meta = ShotMetadata(
        shot_id=str(doc.get("shot_id", root.name)),
        source=str(doc.get("source", "recorded")),
        layout=layout,
        calibration=calibration,
        vehicle=dict(doc.get("vehicle", {})),
        launch=dict(doc.get("launch", {})),
        atmosphere=dict(doc.get("atmosphere", {})),
        telemetry=dict(doc.get("telemetry", {})),
        magnetic_field=dict(doc.get("magnetic_field", {})),
        simulation=dict(doc.get("simulation", {})),
        notes=str(doc.get("notes", "")),
    )
    return Shot(meta, channels, radar, truth, truth_taps, tuple(notes))


def _check_consistency(
    doc: dict[str, Any], channels: dict[str, Channel], layout: TapLayout, path: Path
) -> None:
    if not any(c.kind == "pressure" for c in channels.values()):
        raise InputError("no pressure channel listed", path=path, field="channels")
    taps_seen = [str(c.tap) for c in channels.values() if c.kind == "pressure"]
    dup = {t for t in taps_seen if taps_seen.count(t) > 1}
    if dup:
        raise InputError(
            f"tap {sorted(dup)[0]!r} has more than one channel", path=path, field="channels"
        )
    for kind in ("accel", "gyro", "mag"):
        seen: dict[str, str] = {}
        for ch in channels.values():
            if ch.kind != kind:
                continue
            if ch.axis in seen:
                raise InputError(
                    f"{kind} channels {seen[ch.axis]!r} and {ch.name!r} both measure axis "
                    f"{ch.axis!r}: each axis has one channel",
                    path=path,
                    field="channels",
                )
            seen[str(ch.axis)] = ch.name
    tel = doc.get("telemetry", {})
    rate = tel.get("frame_rate_hz") if isinstance(tel, dict) else None
    if rate is not None:
        if not is_number(rate) or rate <= 0:
            raise InputError(
                "must be a positive number", path=path, field="telemetry.frame_rate_hz"
            )
        for ch in channels.values():
            if ch.table == "telemetry" and ch.t_s.shape[0] > 10:
                # Median spacing is robust to dropouts.
                measured = ch.rate_hz
                if abs(measured / rate - 1.0) > 0.05:
                    raise InputError(
                        f"channel {ch.name!r} is sampled at {measured:.1f} Hz but the metadata "
                        f"says frame_rate_hz = {rate}",
                        path=path,
                        field="telemetry.frame_rate_hz",
                    )


def _read_radar(
    doc: dict[str, Any],
    root: Path,
    tables: dict[str, Any],
    meta_path: Path,
    notes: list[str],
    frames: Mapping[str, pd.DataFrame] | None = None,
    window: tuple[float, float] = (0.0, float("inf")),
) -> RadarTrack | None:
    if "radar" not in doc:
        return None
    rd = _require(doc, "radar", dict, meta_path)
    name = rd.get("table", "radar")
    if name not in tables:
        raise InputError(
            f"radar table {name!r} is not listed in 'tables'", path=meta_path, field="radar.table"
        )
    fname = tables[name]
    if not isinstance(fname, str):
        raise InputError("expected a file name", path=meta_path, field=f"tables.{name}")
    p = _inside(root, fname, meta_path, f"tables.{name}")
    if frames is None:
        df = _read_table(p, "radar", notes)
    elif name in frames:
        df = frames[name]
    else:
        raise InputError("the radar table was not received", path=p)
    cols = {c: _numeric_column(df, c, p) for c in RADAR_COLUMNS}
    _check_time(cols["t_s"], "t_s", p)
    _check_time_range(cols["t_s"], "t_s", p, window)
    for c in RADAR_COLUMNS[1:4]:
        _check_magnitudes(cols[c], c, p, MAX_POSITION_M, "m")
    for c in RADAR_COLUMNS[4:]:
        _check_magnitudes(cols[c], c, p, MAX_SPEED_M_S, "m/s")
    pos = np.column_stack([cols["x_m"], cols["y_m"], cols["z_m"]])
    vel = np.column_stack([cols["vx_m_s"], cols["vy_m_s"], cols["vz_m_s"]])
    sig = {}
    for key in ("position_sigma_m", "velocity_sigma_m_s"):
        v = rd.get(key)
        if v is not None and not (is_number(v) and v > 0):
            raise InputError(
                f"expected a positive number or null, got {v!r}",
                path=meta_path,
                field=f"radar.{key}",
            )
        sig[key] = np.nan if v is None else float(v)
    return RadarTrack(cols["t_s"], pos, vel, sig["position_sigma_m"], sig["velocity_sigma_m_s"])


def _read_truth(
    doc: dict[str, Any],
    root: Path,
    layout: TapLayout,
    meta_path: Path,
    notes: list[str],
    window: tuple[float, float] = (0.0, float("inf")),
) -> tuple[Truth | None, TapTruth | None]:
    if "truth" not in doc:
        return None, None
    td = _require(doc, "truth", dict, meta_path)
    p = _inside(root, str(td.get("file", "truth.csv")), meta_path, "truth.file")
    df = _read_table(p, "truth", notes)
    for c in df.columns:
        _numeric_column(df, str(c), p)
    for c in TRUTH_REQUIRED:
        _numeric_column(df, c, p)
    _check_time(df["t_s"].to_numpy(dtype=float), "t_s", p)
    _check_time_range(df["t_s"].to_numpy(dtype=float), "t_s", p, window)
    truth = Truth(df.astype(float))
    taps: TapTruth | None = None
    if "taps_file" in td:
        tp = _inside(root, str(td["taps_file"]), meta_path, "truth.taps_file")
        tdf = _read_table(tp, "truth taps", notes)
        if "tap" not in tdf.columns:
            raise InputError("missing column", path=tp, column="tap")
        ids = [str(x) for x in tdf["tap"]]
        for i, t in enumerate(ids):
            if t not in layout.tap_ids:
                raise InputError(f"unknown tap {t!r}", path=tp, column="tap", row=i + 1)
        if sorted(ids) != sorted(layout.tap_ids):
            missing = sorted(set(layout.tap_ids) - set(ids))
            raise InputError(f"taps {missing} of the layout are missing", path=tp, column="tap")
        scale = _numeric_column(tdf, "scale", tp)
        bias = _numeric_column(tdf, "bias_pa", tp)
        bad = np.flatnonzero(~((scale > 0) & (scale <= MAX_SCALE)))
        if bad.size:
            i = int(bad[0])
            raise InputError(
                f"scale {plain(scale[i])!r} is not a transducer's (0 < scale <= {MAX_SCALE:g})",
                path=tp,
                column="scale",
                row=i + 1,
            )
        _check_magnitudes(bias, "bias_pa", tp, MAX_PRESSURE_PA, "Pa")
        taps = TapTruth(tuple(ids), scale, bias)
    return truth, taps


__all__ = ["METADATA_FILE", "RADAR_COLUMNS", "read_shot", "write_shot"]
