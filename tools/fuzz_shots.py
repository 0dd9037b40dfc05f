#!/usr/bin/env python3
"""Fuzz campaign: mutated copies of a shot through ``cevkf show`` and ``cevkf batch``.

Usage
-----
::

    python tools/fuzz_shots.py [--cases N] [--seed S] [--workers W]
                               [--bases sample[,csv,parquet,DIR...]]
                               [--kinds all|KIND,...] [--commands show,batch]
                               [--timeout SECONDS] [--cevkf-src PATH]
                               [--json FILE] [--work DIR] [--only KIND#I,...]
                               [--no-trace] [--no-control]

From one or more small, valid shots (the *bases*: ``sample`` is the bundled
``data/sample_shot``; ``csv`` and ``parquet`` are 0.05-s shots made by
``cevkf simulate --duration 0.05 [--format parquet]`` with the cevkf under test;
any other entry is a shot directory) the campaign makes ``--cases`` mutated
copies per *kind* of damage and runs every command of ``--commands`` on each::

    python -m cevkf show CASE --no-figure -q
    python -m cevkf batch CASE -o OUT -q

under a wall-clock ``--timeout`` (a timeout is a hang), in ``--workers``
processes, with ``--cevkf-src`` (a checkout's ``src`` folder, e.g.
``/tmp/base/src``) first on the commands' ``PYTHONPATH`` so that another
checkout can be fuzzed with the same cases.

Kinds (:data:`KINDS`)
    ``bitflip`` random single-bit flips in ``shot.json`` and the tables;
    ``truncate`` a file cut at a random byte offset; ``header`` a column
    renamed, dropped, duplicated, swapped, or 200000 extra columns;
    ``json_type`` wrong JSON types, a list where a scalar goes, an object
    replaced; ``json_value`` NaN, Infinity, +-1e308, 0, -1, 400-digit integers
    in numeric fields; ``json_nesting`` values nested up to a million deep;
    ``json_enum`` unknown kinds, units and axes (gyro axis ``"w"``, the same
    axis twice), ``format_version`` 0 or -7, duplicate names and taps;
    ``json_path`` table and truth paths that leave the shot directory
    (``../../x`` with a file there, ``/etc/passwd``, a symlink) or are odd;
    ``encoding`` non-UTF-8 bytes, UTF-16/32, byte-order marks, lone
    surrogates, CR line ends; ``dtype`` a Parquet column as bool, decimal,
    string, timestamp, null, list, dictionary...; ``zero_rows`` tables with a
    header and no rows (or one row); ``magnitude`` 1e308 samples, a first time
    of -5 s, times scaled by 1e6, absurd but finite metadata.

Every mutation is drawn from ``random.Random("SEED/KIND/INDEX")`` and applied to
a fresh copy of base ``INDEX mod len(bases)``: a case is a function of the seed,
its kind and index and the base, whatever the number of workers (``--only
json_value#3`` replays one). A mutation *known invalid by construction* (a NaN
noise sigma, non-finite or wrongly typed metadata, a path out of the shot
directory, an axis used twice, a column the metadata names gone, ...) must be
refused; the others (a bit flip in a digit, a cut at a line end, absurd but
finite values) may be accepted or refused.

Classes of a command's outcome (:func:`classify`)
    ``bug:hang`` no exit within the timeout; ``bug:internal`` exit 1 (an
    internal error); ``bug:leftovers`` an output directory, staging
    (``.*.tmp``) or figure left behind by a refused run, or the shot directory
    changed; ``bug:accepted-bad-input`` exit 0 or 4 on a known-invalid
    mutation; ``bug:exit-N`` any other unexpected exit (a signal, usage);
    ``refused`` exit 3; ``accepted`` exit 0 or 4 on the other mutations.

The closing tables give, per kind, the cases' exit codes per command and their
classes; then every bug case with its description, command and last stderr line
and, for exit 1, the innermost frames of the traceback (the command rerun with
``CEVKF_DEBUG=1``; ``--no-trace`` skips it); then the bugs grouped by cause.
Bug cases stay in ``--work`` (default: a temporary directory, removed unless a
bug was found); ``--json FILE`` writes every case. Exit status: 0 without a bug
case, 1 with one, 2 for a usage error.

Examples
--------
The original code and the working tree, on the same cases::

    nice -n 10 python tools/fuzz_shots.py --cevkf-src /tmp/base/src --cases 10 \
        --bases sample,csv,parquet --workers 2 --json /tmp/fuzz-base.json
    nice -n 10 python tools/fuzz_shots.py --cevkf-src src --cases 10 \
        --bases sample,csv,parquet --workers 2 --json /tmp/fuzz-main.json
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

REPO = Path(__file__).resolve().parents[1]
SAMPLE_SHOT = REPO / "data" / "sample_shot"
KINDS = (
    "bitflip",
    "truncate",
    "header",
    "json_type",
    "json_value",
    "json_nesting",
    "json_enum",
    "json_path",
    "encoding",
    "dtype",
    "zero_rows",
    "magnitude",
)
COMMANDS = ("show", "batch")
DEFAULT_TIMEOUT_S = 60.0
METADATA = "shot.json"
RADAR_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s")
TRUTH_REQUIRED = ("t_s", "mach", "alpha_deg", "beta_deg")
TRUTH_TAPS_COLUMNS = ("tap", "scale", "bias_pa")
CHANNEL_KINDS = ("pressure", "blind_pressure", "accel", "gyro", "mag")
AXIS_KINDS = ("accel", "gyro", "mag")
HUGE_INT = int("9" * 400)
EXTRA_COLUMNS = 200_000
# Classes, worst first (a case's class is its worst command's).
CLASSES = (
    "bug:hang",
    "bug:internal",
    "bug:leftovers",
    "bug:accepted-bad-input",
    "bug:exit",
    "refused",
    "accepted",
    "skipped",
)


class NotApplicableError(Exception):
    """The drawn operation does not apply to this shot (e.g. no axis channel): draw another."""


@dataclasses.dataclass(frozen=True)
class Mutation:
    """What was done to a shot.

    Attributes
    ----------
    description : str
        Short text naming the file or field and the change.
    invalid : bool
        Known invalid by construction: every reader must refuse it (exit 3).
        ``False`` means it may be accepted (harmless, or not decidable here).
    op : str
        ``KIND:OPERATION``, the operation drawn (for grouping the results).
    """

    description: str
    invalid: bool = False
    op: str = ""


# --- the shot being mutated --------------------------------------------------------------------


class ShotFiles:
    """A shot directory being mutated: its metadata document and the files it names.

    The directory should lie at least two levels below a directory the
    mutations may write into (``CASE/d/shot``): path escapes put their target
    file at ``../../NAME``.
    """

    def __init__(self, directory: str | Path) -> None:
        self.dir = Path(directory)
        self.meta = self.dir / METADATA
        self.doc: dict[str, Any] = json.loads(self.meta.read_text(encoding="utf-8"))
        self.op = ""  # the operation drawn, set by the mutations

    def save(self) -> None:
        """Write the document back as ``shot.json`` (NaN and Infinity as Python writes them)."""
        self.meta.write_text(json.dumps(self.doc, indent=2) + "\n", encoding="utf-8")

    @property
    def outside(self) -> Path:
        """The directory ``../..`` of the shot, where escapes put their file."""
        return self.dir.parent.parent

    def tables(self) -> dict[str, Path]:
        """Table name -> existing file, from ``tables``."""
        t = self.doc.get("tables", {})
        if not isinstance(t, dict):
            return {}
        return {
            k: self.dir / v for k, v in t.items() if isinstance(v, str) and (self.dir / v).is_file()
        }

    def truth_files(self) -> dict[str, Path]:
        """``truth.file`` / ``truth.taps_file`` -> existing file."""
        td = self.doc.get("truth")
        out: dict[str, Path] = {}
        if isinstance(td, dict):
            for key, default in (("file", "truth.csv"), ("taps_file", None)):
                name = td.get(key, default)
                if isinstance(name, str) and (self.dir / name).is_file():
                    out[f"truth.{key}"] = self.dir / name
        return out

    def files(self) -> list[Path]:
        """``shot.json`` and every table and truth file, without repetition."""
        seen: dict[Path, None] = {self.meta: None}
        for p in [*self.tables().values(), *self.truth_files().values()]:
            seen.setdefault(p, None)
        return list(seen)

    def channels(self, kinds: Sequence[str] | None = None) -> list[tuple[int, dict[str, Any]]]:
        """(index, entry) of the channel entries, of the given kinds."""
        out = []
        for i, c in enumerate(self.doc.get("channels", [])):
            if isinstance(c, dict) and (kinds is None or c.get("kind") in kinds):
                out.append((i, c))
        return out

    def used_columns(self, label: str) -> list[str]:
        """Columns the metadata needs in a table (``label``: a table name or ``truth.file``)."""
        if label == "truth.file":
            return list(TRUTH_REQUIRED)
        if label == "truth.taps_file":
            return list(TRUTH_TAPS_COLUMNS)
        cols: list[str] = []
        for _, c in self.channels():
            if c.get("table") == label:
                cols += [str(c.get("time_column")), str(c.get("value_column"))]
        radar = self.doc.get("radar")
        if isinstance(radar, dict) and radar.get("table", "radar") == label:
            cols += list(RADAR_COLUMNS)
        return cols

    def time_columns(self, label: str) -> list[str]:
        """The time columns of a table (the channels' and the radar's or truth's ``t_s``)."""
        if label in ("truth.file", "truth.taps_file"):
            return ["t_s"] if label == "truth.file" else []
        cols = [str(c.get("time_column")) for _, c in self.channels() if c.get("table") == label]
        radar = self.doc.get("radar")
        if isinstance(radar, dict) and radar.get("table", "radar") == label:
            cols.append("t_s")
        return cols

    def targets(self, *, data_only: bool = False) -> list[tuple[str, Path]]:
        """(label, file) of every table (and truth file unless ``data_only``)."""
        out = list(self.tables().items())
        if not data_only:
            out += list(self.truth_files().items())
        return out

    def set_table_file(self, label: str, name: str) -> None:
        """Point a table (or ``truth.file``) at a new file name."""
        if label.startswith("truth."):
            self.doc["truth"][label.split(".", 1)[1]] = name
        else:
            self.doc["tables"][label] = name
        self.save()


def read_frame(path: Path) -> pd.DataFrame:
    """A table file as a DataFrame (CSV or Parquet by suffix)."""
    if path.suffix == ".parquet":
        return pd.read_parquet(path)
    return pd.read_csv(path)


def write_frame(df: pd.DataFrame, path: Path) -> None:
    """Write a DataFrame back in the format of ``path``."""
    if path.suffix == ".parquet":
        df.to_parquet(path, index=False)
    else:
        df.to_csv(path, index=False, float_format="%.17g")


def read_arrow(path: Path) -> pa.Table:
    """A table file as an Arrow table (CSV read by pyarrow: float columns stay float64)."""
    if path.suffix == ".parquet":
        return pq.read_table(path)
    return pa.Table.from_pandas(pd.read_csv(path), preserve_index=False)


def _csv_lines(path: Path) -> list[bytes]:
    data = path.read_bytes()
    lines = data.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    return lines


def _write_lines(path: Path, lines: list[bytes]) -> None:
    path.write_bytes(b"\n".join(lines) + b"\n")


def _choose(rng: random.Random, items: Sequence[Any]) -> Any:
    if not items:
        raise NotApplicableError("nothing to choose from")
    return items[rng.randrange(len(items))]


def _show(value: Any) -> str:
    """A short text of a JSON value for descriptions."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**30:
        return f"<{len(str(abs(value)))}-digit int>"
    if isinstance(value, float) and not math.isfinite(value):
        return {"nan": "NaN", "inf": "Infinity", "-inf": "-Infinity"}[repr(value)]
    text = json.dumps(value) if not isinstance(value, float) else repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


# --- the metadata's fields and what is valid in them ---------------------------------------------

POS, NONNEG, ANY = ("pos",), ("nonneg",), ("any",)


def _rng(lo: float, hi: float) -> tuple[str, float, float]:
    return ("range", lo, hi)


def _int(lo: int, hi: int | None = None) -> tuple[str, int, int | None]:
    return ("int", lo, hi)


# Numeric fields (pattern -> constraint). Patterns: list indices as [], table names and word
# slots as *. A value outside its constraint is invalid by construction.
NUMERIC_FIELDS: dict[str, tuple[Any, ...]] = {
    "format_version": _int(1, 1),
    "vehicle.mass_kg": POS,
    "vehicle.diameter_m": POS,
    "vehicle.ix_kg_m2": POS,
    "vehicle.it_kg_m2": POS,
    "vehicle.cg_offset_z_m": ANY,
    "vehicle.imu_position_m[]": ANY,
    "launch.mach": NONNEG,
    "launch.elevation_deg": _rng(-90.0, 90.0),
    "launch.azimuth_deg": ANY,
    "launch.altitude_m": ANY,
    "launch.alpha_t_deg": NONNEG,
    "launch.wind_clock_deg": ANY,
    "launch.roll_rate_deg_s": ANY,
    "launch.pitch_rate_deg_s": ANY,
    "launch.yaw_rate_deg_s": ANY,
    "launch.wind_m_s[]": ANY,
    "launch.tip_off_angle_deg": ANY,
    "launch.tip_off_angle_sigma_deg": NONNEG,
    "launch.tip_off_rate_deg_s": ANY,
    "launch.tip_off_rate_sigma_deg_s": NONNEG,
    "launch.roll_rate_sigma_deg_s": NONNEG,
    "atmosphere.delta_t_k": _rng(-100.0, 100.0),
    "magnetic_field.field_ut": POS,
    "magnetic_field.inclination_deg": _rng(-90.0, 90.0),
    "magnetic_field.declination_deg": ANY,
    "magnetic_field.field_range_frame_ut[]": ANY,
    "telemetry.frame_rate_hz": POS,
    "telemetry.supercom_factor": _int(1),
    "telemetry.record_start_s": ANY,
    "telemetry.duration_s": POS,
    "telemetry.dropout_rate_per_s": NONNEG,
    "telemetry.dropout_mean_frames": NONNEG,
    "telemetry.bit_error_probability": _rng(0.0, 1.0),
    "telemetry.n_words": _int(1),
    "telemetry.word_slots.*[]": _int(0),
    "telemetry.frames_lost": _int(0),
    "layout.taps[].cone_deg": _rng(0.0, 24.6),  # the spherical forebody (layouts.MAX_CONE_DEG)
    "layout.taps[].clock_deg": ANY,
    "layout.taps[].full_scale_pa": POS,
    "layout.taps[].noise_sigma_pa": POS,
    "layout.taps[].scale_prior": POS,
    "layout.taps[].scale_sigma": POS,
    "layout.taps[].bias_prior_pa": ANY,
    "layout.taps[].bias_sigma_pa": POS,
    "layout.taps[].static_error_pa": NONNEG,
    "channels[].range_lo": ANY,
    "channels[].range_hi": ANY,
    "channels[].resolution": POS,
    "radar.position_sigma_m": POS,
    "radar.velocity_sigma_m_s": POS,
}
NULLABLE = {
    "channels[].range_lo",
    "channels[].range_hi",
    "channels[].resolution",
    "channels[].tap",
    "radar.position_sigma_m",
    "radar.velocity_sigma_m_s",
}
# String fields with a meaning (a wrong type or an empty string is invalid).
STRING_FIELDS = {
    "format",
    "channels[].name",
    "channels[].kind",
    "channels[].table",
    "channels[].time_column",
    "channels[].value_column",
    "channels[].unit",
    "channels[].tap",
    "channels[].axis",
    "layout.taps[].tap",
    "tables.*",
    "radar.table",
    "truth.file",
    "truth.taps_file",
}
# Free text: any value may be accepted.
FREE_TEXT = {
    "shot_id",
    "source",
    "notes",
    "vehicle.name",
    "layout.name",
    "atmosphere.model",
    "atmosphere.sounding",
    "telemetry.supercom_channel",
}
OBJECT_FIELDS = {
    "",
    "vehicle",
    "launch",
    "atmosphere",
    "magnetic_field",
    "telemetry",
    "telemetry.word_slots",
    "layout",
    "layout.taps[]",
    "tables",
    "channels[]",
    "radar",
    "truth",
}
# List fields -> exact length (3) or the minimum (1 for taps and channels, 0 for word slots).
LIST_FIELDS = {
    "layout.taps": ("min", 1),
    "channels": ("min", 1),
    "vehicle.imu_position_m": ("len", 3),
    "launch.wind_m_s": ("len", 3),
    "magnetic_field.field_range_frame_ut": ("len", 3),
    "telemetry.word_slots.*": ("min", 0),
}


def walk(obj: Any, path: tuple[Any, ...] = ()) -> Iterator[tuple[tuple[Any, ...], Any]]:
    """Every node of a JSON document as (path, value), the root first."""
    yield path, obj
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from walk(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from walk(v, (*path, i))


def get_at(doc: Any, path: tuple[Any, ...]) -> Any:
    """The value at ``path``."""
    for p in path:
        doc = doc[p]
    return doc


def set_at(doc: Any, path: tuple[Any, ...], value: Any) -> None:
    """Set the value at ``path`` (not the root)."""
    get_at(doc, path[:-1])[path[-1]] = value


def field_name(path: tuple[Any, ...]) -> str:
    """``('layout', 'taps', 3, 'cone_deg')`` -> ``layout.taps[3].cone_deg``."""
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def field_pattern(path: tuple[Any, ...]) -> str:
    """The key of a path in the field tables: indices as ``[]``, table names as ``*``."""
    out = ""
    for i, p in enumerate(path):
        if isinstance(p, int):
            out += "[]"
        elif (i == 1 and path[0] == "tables") or (
            i == 2 and path[:2] == ("telemetry", "word_slots")
        ):
            out += ".*"
        else:
            out += f".{p}" if out else str(p)
    return out


def field_class(path: tuple[Any, ...]) -> str:
    """``numeric``, ``string``, ``free``, ``object``, ``list`` or ``other`` (not described)."""
    pat = field_pattern(path)
    if pat in NUMERIC_FIELDS:
        return "numeric"
    if pat in STRING_FIELDS:
        return "string"
    if pat in FREE_TEXT:
        return "free"
    if pat in OBJECT_FIELDS:
        return "object"
    if pat in LIST_FIELDS:
        return "list"
    return "other"


def is_number(value: Any) -> bool:
    """A JSON number (int or float, not bool)."""
    return isinstance(value, int | float) and not isinstance(value, bool)


def finite_number(value: Any) -> bool:
    """A JSON number that is a finite float (a 400-digit integer is not)."""
    if not is_number(value):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


def numeric_invalid(path: tuple[Any, ...], value: Any, doc: dict[str, Any], original: Any) -> bool:
    """Whether ``value`` at numeric field ``path`` is invalid by construction.

    ``doc`` is the document after the change (for relations such as
    ``range_lo < range_hi``); ``original`` the value before it.
    """
    pat = field_pattern(path)
    if value is None:
        return pat not in NULLABLE
    if not finite_number(value):
        return True
    kind, *bounds = NUMERIC_FIELDS.get(pat, ANY)
    v = float(value)
    if kind == "pos" and not v > 0:
        return True
    if kind == "nonneg" and not v >= 0:
        return True
    if kind == "range" and not bounds[0] <= v <= bounds[1]:
        return True
    if kind == "int":
        if not isinstance(value, int) or value < bounds[0]:
            return True
        if bounds[1] is not None and value > bounds[1]:
            return True
    if pat in ("channels[].range_lo", "channels[].range_hi"):
        ch = get_at(doc, path[:-1])
        lo, hi = ch.get("range_lo"), ch.get("range_hi")
        if finite_number(lo) and finite_number(hi) and not float(lo) < float(hi):
            return True
    # The metadata's frame rate is checked against the telemetry's timestamps (5 %).
    return (
        pat == "telemetry.frame_rate_hz"
        and finite_number(original)
        and abs(v / float(original) - 1.0) > 0.05
    )


def _fields(shot: ShotFiles, classes: Sequence[str]) -> list[tuple[Any, ...]]:
    """Paths of the document's fields of the given classes (the simulation section excluded)."""
    return [
        p
        for p, _ in walk(shot.doc)
        if (not p or p[0] != "simulation") and field_class(p) in classes
    ]


def choose_field(rng: random.Random, paths: Sequence[tuple[Any, ...]]) -> tuple[Any, ...]:
    """A field drawn by pattern first (each of the 24 word slots is not 24 times a tap's field)."""
    groups: dict[str, list[tuple[Any, ...]]] = defaultdict(list)
    for p in paths:
        groups[field_pattern(p)].append(p)
    return tuple(_choose(rng, groups[_choose(rng, list(groups))]))


# --- mutations --------------------------------------------------------------------------------

Op = Callable[[random.Random, ShotFiles], Mutation]


def flip_bits(path: Path, flips: Sequence[tuple[int, int]]) -> list[tuple[int, int, int]]:
    """Flip bit ``b`` of byte ``i`` for each ``(i, b)``; return (offset, old, new) bytes."""
    data = bytearray(path.read_bytes())
    done = []
    for i, b in flips:
        old = data[i]
        data[i] ^= 1 << b
        done.append((i, old, data[i]))
    path.write_bytes(bytes(data))
    return done


def _utf8(data: bytes) -> bool:
    try:
        data.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


def _file_tag(path: Path) -> str:
    return "shot.json" if path.name == METADATA else path.suffix[1:]


def _value_tag(value: Any) -> str:
    if isinstance(value, int) and abs(value) > 2**64:
        return "huge-int"
    return _show(value)


def op_bitflip(rng: random.Random, shot: ShotFiles) -> Mutation:
    path = _choose(rng, shot.files())
    shot.op = _file_tag(path)
    size = path.stat().st_size
    n = _choose(rng, (1, 1, 1, 2, 3))
    flips = [(rng.randrange(size), rng.randrange(8)) for _ in range(n)]
    done = flip_bits(path, flips)
    text = ", ".join(f"byte {i} 0x{a:02x}->0x{b:02x}" for i, a, b in done)
    # A text file that is no longer UTF-8 is not a shot.json nor a CSV table.
    invalid = path.suffix != ".parquet" and not _utf8(path.read_bytes())
    return Mutation(f"{path.name}: bit flip {text}", invalid)


def truncate_file(path: Path, size: int) -> None:
    """Cut ``path`` to ``size`` bytes."""
    with path.open("r+b") as fh:
        fh.truncate(size)


def op_truncate(rng: random.Random, shot: ShotFiles) -> Mutation:
    path = _choose(rng, shot.files())
    shot.op = _file_tag(path)
    data = path.read_bytes()
    cut = rng.randrange(len(data))
    if rng.random() < 0.15:  # at a line end: a legal (warned) short table
        ends = [i + 1 for i in range(len(data)) if data[i] == 10]
        cut = _choose(rng, ends[:-1]) if len(ends) > 1 else cut
    truncate_file(path, cut)
    rest = data[:cut]
    if path == shot.meta:
        try:
            json.loads(rest)
            invalid = False
        except ValueError:
            invalid = True
    elif path.suffix == ".parquet" or cut == 0 or b"\n" not in rest:
        invalid = True  # the footer or the header is gone
    else:
        header_fields = rest.split(b"\n", 1)[0].count(b",") + 1
        last = rest.rsplit(b"\n", 1)[-1]
        # fewer fields than the header: the documented "truncated" error
        invalid = last != b"" and last.count(b",") + 1 < header_fields
    return Mutation(f"{path.name}: cut at byte {cut} of {len(data)}", invalid)


def _csv_header(path: Path) -> list[str]:
    return _csv_lines(path)[0].decode().split(",")


def rename_column(path: Path, column: str, new: str) -> None:
    """Rename a column of a CSV or Parquet table."""
    if path.suffix == ".parquet":
        t = pq.read_table(path)
        pq.write_table(t.rename_columns([new if c == column else c for c in t.column_names]), path)
        return
    lines = _csv_lines(path)
    names = lines[0].decode().split(",")
    if column not in names:
        raise NotApplicableError(f"no column {column}")
    lines[0] = ",".join(new if c == column else c for c in names).encode()
    _write_lines(path, lines)


def drop_column(path: Path, column: str) -> None:
    """Remove a column of a CSV or Parquet table."""
    if path.suffix == ".parquet":
        t = pq.read_table(path)
        pq.write_table(t.drop_columns([column]), path)
        return
    lines = _csv_lines(path)
    j = lines[0].decode().split(",").index(column)
    out = []
    for line in lines:
        f = line.split(b",")
        out.append(b",".join(f[:j] + f[j + 1 :]))
    _write_lines(path, out)


def duplicate_column(path: Path, column: str, source: str) -> None:
    """Append a column named ``column`` holding the values of column ``source``."""
    if path.suffix == ".parquet":
        t = pq.read_table(path)
        pq.write_table(t.append_column(column, t.column(source)), path)
        return
    lines = _csv_lines(path)
    j = lines[0].decode().split(",").index(source)
    out = [lines[0] + b"," + column.encode()]
    out += [line + b"," + line.split(b",")[j] for line in lines[1:]]
    _write_lines(path, out)


def add_columns(path: Path, n: int, value: bytes = b"0") -> None:
    """Append ``n`` columns ``fz0..`` holding ``value`` to a CSV table."""
    lines = _csv_lines(path)
    names = b"," + b",".join(f"fz{i}".encode() for i in range(n))
    cells = b"," + b",".join([value] * n)
    _write_lines(path, [lines[0] + names] + [line + cells for line in lines[1:]])


def op_header(rng: random.Random, shot: ShotFiles) -> Mutation:
    op = _choose(rng, ("rename", "rename", "drop", "duplicate", "swap", "blank", "extra", "many"))
    shot.op = op
    if op == "many":
        small = [
            (label, p)
            for label, p in shot.targets()
            if p.suffix == ".csv" and len(_csv_lines(p)) <= 60
        ]
        label, path = _choose(rng, small)
        add_columns(path, EXTRA_COLUMNS)
        return Mutation(f"{path.name}: {EXTRA_COLUMNS} extra columns", False)
    label, path = _choose(rng, shot.targets())
    names = pq.read_schema(path).names if path.suffix == ".parquet" else _csv_header(path)
    used = [c for c in shot.used_columns(label) if c in names]
    col = _choose(rng, used)
    if op == "rename":
        new = _choose(rng, (col + "_x", col.upper(), col[:-1], "t_" + col, col + "."))
        if new in names:
            raise NotApplicableError("name taken")
        rename_column(path, col, new)
        return Mutation(f"{path.name}: column {col!r} renamed {new!r}", True)
    if op == "blank":
        new = _choose(rng, ("", " " + col, col + " "))
        rename_column(path, col, new)
        # a blank name is an unnamed column; spaces around a name a lenient reader may strip
        return Mutation(f"{path.name}: column {col!r} renamed {new!r}", new == "")
    if op == "drop":
        drop_column(path, col)
        return Mutation(f"{path.name}: column {col!r} dropped", True)
    if op == "duplicate":
        others = [c for c in names if c != col]
        src = _choose(rng, others)
        duplicate_column(path, col, src)
        return Mutation(
            f"{path.name}: second column {col!r} (holding {src!r}'s values): ambiguous", True
        )
    if op == "swap":
        other = _choose(rng, [c for c in used if c != col])
        rename_column(path, col, "\x00tmp")
        rename_column(path, other, col)
        rename_column(path, "\x00tmp", other)
        return Mutation(f"{path.name}: columns {col!r} and {other!r} swapped", False)
    # extra: one unused column
    if path.suffix == ".parquet":
        t = pq.read_table(path)
        pq.write_table(t.append_column("fz_unused", pa.array(np.zeros(t.num_rows))), path)
    else:
        add_columns(path, 1)
    return Mutation(f"{path.name}: an extra unused column", False)


def set_field(shot: ShotFiles, path: tuple[Any, ...], value: Any) -> None:
    """Set a metadata field and save ``shot.json``."""
    set_at(shot.doc, path, value)
    shot.save()


def op_json_type(rng: random.Random, shot: ShotFiles) -> Mutation:
    cls = _choose(rng, ("numeric", "numeric", "string", "string", "object", "list", "free"))
    shot.op = cls
    path = choose_field(rng, _fields(shot, (cls,)))
    old = get_at(shot.doc, path)
    name = field_name(path) or "(the document)"
    if cls == "numeric":
        new = _choose(rng, ("1.3 kg", "12", True, False, None, [old], {"value": old}, ""))
        invalid = not (new is None and field_pattern(path) in NULLABLE)
    elif cls in ("string", "free"):
        new = _choose(rng, (7, 1.5, True, None, [old], {"name": old}, ""))
        pat = field_pattern(path)
        # a pressure channel without a tap is the tap of its name
        invalid = cls == "string" and not (new is None and pat == "channels[].tap")
    elif cls == "object":
        new = _choose(rng, ([], "x", 1, None, True, [old]))
        invalid = True
        if not path:
            shot.meta.write_text(json.dumps(new) + "\n")
            return Mutation(f"shot.json holds {_show(new)}", True)
    else:
        mode, n = LIST_FIELDS[field_pattern(path)]
        choices: list[tuple[Any, bool]] = [
            ({}, True),
            ("x", True),
            (1, True),
            (None, True),
            ([], mode == "len" or n > 0),
            (["a", *old[1:]], True),
        ]
        if len(old) > 1:
            # one tap or one channel left: channels then name missing taps (a lone channel is legal)
            choices.append((old[:1], mode == "len" or path == ("layout", "taps")))
        if old:
            choices.append(
                ([*old, old[-1]], mode == "len" or path in (("layout", "taps"), ("channels",)))
            )
        new, invalid = _choose(rng, choices)
    set_field(shot, path, new)
    return Mutation(f"{name}: {_show(old)} -> {_show(new)}", invalid)


JSON_VALUES: tuple[Any, ...] = (
    float("nan"),
    float("inf"),
    float("-inf"),
    1e308,
    -1e308,
    0,
    -1,
    HUGE_INT,
    -HUGE_INT,
    5e-324,
    0.5,
    2**63 + 1,
    -0.0,
)


def op_json_value(rng: random.Random, shot: ShotFiles) -> Mutation:
    if rng.random() < 0.1:  # any number, the simulation section included
        paths = [p for p, v in walk(shot.doc) if p and is_number(v)]
    else:
        paths = [p for p in _fields(shot, ("numeric",)) if is_number(get_at(shot.doc, p))]
    path = choose_field(rng, paths)
    old = get_at(shot.doc, path)
    new = _choose(rng, JSON_VALUES)
    shot.op = _value_tag(new)
    set_field(shot, path, new)
    invalid = numeric_invalid(path, new, shot.doc, old)
    return Mutation(f"{field_name(path)}: {_show(old)} -> {_show(new)}", invalid)


DEEP = "__FUZZ_DEEP__"


def nested_text(depth: int, kind: str) -> str:
    """A JSON value nested ``depth`` deep (lists or objects)."""
    if kind == "list":
        return "[" * depth + "0" + "]" * depth
    return '{"a":' * depth + "0" + "}" * depth


def set_nested(shot: ShotFiles, path: tuple[Any, ...], depth: int, kind: str) -> None:
    """Put a value nested ``depth`` deep at ``path`` (written as text: json cannot)."""
    set_at(shot.doc, path, DEEP)
    text = json.dumps(shot.doc, indent=2).replace(f'"{DEEP}"', nested_text(depth, kind), 1)
    shot.meta.write_text(text + "\n", encoding="utf-8")


def op_json_nesting(rng: random.Random, shot: ShotFiles) -> Mutation:
    depth = _choose(rng, (40, 1000, 100_000, 1_000_000))
    kind = _choose(rng, ("list", "object"))
    where = _choose(rng, ("typed", "typed", "extra", "simulation"))
    shot.op = f"{where}-{depth}"
    if where == "typed":
        path = choose_field(rng, _fields(shot, ("numeric", "string")))
        invalid = True
    elif where == "simulation" and "simulation" in shot.doc:
        path = ("simulation", "fuzz")
        invalid = False
    else:
        path = ("fuzz_extra",)
        invalid = False
    set_nested(shot, path, depth, kind)
    return Mutation(f"{field_name(path)}: a {kind} nested {depth} deep", invalid)


def op_json_enum(rng: random.Random, shot: ShotFiles) -> Mutation:
    op = _choose(
        rng,
        [
            "axis",
            "axis_dup",
            "axis_dup",
            "axis_missing",
            "kind",
            "unit",
            "format_version",
            "format",
            "tap",
            "tap_dup",
            "name_dup",
            "table",
            "time_column",
            "source",
            "atmosphere",
        ],
    )
    shot.op = op
    chans = shot.channels()
    if op == "format_version":
        new = _choose(rng, (0, -7, 2, 1_000_000))
        old = shot.doc.get("format_version")
        set_field(shot, ("format_version",), new)
        return Mutation(f"format_version: {old} -> {new}", True)
    if op == "format":
        new = _choose(rng, ("cevkf-shot2", "", "CEVKF-SHOT", "cevkf-shot "))
        set_field(shot, ("format",), new)
        return Mutation(f"format -> {new!r}", True)
    if op == "source":
        set_field(shot, ("source",), "w")
        return Mutation("source -> 'w' (free text)", False)
    if op == "atmosphere":
        if not isinstance(shot.doc.get("atmosphere"), dict):
            raise NotApplicableError("no atmosphere")
        set_field(shot, ("atmosphere", "model"), "w")
        # batch needs the atmosphere and must refuse; show need not read it
        return Mutation("atmosphere.model -> 'w' (refused by the estimators)", False)
    if op in ("axis", "axis_dup", "axis_missing"):
        axis_chans = shot.channels(AXIS_KINDS)
        i, c = _choose(rng, axis_chans)
        if op == "axis":
            new = _choose(rng, ("w", "X", "", "xy", "-x", "x ", "1"))
            set_field(shot, ("channels", i, "axis"), new)
            return Mutation(f"channels[{i}] ({c['name']}, {c['kind']}).axis -> {new!r}", True)
        if op == "axis_missing":
            del shot.doc["channels"][i]["axis"]
            shot.save()
            return Mutation(f"channels[{i}] ({c['name']}, {c['kind']}): no axis", True)
        same = [(j, d) for j, d in axis_chans if d["kind"] == c["kind"] and j != i]
        j, d = _choose(rng, same)
        set_field(shot, ("channels", j, "axis"), c.get("axis"))
        return Mutation(
            f"channels[{j}] ({d['name']}).axis -> {c.get('axis')!r}: the {c['kind']} "
            f"axis {c.get('axis')!r} twice",
            True,
        )
    if op == "kind":
        i, c = _choose(rng, chans)
        new = _choose(rng, ("foo", "Pressure", "pressure ", "gyroscope", ""))
        set_field(shot, ("channels", i, "kind"), new)
        return Mutation(f"channels[{i}] ({c['name']}).kind -> {new!r}", True)
    if op == "unit":
        i, c = _choose(rng, chans)
        new = _choose(rng, ("kPa", "psi", "pa", "rad/s", "", "m/s2", "g"))
        set_field(shot, ("channels", i, "unit"), new)
        return Mutation(f"channels[{i}] ({c['name']}).unit {c.get('unit')!r} -> {new!r}", True)
    if op in ("tap", "tap_dup"):
        pchans = shot.channels(("pressure",))
        i, c = _choose(rng, pchans)
        if op == "tap":
            set_field(shot, ("channels", i, "tap"), "P99")
            return Mutation(f"channels[{i}] ({c['name']}).tap -> 'P99' (not in the layout)", True)
        j, d = _choose(rng, [(j, d) for j, d in pchans if j != i])
        tap = c.get("tap", c.get("name"))
        set_field(shot, ("channels", j, "tap"), tap)
        return Mutation(f"channels[{j}] ({d['name']}).tap -> {tap!r}: tap {tap!r} twice", True)
    if op == "name_dup":
        i, c = _choose(rng, chans)
        j, d = _choose(rng, [(j, d) for j, d in chans if j != i])
        set_field(shot, ("channels", j, "name"), c["name"])
        return Mutation(f"channels[{j}].name {d['name']!r} -> {c['name']!r}: a name twice", True)
    if op == "table":
        i, c = _choose(rng, chans)
        set_field(shot, ("channels", i, "table"), "nosuch")
        return Mutation(f"channels[{i}] ({c['name']}).table -> 'nosuch' (not listed)", True)
    i, c = _choose(rng, chans)
    tcol = str(c.get("time_column"))
    new = tcol[:-2] if tcol.endswith("_s") else tcol + "x"
    set_field(shot, ("channels", i, "time_column"), new)
    return Mutation(f"channels[{i}].time_column {tcol!r} -> {new!r} (no '_s')", True)


def _path_targets(shot: ShotFiles) -> list[tuple[str, Path]]:
    return shot.targets()


def op_json_path(rng: random.Random, shot: ShotFiles) -> Mutation:
    op = _choose(
        rng,
        [
            "dotdot",
            "dotdot",
            "absolute_copy",
            "passwd",
            "symlink",
            "subdir",
            "dot",
            "directory",
            "nul",
            "long",
            "sounding",
        ],
    )
    shot.op = op
    if op == "sounding":
        if not isinstance(shot.doc.get("atmosphere"), dict):
            raise NotApplicableError("no atmosphere")
        new = _choose(rng, ("/etc/passwd", "../../telemetry.csv", "nosuch.csv"))
        shot.doc["atmosphere"]["model"] = "sounding"
        shot.doc["atmosphere"]["sounding"] = new
        shot.save()
        if new.startswith("../../"):
            tables = shot.tables()
            src = tables.get("telemetry", shot.meta)
            shutil.copy(src, shot.outside / "telemetry.csv")
        # an external sounding is legal; its content must be refused by the estimators
        return Mutation(f"atmosphere: a sounding at {new!r}", False)
    label, path = _choose(rng, _path_targets(shot))
    where = label if label.startswith("truth.") else f"tables.{label}"
    name = path.name
    if op == "dotdot":
        new = f"../../{name}"
        shutil.copy(path, shot.outside / name)
        desc, invalid = f"{where} -> {new!r} (a copy of the file there)", True
    elif op == "absolute_copy":
        outside = shot.outside / "elsewhere"
        outside.mkdir(exist_ok=True)
        shutil.copy(path, outside / name)
        new = str((outside / name).resolve())
        desc, invalid = f"{where} -> an absolute path out of the shot (a copy there)", True
    elif op == "passwd":
        new = "/etc/passwd"
        desc, invalid = f"{where} -> '/etc/passwd'", True
    elif op == "symlink":
        shutil.copy(path, shot.outside / name)
        link = shot.dir / f"link_{name}"
        link.symlink_to(Path("..") / ".." / name)
        new = link.name
        desc, invalid = f"{where} -> {new!r}, a symlink to ../../{name}", True
    elif op == "subdir":
        (shot.dir / "sub").mkdir(exist_ok=True)
        shutil.copy(path, shot.dir / "sub" / name)
        new = f"sub/{name}"
        desc, invalid = f"{where} -> {new!r} (inside the shot)", False
    elif op == "dot":
        new = f"./{name}"
        desc, invalid = f"{where} -> {new!r}", False
    elif op == "directory":
        (shot.dir / f"dir{path.suffix}").mkdir(exist_ok=True)
        new = _choose(rng, (".", "", f"dir{path.suffix}", "/"))
        desc, invalid = f"{where} -> {new!r} (a directory)", True
    elif op == "nul":
        new = name[:2] + "\x00" + name[2:]
        desc, invalid = f"{where} -> {new!r} (a NUL byte)", True
    else:
        new = "a" * 5000 + path.suffix
        desc, invalid = f"{where} -> a 5000-character name", True
    shot.set_table_file(label, new)
    return Mutation(desc, invalid)


def op_encoding(rng: random.Random, shot: ShotFiles) -> Mutation:
    op = _choose(
        rng,
        [
            "json_utf16",
            "json_utf16le",
            "json_utf32",
            "json_bom",
            "json_latin1",
            "json_byte",
            "json_nul",
            "json_surrogate",
            "csv_utf16",
            "csv_byte",
            "csv_latin1_header",
            "csv_bom",
            "csv_crlf",
            "csv_cr",
        ],
    )
    shot.op = op
    meta = shot.meta
    text = meta.read_text(encoding="utf-8")
    if op == "json_utf16":
        meta.write_bytes(text.encode("utf-16"))
        return Mutation("shot.json in UTF-16 with a BOM", False)
    if op == "json_utf16le":
        meta.write_bytes(text.encode("utf-16-le"))
        return Mutation("shot.json in UTF-16-LE without a BOM", False)
    if op == "json_utf32":
        meta.write_bytes(text.encode("utf-32"))
        return Mutation("shot.json in UTF-32", False)
    if op == "json_bom":
        meta.write_bytes(b"\xef\xbb\xbf" + text.encode())
        return Mutation("shot.json with a UTF-8 BOM", False)
    if op == "json_latin1":
        field = _choose(rng, [k for k in ("notes", "shot_id") if isinstance(shot.doc.get(k), str)])
        shot.doc[field] = "caf\u00e9 \u00b5T"
        meta.write_bytes(json.dumps(shot.doc, indent=2, ensure_ascii=False).encode("latin-1"))
        return Mutation(f"shot.json in Latin-1 ({field} 'caf\\xe9 \\xb5T')", True)
    if op in ("json_byte", "json_nul"):
        data = text.encode()
        i = rng.randrange(len(data))
        b = _choose(rng, (b"\xff", b"\xc3", b"\x80", b"\xfe")) if op == "json_byte" else b"\x00"
        meta.write_bytes(data[:i] + b + data[i:])
        return Mutation(f"shot.json: byte 0x{b[0]:02x} inserted at offset {i}", True)
    if op == "json_surrogate":
        field = _choose(rng, [k for k in ("notes", "shot_id") if isinstance(shot.doc.get(k), str)])
        shot.doc[field] = "\ud800x"
        shot.save()
        return Mutation(f"shot.json: {field} holds a lone surrogate \\ud800", False)
    csvs = [(label, p) for label, p in shot.targets() if p.suffix == ".csv"]
    label, path = _choose(rng, csvs)
    lines = _csv_lines(path)
    if op == "csv_utf16":
        path.write_bytes(path.read_text(encoding="utf-8").encode("utf-16"))
        return Mutation(f"{path.name} in UTF-16", False)
    if op == "csv_byte":
        r = rng.randrange(1, len(lines))
        cells = lines[r].split(b",")
        j = rng.randrange(len(cells))
        cells[j] = cells[j] + _choose(rng, (b"\xff", b"\xe9", b"\x80"))
        lines[r] = b",".join(cells)
        _write_lines(path, lines)
        return Mutation(f"{path.name}: a non-UTF-8 byte in row {r}, field {j}", True)
    if op == "csv_latin1_header":
        names = lines[0].split(b",")
        used = [j for j, n in enumerate(names) if n.decode() in shot.used_columns(label)]
        j = _choose(rng, used)
        names[j] = names[j] + b"\xb5"
        lines[0] = b",".join(names)
        _write_lines(path, lines)
        return Mutation(f"{path.name}: header {names[j]!r} (a Latin-1 byte)", True)
    if op == "csv_bom":
        path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
        return Mutation(f"{path.name} with a UTF-8 BOM", False)
    if op == "csv_crlf":
        path.write_bytes(b"\r\n".join(lines) + b"\r\n")
        return Mutation(f"{path.name} with CRLF line ends", False)
    path.write_bytes(b"\r".join(lines) + b"\r")
    return Mutation(f"{path.name} with CR line ends only", False)


def _float16(values: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):  # pressures in Pa overflow to inf: that is the case
        return values.astype(np.float16)


def _decimal_array(values: np.ndarray) -> pa.Array:
    q = Decimal(1).scaleb(-18)
    return pa.array([Decimal(float(v)).quantize(q) for v in values], type=pa.decimal128(38, 18))


# dtype name -> (function of the column's float values -> Arrow array, invalid)
DTYPES: dict[str, tuple[Callable[[np.ndarray], pa.Array], bool]] = {
    "bool": (lambda v: pa.array(v > np.median(v)), True),
    "decimal": (_decimal_array, False),
    "string": (lambda v: pa.array([repr(float(x)) for x in v]), False),
    "string_garbage": (
        lambda v: pa.array(
            [repr(float(x)) if i != len(v) // 2 else "abc" for i, x in enumerate(v)]
        ),
        True,
    ),
    "int64": (lambda v: pa.array(np.round(v).astype(np.int64)), False),
    "float32": (lambda v: pa.array(v.astype(np.float32)), False),
    "float16": (lambda v: pa.array(_float16(v)), False),
    "timestamp": (lambda v: pa.array((v * 1e9).astype(np.int64), type=pa.timestamp("ns")), True),
    "duration": (lambda v: pa.array((v * 1e9).astype(np.int64), type=pa.duration("ns")), True),
    "date": (lambda v: pa.array(np.round(v).astype(np.int32), type=pa.date32()), True),
    "null": (lambda v: pa.nulls(len(v)), True),
    "list": (lambda v: pa.array([[float(x)] for x in v]), True),
    "struct": (lambda v: pa.array([{"v": float(x)} for x in v]), True),
    "binary": (lambda v: pa.array([repr(float(x)).encode() for x in v], type=pa.binary()), True),
    "dictionary": (lambda v: pa.array(v).dictionary_encode(), False),
    "one_null": (
        lambda v: pa.array([None if i == len(v) // 2 else float(x) for i, x in enumerate(v)]),
        True,
    ),
}


def set_column_dtype(shot: ShotFiles, label: str, column: str, dtype: str) -> Path:
    """Rewrite a table as Parquet with ``column`` converted to ``dtype`` (a :data:`DTYPES` key).

    A CSV table becomes ``LABEL_fuzz.parquet`` and ``tables`` points at it.
    """
    path = shot.tables()[label]
    table = read_arrow(path)
    values = table.column(column).to_numpy().astype(float)
    arr = DTYPES[dtype][0](values)
    table = table.set_column(table.column_names.index(column), column, arr)
    out = path if path.suffix == ".parquet" else shot.dir / f"{label}_fuzz.parquet"
    pq.write_table(table, out)
    if out != path:
        shot.set_table_file(label, out.name)
    return out


def op_dtype(rng: random.Random, shot: ShotFiles) -> Mutation:
    label, _ = _choose(rng, shot.targets(data_only=True))
    col = _choose(rng, shot.used_columns(label))
    dtype = _choose(rng, sorted(DTYPES))
    shot.op = dtype
    out = set_column_dtype(shot, label, col, dtype)
    return Mutation(f"{out.name}: column {col!r} as {dtype}", DTYPES[dtype][1])


def keep_rows(path: Path, n: int, *, newline: bool = True) -> None:
    """Keep the header and the first ``n`` rows of a table."""
    if path.suffix == ".parquet":
        pq.write_table(pq.read_table(path).slice(0, n), path)
        return
    lines = _csv_lines(path)[: n + 1]
    data = b"\n".join(lines) + (b"\n" if newline else b"")
    path.write_bytes(data)


def op_zero_rows(rng: random.Random, shot: ShotFiles) -> Mutation:
    op = _choose(rng, ("zero", "zero", "zero_no_newline", "parquet_zero", "all_zero", "one", "two"))
    shot.op = op
    if op == "all_zero":
        for _, p in shot.targets(data_only=True):
            keep_rows(p, 0)
        return Mutation("every table: a header and no rows", True)
    if op == "parquet_zero":
        label, path = _choose(rng, shot.targets(data_only=True))
        table = read_arrow(path).slice(0, 0)
        out = path if path.suffix == ".parquet" else shot.dir / f"{label}_fuzz.parquet"
        pq.write_table(table, out)
        if out != path:
            shot.set_table_file(label, out.name)
        return Mutation(f"{out.name}: Parquet with no rows", True)
    label, path = _choose(rng, shot.targets())
    if op in ("zero", "zero_no_newline"):
        keep_rows(path, 0, newline=op == "zero")
        return Mutation(f"{path.name}: a header and no rows", True)
    n = 1 if op == "one" else 2
    keep_rows(path, n)
    # one row of a truth-taps table: taps missing from the layout
    return Mutation(f"{path.name}: {n} row(s) only", label == "truth.taps_file")


def op_magnitude(rng: random.Random, shot: ShotFiles) -> Mutation:
    op = _choose(
        rng,
        [
            "values_huge",
            "sample_huge",
            "values_scaled",
            "values_tiny",
            "first_time",
            "shift_times",
            "times_scaled",
            "last_time_huge",
            "metadata",
            "metadata",
        ],
    )
    shot.op = op
    if op == "metadata":
        fields = [p for p in _fields(shot, ("numeric",)) if finite_number(get_at(shot.doc, p))]
        path = choose_field(rng, fields)
        old = get_at(shot.doc, path)
        kind = NUMERIC_FIELDS[field_pattern(path)][0]
        choices: tuple[Any, ...] = (
            (1e308, 1e-300, 1e300)
            if kind in ("pos", "nonneg")
            else (
                1e308,
                -1e308,
                1e-300,
            )
        )
        if kind in ("range", "int"):
            raise NotApplicableError("a bounded field")
        new = _choose(rng, choices)
        set_field(shot, path, new)
        return Mutation(
            f"{field_name(path)}: {_show(old)} -> {_show(new)}",
            numeric_invalid(path, new, shot.doc, old),
        )
    label, path = _choose(rng, shot.targets(data_only=True))
    df = read_frame(path)
    used = [c for c in shot.used_columns(label) if c in df.columns]
    times = [c for c in used if c in shot.time_columns(label)]
    values = [c for c in used if c not in times]
    if op.startswith(("values", "sample")):
        col = _choose(rng, values)
        v = df[col].to_numpy(dtype=float)
        if op == "values_huge":
            new, text = (
                np.full_like(v, _choose(rng, (1e308, -1e308, 1.7976931348623157e308))),
                "all 1e308",
            )
        elif op == "sample_huge":
            new = v.copy()
            new[rng.randrange(len(v))] = _choose(rng, (1e308, -1e308))
            text = "one sample +-1e308"
        elif op == "values_scaled":
            new, text = v * 1e300, "scaled by 1e300"
        else:
            new, text = np.full_like(v, 5e-324), "all 5e-324"
        df[col] = new
        write_frame(df, path)
        return Mutation(f"{path.name}: column {col!r} {text}", False)
    if op == "first_time":
        col = _choose(rng, times)
        df[col] = df[col].astype(float)
        df.loc[0, col] = -5.0
        write_frame(df, path)
        return Mutation(f"{path.name}: first time of {col!r} -5 s", False)
    if op == "shift_times":
        t0 = min(float(df[c].iloc[0]) for c in times)
        for c in times:
            df[c] = df[c].astype(float) + (-5.0 - t0)
        write_frame(df, path)
        return Mutation(f"{path.name}: times shifted to start at -5 s", False)
    if op == "times_scaled":
        for c in times:
            df[c] = df[c].astype(float) * 1e6
        write_frame(df, path)
        return Mutation(f"{path.name}: times scaled by 1e6", False)
    col = _choose(rng, times)
    df[col] = df[col].astype(float)
    df.loc[len(df) - 1, col] = 1e308
    write_frame(df, path)
    return Mutation(f"{path.name}: last time of {col!r} 1e308 s", False)


OPS: dict[str, Op] = {
    "bitflip": op_bitflip,
    "truncate": op_truncate,
    "header": op_header,
    "json_type": op_json_type,
    "json_value": op_json_value,
    "json_nesting": op_json_nesting,
    "json_enum": op_json_enum,
    "json_path": op_json_path,
    "encoding": op_encoding,
    "dtype": op_dtype,
    "zero_rows": op_zero_rows,
    "magnitude": op_magnitude,
}


def case_rng(seed: int, kind: str, index: int) -> random.Random:
    """The random stream of one case (a string seed: the same on every platform and run)."""
    return random.Random(f"{seed}/{kind}/{index}")


def mutate(kind: str, rng: random.Random, base: Path, shot_dir: Path, tries: int = 20) -> Mutation:
    """Copy ``base`` to ``shot_dir`` and apply one mutation of ``kind`` drawn from ``rng``.

    An operation that does not apply to the shot is redrawn (on a fresh copy).
    """
    last: Exception | None = None
    for _ in range(tries):
        if shot_dir.exists():
            shutil.rmtree(shot_dir)
        for stray in ("elsewhere",):
            if (shot_dir.parent.parent / stray).exists():
                shutil.rmtree(shot_dir.parent.parent / stray)
        shot_dir.parent.mkdir(parents=True, exist_ok=True)
        shutil.copytree(base, shot_dir, symlinks=True)
        try:
            shot = ShotFiles(shot_dir)
            m = OPS[kind](rng, shot)
            return dataclasses.replace(m, op=f"{kind}:{shot.op}")
        except (NotApplicableError, KeyError, ValueError, IndexError) as exc:
            last = exc
    raise NotApplicableError(f"no {kind} mutation applies to {base}: {last}")


# --- running the commands -------------------------------------------------------------------------


def command_env(cevkf_src: str | None, *, debug: bool = False) -> dict[str, str]:
    """The commands' environment: ``cevkf_src`` first on PYTHONPATH, one thread, no display."""
    env = dict(os.environ)
    if cevkf_src:
        old = env.get("PYTHONPATH")
        env["PYTHONPATH"] = str(Path(cevkf_src).resolve()) + (os.pathsep + old if old else "")
    env.pop("CEVKF_DEBUG", None)
    if debug:
        env["CEVKF_DEBUG"] = "1"
    env["MPLBACKEND"] = "Agg"
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        env[var] = "1"
    return env


def command_argv(command: str, shot: Path, out: Path, python: str = sys.executable) -> list[str]:
    """``python -m cevkf show SHOT --no-figure -q`` or ``... batch SHOT -o OUT -q``."""
    if command == "show":
        return [python, "-m", "cevkf", "show", str(shot), "--no-figure", "-q"]
    if command == "batch":
        return [python, "-m", "cevkf", "batch", str(shot), "-o", str(out), "-q"]
    raise ValueError(f"unknown command {command!r} (known: {', '.join(COMMANDS)})")


def run_argv(
    argv: list[str], cwd: Path, env: dict[str, str], timeout: float
) -> tuple[int | None, str, float]:
    """Run a command in its own process group; (exit code or None on timeout, stderr, seconds).

    On a timeout the whole group is killed.
    """
    t0 = time.monotonic()
    proc = subprocess.Popen(
        argv,
        cwd=cwd,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        _, err = proc.communicate(timeout=timeout)
        rc: int | None = proc.returncode
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        _, err = proc.communicate()
        rc = None
    return rc, err.decode("utf-8", errors="replace"), time.monotonic() - t0


def snapshot(directory: Path) -> dict[str, tuple[int, int]]:
    """Every entry below ``directory``: relative path -> (size, mtime_ns)."""
    out = {}
    for p in sorted(directory.rglob("*")):
        st = p.lstat()
        out[str(p.relative_to(directory))] = (st.st_size, st.st_mtime_ns)
    return out


def leftovers(command: str, rc: int | None, run_dir: Path, out: Path) -> list[str]:
    """What a run left in its working directory that it should not have.

    ``show --no-figure`` writes nothing; ``batch`` leaves ``OUT`` only when it
    succeeded (exit 0), and never a staging entry (``.*.tmp``, ``.cevkf-probe.*``).
    """
    found = []
    for p in sorted(run_dir.iterdir()):
        if p == out and command == "batch" and rc == 0:
            if not p.is_dir():
                found.append(f"{p.name} is not a directory")
            continue
        found.append(p.name)
    if command == "batch" and rc == 0 and not out.is_dir():
        found.append(f"exit 0 without {out.name}")
    return found


def last_line(text: str) -> str:
    """The last non-empty line of a command's stderr."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[-1] if lines else ""


_FRAME = re.compile(r'^\s*File "(?P<file>[^"]+)", line (?P<line>\d+), in (?P<func>.+)$')


def traceback_where(stderr: str) -> dict[str, str]:
    """The innermost frame in cevkf and the innermost frame of a Python traceback."""
    frames = []
    for line in stderr.splitlines():
        m = _FRAME.match(line)
        if m:
            f = m["file"]
            short = f
            for marker in ("site-packages/", "/src/cevkf/", "/lib/python3"):
                if marker in f:
                    short = f.split(marker, 1)[1]
                    if marker == "/src/cevkf/":
                        short = "cevkf/" + short
                    elif marker == "/lib/python3":
                        short = short.split("/", 1)[-1]
                    break
            frames.append((f, f"{short}:{m['line']} in {m['func']}"))
    out: dict[str, str] = {}
    own = [s for f, s in frames if "/cevkf/" in f]
    if own:
        out["cevkf_frame"] = own[-1]
    if frames:
        out["innermost_frame"] = frames[-1][1]
    exc = [ln for ln in stderr.splitlines() if ln and not ln.startswith(" ")]
    if exc:
        out["exception"] = exc[-1].strip()
    return out


def classify(rc: int | None, invalid: bool, left: Sequence[str], modified: bool) -> str:
    """The class of one command's outcome (see the module docstring)."""
    if rc is None:
        return "bug:hang"
    if rc == 1:
        return "bug:internal"
    if left or modified:
        return "bug:leftovers"
    if rc == 3:
        return "refused"
    if rc in (0, 4):
        return "bug:accepted-bad-input" if invalid else "accepted"
    return "bug:exit"


@dataclasses.dataclass(frozen=True)
class CaseSpec:
    """One case: what to mutate and how to run it (picklable for the process pool)."""

    kind: str
    index: int
    base_name: str
    base: str
    seed: int
    work: str
    commands: tuple[str, ...] = COMMANDS
    timeout: float = DEFAULT_TIMEOUT_S
    cevkf_src: str | None = None
    python: str = sys.executable
    trace: bool = True

    @property
    def case_id(self) -> str:
        """``KIND#INDEX``."""
        return f"{self.kind}#{self.index}"


def run_case(spec: CaseSpec) -> dict[str, Any]:
    """Mutate a copy of the base, run the commands, classify them; the case's record.

    The case directory is removed unless the case is a bug.
    """
    case_dir = Path(spec.work) / f"{spec.kind}-{spec.index:04d}"
    if case_dir.exists():
        shutil.rmtree(case_dir)
    shot_dir = case_dir / "d" / "shot"
    record: dict[str, Any] = {
        "id": spec.case_id,
        "kind": spec.kind,
        "index": spec.index,
        "base": spec.base_name,
        "cevkf_src": spec.cevkf_src,
    }
    if spec.kind == "control":
        shot_dir.parent.mkdir(parents=True)
        shutil.copytree(spec.base, shot_dir)
        mutation = Mutation("unchanged base shot", False, "control")
    else:
        try:
            mutation = mutate(
                spec.kind, case_rng(spec.seed, spec.kind, spec.index), Path(spec.base), shot_dir
            )
        except NotApplicableError as exc:
            shutil.rmtree(case_dir, ignore_errors=True)
            return {
                **record,
                "description": str(exc),
                "invalid": False,
                "results": {},
                "class": "skipped",
            }
    record["description"] = mutation.description
    record["invalid"] = mutation.invalid
    record["op"] = mutation.op or spec.kind
    results: dict[str, Any] = {}
    for command in spec.commands:
        run_dir = case_dir / f"run-{command}"
        run_dir.mkdir()
        out = run_dir / "out"
        argv = command_argv(command, shot_dir, out, spec.python)
        before = snapshot(shot_dir)
        rc, err, seconds = run_argv(argv, run_dir, command_env(spec.cevkf_src), spec.timeout)
        after = snapshot(shot_dir)
        left = [] if rc is None else leftovers(command, rc, run_dir, out)
        modified = before != after
        cls = classify(rc, mutation.invalid, left, modified)
        res: dict[str, Any] = {
            "rc": "hang" if rc is None else rc,
            "class": cls,
            "seconds": round(seconds, 2),
            "stderr": last_line(err),
            "argv": argv,
            "cwd": str(run_dir),
        }
        if left:
            res["leftovers"] = left
        if modified:
            res["shot_modified"] = sorted(set(before.items()) ^ set(after.items()))[:5]
        if rc == 1 and spec.trace:
            dbg_dir = case_dir / f"debug-{command}"
            dbg_dir.mkdir()
            dbg_argv = command_argv(command, shot_dir, dbg_dir / "out", spec.python)
            _, dbg_err, _ = run_argv(
                dbg_argv, dbg_dir, command_env(spec.cevkf_src, debug=True), spec.timeout
            )
            res.update(traceback_where(dbg_err))
            shutil.rmtree(dbg_dir, ignore_errors=True)
        results[command] = res
    record["results"] = results
    record["class"] = min(
        (r["class"] for r in results.values()), key=CLASSES.index, default="skipped"
    )
    if record["class"].startswith("bug"):
        record["dir"] = str(case_dir)
    else:
        shutil.rmtree(case_dir, ignore_errors=True)
    return record


# --- bases --------------------------------------------------------------------------------------


def prepare_bases(
    names: Sequence[str], work: Path, cevkf_src: str | None, python: str = sys.executable
) -> dict[str, Path]:
    """The base shots: ``sample`` (data/sample_shot), ``csv``/``parquet`` (simulated), or paths.

    The simulated ones are made by the cevkf under test (``cevkf_src``).
    """
    bases: dict[str, Path] = {}
    root = work / "bases"
    root.mkdir(parents=True, exist_ok=True)
    for name in names:
        target = root / name.replace("/", "_")
        if name == "sample":
            if not target.exists():
                shutil.copytree(SAMPLE_SHOT, target)
        elif name in ("csv", "parquet"):
            if not target.exists():
                argv = [python, "-m", "cevkf", "simulate", "-o", str(target), "-q"]
                argv += ["--duration", "0.05"]
                if name == "parquet":
                    argv += ["--format", "parquet"]
                rc, err, _ = run_argv(argv, root, command_env(cevkf_src), 600.0)
                if rc != 0:
                    raise SystemExit(f"cevkf simulate for base {name!r} failed ({rc}): {err}")
        else:
            src = Path(name)
            if not (src / METADATA).is_file():
                raise SystemExit(f"base {name!r}: not a shot directory")
            target = src.resolve()
        bases[name] = target
    return bases


def plan(
    kinds: Sequence[str],
    cases: int,
    bases: dict[str, Path],
    *,
    seed: int,
    work: Path,
    commands: Sequence[str] = COMMANDS,
    timeout: float = DEFAULT_TIMEOUT_S,
    cevkf_src: str | None = None,
    trace: bool = True,
    control: bool = True,
    only: Sequence[str] = (),
) -> list[CaseSpec]:
    """Every case of a campaign: one control per base, then ``cases`` per kind."""
    names = list(bases)
    common = {
        "seed": seed,
        "work": str(work),
        "commands": tuple(commands),
        "timeout": timeout,
        "cevkf_src": cevkf_src,
        "trace": trace,
    }
    specs = []
    if control and not only:
        for i, name in enumerate(names):
            specs.append(CaseSpec("control", i, name, str(bases[name]), **common))
    for kind in kinds:
        for i in range(cases):
            name = names[i % len(names)]
            specs.append(CaseSpec(kind, i, name, str(bases[name]), **common))
    if only:
        wanted = set(only)
        specs = [s for s in specs if s.case_id in wanted]
        for w in wanted - {s.case_id for s in specs}:
            kind, _, idx = w.partition("#")
            if kind in OPS and idx.isdigit():
                name = names[int(idx) % len(names)]
                specs.append(CaseSpec(kind, int(idx), name, str(bases[name]), **common))
    return specs


def run_campaign(
    specs: Sequence[CaseSpec], workers: int = 2, progress: Callable[[str], None] | None = None
) -> list[dict[str, Any]]:
    """Run the cases (in a process pool when ``workers > 1``); records in plan order."""
    order = {s.case_id: i for i, s in enumerate(specs)}
    records: list[dict[str, Any]] = []

    def done(rec: dict[str, Any]) -> None:
        records.append(rec)
        if progress is not None:
            rcs = " ".join(f"{c}={r['rc']}" for c, r in rec["results"].items())
            progress(
                f"[{len(records)}/{len(specs)}] {rec['id']} ({rec['base']}) {rcs} {rec['class']}"
            )

    if workers <= 1:
        for s in specs:
            done(run_case(s))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(run_case, s) for s in specs]
            for fut in as_completed(futures):
                done(fut.result())
    return sorted(records, key=lambda r: order[r["id"]])


# --- the report ---------------------------------------------------------------------------------


def _code_label(rc: Any) -> str:
    return "hang" if rc == "hang" else str(rc)


def exit_table(records: Sequence[dict[str, Any]], commands: Sequence[str]) -> str:
    """Kind x exit code counts per command, and the cases' classes."""
    kinds = list(dict.fromkeys(r["kind"] for r in records))
    codes: dict[str, list[str]] = {}
    for c in commands:
        seen = {_code_label(r["results"][c]["rc"]) for r in records if c in r["results"]}
        fixed = ["0", "1", "3", "4", "hang"]
        codes[c] = fixed + sorted(seen - set(fixed), key=str)
    header = ["kind", "cases"]
    for c in commands:
        header += [f"{c}:{k}" for k in codes[c]]
    header += ["refused", "accepted", "acc-bad", "bugs", "skipped"]
    rows = [header]
    for kind in kinds:
        recs = [r for r in records if r["kind"] == kind]
        row = [kind, str(len(recs))]
        for c in commands:
            cnt = Counter(_code_label(r["results"][c]["rc"]) for r in recs if c in r["results"])
            row += [str(cnt.get(k, 0)) for k in codes[c]]
        cls = Counter(r["class"] for r in recs)
        bad = sum(
            1
            for r in recs
            if any(x["class"] == "bug:accepted-bad-input" for x in r["results"].values())
        )
        row += [
            str(cls.get("refused", 0)),
            str(cls.get("accepted", 0)),
            str(bad),
            str(sum(1 for r in recs if r["class"].startswith("bug"))),
            str(cls.get("skipped", 0)),
        ]
        rows.append(row)
    total = ["total", str(len(records))]
    for j in range(2, len(header)):
        total.append(str(sum(int(r[j]) for r in rows[1:])))
    rows.append(total)
    widths = [max(len(r[j]) for r in rows) for j in range(len(header))]
    lines = []
    for i, r in enumerate(rows):
        lines.append(
            "  ".join(
                v.ljust(w) if j == 0 else v.rjust(w)
                for j, (v, w) in enumerate(zip(r, widths, strict=True))
            )
        )
        if i == 0 or i == len(rows) - 2:
            lines.append("-" * len(lines[-1]))
    return "\n".join(lines)


def bug_list(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One entry per (bug case, command that is a bug)."""
    out = []
    for r in records:
        for c, res in r["results"].items():
            if res["class"].startswith("bug"):
                out.append({**r, "command": c, **res})
    return out


def cause_of(bug: dict[str, Any]) -> str:
    """A grouping key: the class, the exception type and the innermost cevkf frame."""
    cls = bug["class"]
    if cls == "bug:internal":
        m = re.search(r"internal error: (\w+(?:\.\w+)*)", bug.get("stderr", ""))
        exc = m.group(1) if m else (bug.get("exception", "?").split(":", 1)[0])
        where = bug.get("cevkf_frame", "?")
        inner = bug.get("innermost_frame")
        return f"{cls} {exc} at {where}" + (
            f" (innermost {inner})" if inner and inner != where else ""
        )
    if cls == "bug:accepted-bad-input":
        return f"{cls} ({bug['command']}) {bug.get('op', '?')}"
    if cls == "bug:leftovers":
        return f"{cls} ({bug['command']}): {', '.join(bug.get('leftovers', ['shot modified']))}"
    return f"{cls} ({bug['command']}, exit {bug['rc']})"


def report(records: Sequence[dict[str, Any]], commands: Sequence[str]) -> str:
    """The closing report: the table, every bug case, the bugs grouped by cause."""
    lines = [exit_table(records, commands), ""]
    bugs = bug_list(records)
    lines.append(f"{len({b['id'] for b in bugs})} bug case(s), {len(bugs)} bug run(s)")
    for b in bugs:
        cmd = " ".join(b["argv"][1:])
        env = f"PYTHONPATH={b['cevkf_src']} " if b.get("cevkf_src") else ""
        head = f"- {b['id']} [{b['base']}] {b['class']} {b['command']} exit {b['rc']}"
        lines.append(f"{head}: {b['description']} ({b.get('op', '')})")
        lines.append(f"    cd {b['cwd']} && {env}python {cmd}")
        lines.append(f"    stderr: {b['stderr'][:300]}")
        if "cevkf_frame" in b or "innermost_frame" in b:
            lines.append(
                f"    at: {b.get('cevkf_frame', '-')}; innermost: {b.get('innermost_frame', '-')}"
            )
    if bugs:
        lines.append("")
        lines.append("bugs by cause:")
        groups: dict[str, list[str]] = defaultdict(list)
        for b in bugs:
            groups[cause_of(b)].append(f"{b['id']}/{b['command']}")
        for cause, ids in sorted(groups.items(), key=lambda kv: (-len(kv[1]), kv[0])):
            lines.append(
                f"  {len(ids):3d}  {cause}: {', '.join(ids[:8])}{' ...' if len(ids) > 8 else ''}"
            )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=(__doc__ or "").split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    ap.add_argument("--cases", type=int, default=10, help="cases per kind")
    ap.add_argument("--seed", type=int, default=0, help="campaign seed")
    ap.add_argument("--workers", type=int, default=2, help="parallel cases (process pool)")
    ap.add_argument("--bases", default="sample", help="sample, csv, parquet or shot directories")
    ap.add_argument("--kinds", default="all", help=f"all or some of {','.join(KINDS)}")
    ap.add_argument("--commands", default="show,batch", help="some of show,batch")
    ap.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, help="seconds per command")
    ap.add_argument("--cevkf-src", default=None, help="src folder put first on PYTHONPATH")
    ap.add_argument("--json", type=Path, default=None, help="write every case's record here")
    ap.add_argument(
        "--work", type=Path, default=None, help="work directory (a temporary one when not given)"
    )
    ap.add_argument("--only", default="", help="only these cases, KIND#INDEX,...")
    ap.add_argument("--no-trace", action="store_true", help="no CEVKF_DEBUG rerun of exit-1 runs")
    ap.add_argument("--no-control", action="store_true", help="no run of the unchanged bases")
    args = ap.parse_args(argv)
    kinds = list(KINDS) if args.kinds == "all" else [k for k in args.kinds.split(",") if k]
    commands = [c for c in args.commands.split(",") if c]
    bad = [k for k in kinds if k not in OPS] + [c for c in commands if c not in COMMANDS]
    if bad or args.cases < 0 or args.workers < 1:
        ap.error(f"unknown kinds/commands {bad} or a negative count")
    cevkf_src = str(Path(args.cevkf_src).resolve()) if args.cevkf_src else None
    if cevkf_src and not (Path(cevkf_src) / "cevkf" / "__init__.py").is_file():
        ap.error(f"--cevkf-src {args.cevkf_src}: no cevkf package there")
    temporary = args.work is None
    work = Path(tempfile.mkdtemp(prefix="cevkf-fuzz-")) if temporary else args.work.resolve()
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    bases = prepare_bases([b for b in args.bases.split(",") if b], work, cevkf_src)
    specs = plan(
        kinds,
        args.cases,
        bases,
        seed=args.seed,
        work=work,
        commands=commands,
        timeout=args.timeout,
        cevkf_src=cevkf_src,
        trace=not args.no_trace,
        control=not args.no_control,
        only=[o for o in args.only.split(",") if o],
    )
    print(
        f"fuzz: {len(specs)} cases ({args.cases} per kind, bases {', '.join(bases)}), seed "
        f"{args.seed}, commands {','.join(commands)}, cevkf from {cevkf_src or 'the environment'}, "
        f"work {work}",
        file=sys.stderr,
        flush=True,
    )
    records = run_campaign(specs, args.workers, lambda s: print(s, file=sys.stderr, flush=True))
    print(report(records, commands))
    n_bug = sum(1 for r in records if r["class"].startswith("bug"))
    print(f"\n{len(records)} cases in {time.monotonic() - t0:.0f} s; {n_bug} bug case(s)")
    if args.json is not None:
        doc = {
            "settings": {
                "seed": args.seed,
                "cases": args.cases,
                "kinds": kinds,
                "commands": commands,
                "bases": {k: str(v) for k, v in bases.items()},
                "timeout": args.timeout,
                "cevkf_src": cevkf_src,
            },
            "cases": records,
        }
        args.json.write_text(json.dumps(doc, indent=1, default=str) + "\n")
    if temporary and n_bug == 0:
        shutil.rmtree(work, ignore_errors=True)
    elif n_bug:
        print(f"bug cases kept in {work}")
    return 1 if n_bug else 0


if __name__ == "__main__":
    raise SystemExit(main())
