"""Fuzzed shots: the reader refuses bad input with an InputError and nothing else (issue 20).

Mutations of a small shot (the bundled sample shot cut to 40 frames, as CSV and as
Parquet) by the operations of ``tools/fuzz_shots.py``: bit flips, truncations,
header edits, JSON type and value edits, Parquet dtype changes, and the tool's
whole catalogue. ``cevkf.shot.io.read_shot`` may accept a mutated shot or raise
:class:`cevkf.errors.InputError`; any other exception (``UnicodeDecodeError``,
``RecursionError``, ``OverflowError``, a bare ``ValueError``...) is a failure, and
so is a read slower than :data:`READ_LIMIT_S`. The targeted cases name one bad
input each that must be refused.

The CLI campaign (``cevkf show`` and ``cevkf batch`` on mutated shots, in
subprocesses) is :func:`test_cli_campaign`, marked ``fuzz``: it runs only when
selected, ``pytest -m fuzz tests/property/test_fuzz_reader.py`` (or with
``CEVKF_FUZZ=1``).
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from datetime import timedelta
from pathlib import Path
from types import ModuleType
from typing import Any

import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import cevkf
from cevkf.errors import InputError
from cevkf.shot.io import read_shot

ROOT = Path(__file__).resolve().parents[2]
ROWS = 40  # frames kept of the sample shot
READ_LIMIT_S = 5.0


def _load_tool() -> ModuleType:
    name = "fuzz_shots"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / "fuzz_shots.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # the process pool pickles its functions by this name
    spec.loader.exec_module(mod)
    return mod


fz = _load_tool()

FUZZ = settings(
    max_examples=60,
    deadline=timedelta(seconds=READ_LIMIT_S),
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def _make_bases(root: Path) -> dict[str, Path]:
    csv = root / "csv"
    shutil.copytree(fz.SAMPLE_SHOT, csv)
    for name, n in (("telemetry.csv", ROWS), ("supercom.csv", 6 * ROWS), ("truth.csv", ROWS)):
        fz.keep_rows(csv / name, n)
    parquet = root / "parquet"
    shutil.copytree(csv, parquet)
    shot = fz.ShotFiles(parquet)
    for label, path in shot.tables().items():
        pq.write_table(fz.read_arrow(path), parquet / f"{label}.parquet")
        path.unlink()
        shot.doc["tables"][label] = f"{label}.parquet"
    shot.save()
    for base in (csv, parquet):
        read_shot(base)  # the unchanged bases are valid
    return {"csv": csv, "parquet": parquet}


_BASES: dict[str, Path] = {}
_BASES_DIR: list[tempfile.TemporaryDirectory[str]] = []


def bases() -> dict[str, Path]:
    """The two small valid shots, made once for the module."""
    if not _BASES:
        tmp = tempfile.TemporaryDirectory(prefix="cevkf-fuzz-bases-")
        _BASES_DIR.append(tmp)
        _BASES.update(_make_bases(Path(tmp.name)))
    return _BASES


def teardown_module() -> None:
    for tmp in _BASES_DIR:
        tmp.cleanup()
    _BASES.clear()
    _BASES_DIR.clear()


class Case:
    """A fresh copy of a base at ``TMP/d/shot`` (escapes may write to ``TMP``)."""

    def __init__(self, base: str) -> None:
        self._tmp = tempfile.TemporaryDirectory(prefix="cevkf-fuzz-")
        self.dir = Path(self._tmp.name) / "d" / "shot"
        self.dir.parent.mkdir()
        shutil.copytree(bases()[base], self.dir)
        self.shot = fz.ShotFiles(self.dir)

    def close(self) -> None:
        self._tmp.cleanup()


@contextlib.contextmanager
def shot_case(base: str) -> Iterator[Case]:
    """A fresh copy of base ``base``, removed afterwards."""
    c = Case(base)
    try:
        yield c
    finally:
        c.close()


def read_or_refuse(directory: Path, what: str, limit_s: float = READ_LIMIT_S) -> bool:
    """Read a mutated shot: True if accepted, False if refused; anything else fails."""
    t0 = time.monotonic()
    try:
        read_shot(directory)
        accepted = True
    except InputError:
        accepted = False
    except Exception as exc:  # what this suite is looking for
        raise AssertionError(
            f"{what}: read_shot raised {type(exc).__name__}, not InputError: {exc}"
        ) from exc
    elapsed = time.monotonic() - t0
    assert elapsed < limit_s, f"{what}: read_shot took {elapsed:.1f} s"
    return accepted


BASE_NAMES = st.sampled_from(["csv", "parquet"])


# --- hypothesis: mutations drawn by hypothesis itself -------------------------------------------


@FUZZ
@given(
    base=BASE_NAMES,
    which=st.integers(0, 20),
    flips=st.lists(
        st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.integers(0, 7)),
        min_size=1,
        max_size=3,
    ),
)
def test_bit_flips(base: str, which: int, flips: list[tuple[float, int]]) -> None:
    with shot_case(base) as c:
        files = c.shot.files()
        path = files[which % len(files)]
        size = path.stat().st_size
        done = fz.flip_bits(path, [(int(f * size), b) for f, b in flips])
        read_or_refuse(c.dir, f"{path.name}: flips {done}")


@FUZZ
@given(base=BASE_NAMES, which=st.integers(0, 20), at=st.floats(0.0, 1.0, exclude_max=True))
def test_truncations(base: str, which: int, at: float) -> None:
    with shot_case(base) as c:
        files = c.shot.files()
        path = files[which % len(files)]
        size = int(at * path.stat().st_size)
        fz.truncate_file(path, size)
        read_or_refuse(c.dir, f"{path.name} cut at byte {size}")


HEADER_OPS = ("rename", "drop", "duplicate", "swap")


@FUZZ
@given(
    base=BASE_NAMES,
    which=st.integers(0, 20),
    column=st.integers(0, 100),
    other=st.integers(0, 100),
    op=st.sampled_from(HEADER_OPS),
    new=st.text(st.characters(codec="utf-8", exclude_characters="\n\r"), max_size=12),
)
def test_header_edits(base: str, which: int, column: int, other: int, op: str, new: str) -> None:
    with shot_case(base) as c:
        targets = c.shot.targets()
        _, path = targets[which % len(targets)]
        names = pq.read_schema(path).names if path.suffix == ".parquet" else fz._csv_header(path)
        col = names[column % len(names)]
        src = names[other % len(names)]
        if op == "rename":
            if new in names:
                return
            fz.rename_column(path, col, new)
        elif op == "drop":
            fz.drop_column(path, col)
        elif op == "duplicate":
            fz.duplicate_column(path, col, src)
        else:
            if src == col:
                return
            fz.rename_column(path, col, "\x00tmp")
            fz.rename_column(path, src, col)
            fz.rename_column(path, "\x00tmp", src)
        read_or_refuse(c.dir, f"{path.name}: {op} {col!r} {src!r} {new!r}")


SPECIAL = st.sampled_from(
    [
        float("nan"),
        float("inf"),
        float("-inf"),
        1e308,
        -1e308,
        0,
        -1,
        fz.HUGE_INT,
        -fz.HUGE_INT,
        2**63 + 1,
        5e-324,
        "",
        "1.3 kg",
        "\ud800",
        "w",
        "../../x.csv",
        "/etc/passwd",
    ]
)
SCALARS = st.one_of(
    SPECIAL,
    st.none(),
    st.booleans(),
    st.integers(),
    st.floats(),
    st.text(max_size=8),
)
JSON_VALUES = st.recursive(
    SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=5), inner, max_size=3)
    ),
    max_leaves=6,
)
FIELD_CLASSES = ("numeric", "string", "free", "object", "list", "other")


@FUZZ
@given(base=BASE_NAMES, field=st.integers(0, 10_000), value=JSON_VALUES, delete=st.booleans())
def test_json_edits(base: str, field: int, value: Any, delete: bool) -> None:
    with shot_case(base) as c:
        paths = [p for p in fz._fields(c.shot, FIELD_CLASSES) if p]
        path = paths[field % len(paths)]
        if delete:
            del fz.get_at(c.shot.doc, path[:-1])[path[-1]]
            c.shot.save()
        else:
            fz.set_field(c.shot, path, value)
        read_or_refuse(c.dir, f"{fz.field_name(path)} {'deleted' if delete else repr(value)}")


@FUZZ
@given(
    base=BASE_NAMES,
    which=st.integers(0, 20),
    column=st.integers(0, 100),
    dtype=st.sampled_from(sorted(fz.DTYPES)),
)
def test_dtype_changes(base: str, which: int, column: int, dtype: str) -> None:
    with shot_case(base) as c:
        tables = sorted(c.shot.tables())
        label = tables[which % len(tables)]
        used = c.shot.used_columns(label)
        col = used[column % len(used)]
        out = fz.set_column_dtype(c.shot, label, col, dtype)
        refused = not read_or_refuse(c.dir, f"{out.name}: {col!r} as {dtype}")
        if fz.DTYPES[dtype][1]:
            assert refused, f"{out.name}: column {col!r} as {dtype} was accepted"


@FUZZ
@given(kind=st.sampled_from(fz.KINDS), base=BASE_NAMES, index=st.integers(0, 2**20))
def test_campaign_mutations(kind: str, base: str, index: int) -> None:
    """The tool's own mutations (200 extra columns in place of 200000: the read stays short)."""
    saved = fz.EXTRA_COLUMNS
    fz.EXTRA_COLUMNS = 200
    try:
        with shot_case(base) as c:
            shutil.rmtree(c.dir)
            m = fz.mutate(kind, fz.case_rng(0, kind, index), bases()[base], c.dir)
            read_or_refuse(c.dir, f"{kind}#{index}: {m.description}")
    finally:
        fz.EXTRA_COLUMNS = saved


# --- targeted cases -----------------------------------------------------------------------------

Edit = Callable[[Any], None]  # takes the ShotFiles of the case


def _json(path: tuple[Any, ...], value: Any) -> Edit:
    return lambda s: fz.set_field(s, path, value)


def _meta_bytes(fn: Callable[[bytes], bytes]) -> Edit:
    return lambda s: s.meta.write_bytes(fn(s.meta.read_bytes()))


def _delete(path: tuple[Any, ...]) -> Edit:
    def edit(s: Any) -> None:
        del fz.get_at(s.doc, path[:-1])[path[-1]]
        s.save()

    return edit


def _table(label: str, fn: Callable[[Path], None]) -> Edit:
    def edit(s: Any) -> None:
        files = {**s.tables(), **s.truth_files()}
        fn(files[label])

    return edit


def _escape(label: str, how: str) -> Edit:
    """Point a table or truth file out of the shot, with a copy of the file there."""

    def edit(s: Any) -> None:
        files = {**s.tables(), **s.truth_files()}
        path = files[label]
        if how == "dotdot":
            shutil.copy(path, s.outside / path.name)
            new = f"../../{path.name}"
        elif how == "absolute":
            shutil.copy(path, s.outside / path.name)
            new = str((s.outside / path.name).resolve())
        elif how == "symlink":
            shutil.copy(path, s.outside / path.name)
            (s.dir / f"link_{path.name}").symlink_to(Path("..") / ".." / path.name)
            new = f"link_{path.name}"
        elif how == "directory":
            (s.dir / f"dir{path.suffix}").mkdir()
            new = f"dir{path.suffix}"
        elif how == "nul":
            new = path.name[:2] + "\x00" + path.name[2:]
        elif how == "long":
            new = "a" * 5000 + path.suffix
        elif how == "subdir":
            (s.dir / "sub").mkdir()
            shutil.copy(path, s.dir / "sub" / path.name)
            new = f"sub/{path.name}"
        else:
            new = how
        s.set_table_file(label, new)

    return edit


def _nested(path: tuple[Any, ...], depth: int, kind: str = "list") -> Edit:
    return lambda s: fz.set_nested(s, path, depth, kind)


def _dtype(label: str, column: str, dtype: str) -> Edit:
    return lambda s: fz.set_column_dtype(s, label, column, dtype)


def _cut_mid_line(path: Path) -> None:
    data = path.read_bytes()
    third = [i for i, b in enumerate(data) if b == 10][2]
    fz.truncate_file(path, third + 20)


def _csv_cell_byte(path: Path) -> None:
    lines = fz._csv_lines(path)
    cells = lines[3].split(b",")
    cells[1] += b"\xff"
    lines[3] = b",".join(cells)
    fz._write_lines(path, lines)


def _csv_header_byte(path: Path) -> None:
    lines = fz._csv_lines(path)
    lines[0] = lines[0].replace(b"P0_pa", b"P0_pa\xb5", 1)
    fz._write_lines(path, lines)


def _truth_taps_latin1(path: Path) -> None:
    path.write_bytes(path.read_bytes().replace(b"P3,", b"P\xe93,", 1))


def _flip_in_string(s: Any) -> None:
    data = s.meta.read_bytes()
    fz.flip_bits(s.meta, [(data.index(b"sim-9tap") + 1, 7)])


def _latin1_json(s: Any) -> None:
    s.doc["notes"] = "caf\u00e9"
    s.meta.write_bytes(json.dumps(s.doc, indent=2, ensure_ascii=False).encode("latin-1"))


def _insert(b: bytes) -> Callable[[bytes], bytes]:
    return lambda data: data[:100] + b + data[100:]


TAP0 = ("layout", "taps", 0)
CH0 = ("channels", 0)  # P0, pressure, telemetry
GX, GY = ("channels", 13), ("channels", 14)  # gyro x and y

# (id, base, edit): every one must be refused with an InputError.
MUST_REFUSE: list[tuple[str, str, Edit]] = [
    ("bitflip-json-not-utf8", "csv", _flip_in_string),
    ("truncate-json-half", "csv", lambda s: fz.truncate_file(s.meta, s.meta.stat().st_size // 2)),
    ("truncate-csv-mid-line", "csv", _table("telemetry", _cut_mid_line)),
    ("truncate-parquet-half", "parquet", _table("telemetry", lambda p: fz.truncate_file(p, 3000))),
    ("truncate-csv-empty", "csv", _table("telemetry", lambda p: fz.truncate_file(p, 0))),
    ("header-rename", "csv", _table("telemetry", lambda p: fz.rename_column(p, "P0_pa", "P0_pax"))),
    ("header-drop", "csv", _table("telemetry", lambda p: fz.drop_column(p, "t_P0_s"))),
    (
        "header-duplicate-csv",
        "csv",
        _table("telemetry", lambda p: fz.duplicate_column(p, "P0_pa", "P1_pa")),
    ),
    (
        "header-duplicate-parquet",
        "parquet",
        _table("telemetry", lambda p: fz.duplicate_column(p, "P0_pa", "P1_pa")),
    ),
    ("header-blank", "csv", _table("telemetry", lambda p: fz.rename_column(p, "P0_pa", ""))),
    ("type-string-mass", "csv", _json(("vehicle", "mass_kg"), "1.3 kg")),
    ("type-list-noise-sigma", "csv", _json((*TAP0, "noise_sigma_pa"), [97.3])),
    ("type-list-range-hi", "csv", _json((*CH0, "range_hi"), [1e6])),
    ("type-bool-resolution", "csv", _json((*CH0, "resolution"), True)),
    ("type-string-channel", "csv", _json(CH0, "P0")),
    ("type-list-layout", "csv", _json(("layout",), [])),
    ("type-string-tables", "csv", _json(("tables",), "telemetry.csv")),
    ("type-number-name", "csv", _json((*CH0, "name"), 7)),
    ("type-short-imu-position", "csv", _json(("vehicle", "imu_position_m"), [0.0, 0.0])),
    ("type-string-mach", "csv", _json(("launch", "mach"), "2.7")),
    ("type-root-list", "csv", lambda s: s.meta.write_text("[]\n")),
    ("huge-int-mass", "csv", _json(("vehicle", "mass_kg"), fz.HUGE_INT)),
    ("huge-int-noise-sigma", "csv", _json((*TAP0, "noise_sigma_pa"), fz.HUGE_INT)),
    ("huge-int-static-error", "csv", _json((*TAP0, "static_error_pa"), fz.HUGE_INT)),
    ("huge-int-range-hi", "csv", _json((*CH0, "range_hi"), fz.HUGE_INT)),
    ("huge-int-clock", "csv", _json((*TAP0, "clock_deg"), fz.HUGE_INT)),
    ("nan-noise-sigma", "csv", _json((*TAP0, "noise_sigma_pa"), float("nan"))),
    ("inf-full-scale", "csv", _json((*TAP0, "full_scale_pa"), float("inf"))),
    ("nan-full-scale", "csv", _json((*TAP0, "full_scale_pa"), float("nan"))),
    ("nan-cone", "csv", _json((*TAP0, "cone_deg"), float("nan"))),
    ("nan-clock", "csv", _json((*TAP0, "clock_deg"), float("nan"))),
    ("minus-1e308-noise-sigma", "csv", _json((*TAP0, "noise_sigma_pa"), -1e308)),
    ("zero-scale-sigma", "csv", _json((*TAP0, "scale_sigma"), 0)),
    ("minus-one-mass", "csv", _json(("vehicle", "mass_kg"), -1)),
    ("nan-alpha-t", "csv", _json(("launch", "alpha_t_deg"), float("nan"))),
    ("nan-mach", "csv", _json(("launch", "mach"), float("nan"))),
    ("inf-range-hi", "csv", _json((*CH0, "range_hi"), float("inf"))),
    ("nan-range-lo", "csv", _json((*CH0, "range_lo"), float("nan"))),
    ("nan-resolution", "csv", _json((*CH0, "resolution"), float("nan"))),
    ("nan-radar-sigma", "csv", _json(("radar", "position_sigma_m"), float("nan"))),
    ("1e308-cone", "csv", _json((*TAP0, "cone_deg"), 1e308)),
    ("nan-in-simulation", "csv", _json(("simulation", "seed"), float("nan"))),
    ("deep-list-notes", "csv", _nested(("notes",), 100_000)),
    ("deep-object-extra", "csv", _nested(("fuzz_extra",), 1000, "object")),
    ("deep-list-simulation", "csv", _nested(("simulation", "fuzz"), 100_000)),
    ("gyro-axis-w", "csv", _json((*GX, "axis"), "w")),
    ("gyro-axis-twice", "csv", _json((*GY, "axis"), "x")),
    ("gyro-axis-missing", "csv", _delete((*GX, "axis"))),
    ("kind-unknown", "csv", _json((*CH0, "kind"), "foo")),
    ("unit-kpa", "csv", _json((*CH0, "unit"), "kPa")),
    ("format-version-0", "csv", _json(("format_version",), 0)),
    ("format-version-minus-7", "csv", _json(("format_version",), -7)),
    ("format-version-2", "csv", _json(("format_version",), 2)),
    ("format-version-float", "csv", _json(("format_version",), 1.0)),
    ("format-other", "csv", _json(("format",), "cevkf-shot2")),
    ("tap-unknown", "csv", _json((*CH0, "tap"), "P99")),
    ("tap-twice", "csv", _json(("channels", 1, "tap"), "P0")),
    ("channel-name-twice", "csv", _json(("channels", 1, "name"), "P0")),
    ("table-dotdot", "csv", _escape("telemetry", "dotdot")),
    ("table-dotdot-parquet", "parquet", _escape("telemetry", "dotdot")),
    ("table-absolute", "csv", _escape("radar", "absolute")),
    ("table-etc-passwd", "csv", _escape("telemetry", "/etc/passwd")),
    ("table-symlink-out", "csv", _escape("supercom", "symlink")),
    ("table-directory", "csv", _escape("telemetry", "directory")),
    ("table-nul-byte", "csv", _escape("telemetry", "nul")),
    ("table-long-name", "csv", _escape("telemetry", "long")),
    ("truth-dotdot", "csv", _escape("truth.file", "dotdot")),
    ("truth-etc-passwd", "csv", _escape("truth.file", "/etc/passwd")),
    ("truth-taps-absolute", "csv", _escape("truth.taps_file", "absolute")),
    ("truth-directory", "csv", _escape("truth.file", ".")),
    ("truth-nul-byte", "csv", _escape("truth.file", "nul")),
    ("truth-taps-nul-byte", "csv", _escape("truth.taps_file", "nul")),
    ("json-latin1", "csv", _latin1_json),
    ("json-ff-byte", "csv", _meta_bytes(_insert(b"\xff"))),
    ("json-nul-byte", "csv", _meta_bytes(_insert(b"\x00"))),
    (
        "json-lone-surrogate",
        "csv",
        _meta_bytes(lambda b: b.replace(b'"shot_id": "', b'"shot_id": "\\ud800x', 1)),
    ),
    ("csv-ff-byte-in-cell", "csv", _table("telemetry", _csv_cell_byte)),
    ("csv-latin1-header", "csv", _table("telemetry", _csv_header_byte)),
    ("truth-taps-latin1", "csv", _table("truth.taps_file", _truth_taps_latin1)),
    ("dtype-bool-value", "parquet", _dtype("telemetry", "P0_pa", "bool")),
    ("dtype-bool-time", "parquet", _dtype("telemetry", "t_P0_s", "bool")),
    ("dtype-timestamp", "parquet", _dtype("telemetry", "P0_pa", "timestamp")),
    ("dtype-duration", "parquet", _dtype("telemetry", "P0_pa", "duration")),
    ("dtype-date", "parquet", _dtype("telemetry", "P0_pa", "date")),
    ("dtype-string-garbage", "parquet", _dtype("telemetry", "P0_pa", "string_garbage")),
    ("dtype-null", "parquet", _dtype("telemetry", "P0_pa", "null")),
    ("dtype-list", "parquet", _dtype("telemetry", "P0_pa", "list")),
    ("dtype-struct", "parquet", _dtype("telemetry", "P0_pa", "struct")),
    ("dtype-binary", "parquet", _dtype("telemetry", "P0_pa", "binary")),
    ("dtype-one-null", "parquet", _dtype("telemetry", "P0_pa", "one_null")),
    ("dtype-bool-radar", "csv", _dtype("radar", "x_m", "bool")),
    ("zero-rows-csv", "csv", _table("telemetry", lambda p: fz.keep_rows(p, 0))),
    (
        "zero-rows-no-newline",
        "csv",
        _table("telemetry", lambda p: fz.keep_rows(p, 0, newline=False)),
    ),
    ("zero-rows-parquet", "parquet", _table("telemetry", lambda p: fz.keep_rows(p, 0))),
    ("zero-rows-supercom-parquet", "parquet", _table("supercom", lambda p: fz.keep_rows(p, 0))),
    ("zero-rows-radar-parquet", "parquet", _table("radar", lambda p: fz.keep_rows(p, 0))),
    ("zero-rows-truth", "csv", _table("truth.file", lambda p: fz.keep_rows(p, 0))),
    ("zero-rows-truth-taps", "csv", _table("truth.taps_file", lambda p: fz.keep_rows(p, 0))),
]

# None fails now (the NUL-byte paths did: ValueError from Path.resolve in _inside).
XFAIL_REFUSE: set[str] = set()


def _shifted(label: str, fn: Callable[[Any], Any]) -> Edit:
    def edit(s: Any) -> None:
        path = s.tables()[label]
        df = fz.read_frame(path)
        for col in s.time_columns(label):
            df[col] = fn(df[col].astype(float))
        fz.write_frame(df, path)

    return edit


def _values(label: str, column: str, value: float) -> Edit:
    def edit(s: Any) -> None:
        path = s.tables()[label]
        df = fz.read_frame(path)
        df[column] = value
        fz.write_frame(df, path)

    return edit


def _first_time(s: Any) -> None:
    path = s.tables()["telemetry"]
    df = fz.read_frame(path)
    df.loc[0, "t_P0_s"] = -5.0
    fz.write_frame(df, path)


def _reencode(label: str | None, codec: str) -> Edit:
    def edit(s: Any) -> None:
        path = s.meta if label is None else s.tables()[label]
        path.write_bytes(path.read_text(encoding="utf-8").encode(codec))

    return edit


def _line_ends(label: str, end: bytes) -> Edit:
    def edit(s: Any) -> None:
        path = {**s.tables(), **s.truth_files()}[label]
        path.write_bytes(end.join(fz._csv_lines(path)) + end)

    return edit


def _cut_last_value(path: Path) -> None:
    fz.truncate_file(path, path.stat().st_size - 3)


# (id, base, edit): legal or undecidable; read_shot may accept them, but only refuse with an
# InputError.
MAY_ACCEPT: list[Any] = [
    ("json-utf16", "csv", _reencode(None, "utf-16")),
    ("json-utf16le", "csv", _reencode(None, "utf-16-le")),
    ("json-utf32", "csv", _reencode(None, "utf-32")),
    ("json-utf8-bom", "csv", _meta_bytes(lambda d: b"\xef\xbb\xbf" + d)),
    ("json-lone-surrogate", "csv", _json(("notes",), "\ud800x")),
    ("csv-utf16", "csv", _reencode("telemetry", "utf-16")),
    (
        "csv-utf8-bom",
        "csv",
        _table("telemetry", lambda p: p.write_bytes(b"\xef\xbb\xbf" + p.read_bytes())),
    ),
    ("csv-crlf", "csv", _line_ends("telemetry", b"\r\n")),
    ("csv-cr", "csv", _line_ends("telemetry", b"\r")),
    pytest.param(
        "header-200000-columns",
        "csv",
        _table("radar", lambda p: fz.add_columns(p, fz.EXTRA_COLUMNS)),
        marks=pytest.mark.slow,
        id="header-200000-columns",
    ),
    (
        "header-trailing-space",
        "csv",
        _table("telemetry", lambda p: fz.rename_column(p, "t_P0_s", "t_P0_s ")),
    ),
    ("dtype-decimal", "parquet", _dtype("telemetry", "P0_pa", "decimal")),
    ("dtype-string", "parquet", _dtype("telemetry", "P0_pa", "string")),
    ("dtype-int64", "parquet", _dtype("telemetry", "P0_pa", "int64")),
    ("dtype-float32", "parquet", _dtype("telemetry", "P0_pa", "float32")),
    ("dtype-float16", "parquet", _dtype("telemetry", "P0_pa", "float16")),
    ("dtype-dictionary", "parquet", _dtype("telemetry", "P0_pa", "dictionary")),
    ("dtype-dictionary-time", "parquet", _dtype("telemetry", "t_P0_s", "dictionary")),
    ("values-1e308", "csv", _values("telemetry", "P0_pa", 1e308)),
    ("values-minus-1e308", "parquet", _values("telemetry", "gx_deg_s", -1e308)),
    ("values-denormal", "csv", _values("telemetry", "P0_pa", 5e-324)),
    ("first-time-minus-5", "csv", _first_time),
    ("times-start-minus-5", "csv", _shifted("telemetry", lambda t: t - t.iloc[0] - 5.0)),
    ("times-1e6", "csv", _shifted("telemetry", lambda t: t * 1e6)),
    ("times-1e300", "parquet", _shifted("supercom", lambda t: t * 1e300)),
    ("mass-1e308", "csv", _json(("vehicle", "mass_kg"), 1e308)),
    ("noise-sigma-1e-300", "csv", _json((*TAP0, "noise_sigma_pa"), 1e-300)),
    ("full-scale-1e308", "csv", _json((*TAP0, "full_scale_pa"), 1e308)),
    ("range-1e308", "csv", _json((*CH0, "range_hi"), 1e308)),
    ("one-row", "csv", _table("telemetry", lambda p: fz.keep_rows(p, 1))),
    ("truncate-at-line-end", "csv", _table("telemetry", lambda p: fz.keep_rows(p, 20))),
    ("truncate-last-value", "csv", _table("telemetry", _cut_last_value)),
    ("table-subdir", "csv", _escape("telemetry", "subdir")),
    ("table-dot-slash", "csv", _escape("telemetry", "./telemetry.csv")),
    ("source-w", "csv", _json(("source",), "w")),
    ("atmosphere-model-w", "csv", _json(("atmosphere", "model"), "w")),
    ("deep-list-40", "csv", _nested(("simulation", "fuzz"), 40)),
]


def _params(cases: list[Any], xfail: set[str]) -> list[Any]:
    out = []
    for c in cases:
        if type(c) is not tuple:  # a pytest.param already
            out.append(c)
            continue
        name, base, edit = c
        marks = (
            [pytest.mark.xfail(strict=False, reason="issue 20: reader fix in progress")]
            if name in xfail
            else []
        )
        out.append(pytest.param(name, base, edit, id=name, marks=marks))
    return out


@pytest.mark.parametrize(("name", "base", "edit"), _params(MUST_REFUSE, XFAIL_REFUSE))
def test_bad_input_is_refused(name: str, base: str, edit: Edit) -> None:
    with shot_case(base) as c:
        edit(c.shot)
        t0 = time.monotonic()
        with pytest.raises(InputError):
            read_shot(c.dir)
        assert time.monotonic() - t0 < READ_LIMIT_S


@pytest.mark.parametrize(("name", "base", "edit"), _params(MAY_ACCEPT, set()))
def test_odd_input_is_read_or_refused(name: str, base: str, edit: Edit) -> None:
    with shot_case(base) as c:
        edit(c.shot)
        # pandas alone takes about 5 s to parse 200000 columns
        read_or_refuse(c.dir, name, 60.0 if "200000" in name else READ_LIMIT_S)


# --- the CLI campaign (opt-in) ------------------------------------------------------------------


def _fuzz_selected(config: pytest.Config) -> bool:
    expr = config.getoption("markexpr", "") or ""
    return "fuzz" in expr or os.environ.get("CEVKF_FUZZ") == "1"


@pytest.mark.fuzz
@pytest.mark.slow
def test_cli_campaign(tmp_path: Path, request: pytest.FixtureRequest) -> None:
    """One case per kind through ``cevkf show`` and ``cevkf batch``: no exit 1, hang, leftovers."""
    if not _fuzz_selected(request.config):
        pytest.skip("the CLI fuzz campaign runs with -m fuzz (or CEVKF_FUZZ=1)")
    src = str(Path(cevkf.__file__).resolve().parents[1])  # the cevkf these tests import
    bases_ = fz.prepare_bases(["csv"], tmp_path, src)
    specs = fz.plan(fz.KINDS, 1, bases_, seed=20, work=tmp_path, timeout=120.0, cevkf_src=src)
    records = fz.run_campaign(specs, workers=2)
    hard = [
        b
        for b in fz.bug_list(records)
        if b["class"] in ("bug:internal", "bug:hang", "bug:leftovers", "bug:exit")
    ]
    assert not hard, fz.report(records, fz.COMMANDS)
    controls = [r for r in records if r["kind"] == "control"]
    assert controls and all(r["class"] == "accepted" for r in controls)
