"""Every bad input the issue's attack found is refused, naming the file and the field or column.

Each case edits a copy of the bundled sample shot the way a damaged recorder
file or a user's script would, and must raise :class:`InputError` (exit 3 in
the CLI) whose file and field / column / row are the ones edited: the expected
location comes from the edit, not from the reader.
"""

from __future__ import annotations

import decimal
import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jsonschema
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cevkf.errors import InputError
from cevkf.shot.io import read_shot
from cevkf.shot.schema import SHOT_SCHEMA

ROOT = Path(__file__).resolve().parents[3]
SAMPLE = ROOT / "data" / "sample_shot"
Edit = Callable[[Path], None]


def _meta(fn: Callable[[dict[str, Any]], None]) -> Edit:
    def edit(d: Path) -> None:
        doc = json.loads((d / "shot.json").read_text())
        fn(doc)
        (d / "shot.json").write_text(json.dumps(doc))

    return edit


def _raw_json(old: str, new: str) -> Edit:
    def edit(d: Path) -> None:
        text = (d / "shot.json").read_text()
        assert old in text
        (d / "shot.json").write_text(text.replace(old, new, 1))

    return edit


def _tap(key: str, value: object) -> Edit:
    return _meta(lambda doc: doc["layout"]["taps"][2].__setitem__(key, value))


def _gyro(doc: dict[str, Any], axis: str) -> dict[str, Any]:
    return next(c for c in doc["channels"] if c["kind"] == "gyro" and c.get("axis") == axis)


def _cell(fname: str, row: int, col: str, value: object) -> Edit:
    def edit(d: Path) -> None:
        df = pd.read_csv(d / fname)
        df[col] = df[col].astype(object) if not isinstance(value, float) else df[col]
        df.loc[row if row >= 0 else len(df) + row, col] = value
        df.to_csv(d / fname, index=False, float_format="%.17g")

    return edit


def _bytes(fname: str, fn: Callable[[bytes], bytes]) -> Edit:
    return lambda d: (d / fname).write_bytes(fn((d / fname).read_bytes()))


NAN, INF = float("nan"), float("inf")

# (edit, file, field or column, row or None, words the message must hold)
CASES: dict[str, tuple[Edit, str, str | None, int | None, str]] = {
    "mass a list": (_meta(lambda d: d["vehicle"].__setitem__("mass_kg", [1.3, 2])),
                    "shot.json", "vehicle.mass_kg", None, "expected number"),
    "an integer of 401 digits": (_raw_json('"mass_kg": 1.3', '"mass_kg": ' + "9" * 401),
                                 "shot.json", "vehicle.mass_kg", None, "too large"),
    "delta_t a list": (_meta(lambda d: d["atmosphere"].__setitem__("delta_t_k", [0])),
                       "shot.json", "atmosphere.delta_t_k", None, "expected number"),
    "nested 100 000 deep": (_raw_json('"notes": ""', '"notes": ' + "[" * 100_000 + "]" * 100_000),
                            "shot.json", None, None, "nested"),
    "noise Infinity": (_tap("noise_sigma_pa", INF), "shot.json", "layout.taps[2].noise_sigma_pa",
                       None, "finite"),
    "noise NaN": (_tap("noise_sigma_pa", NAN), "shot.json", "layout.taps[2].noise_sigma_pa", None,
                  "finite"),
    "noise zero": (_tap("noise_sigma_pa", 0.0), "shot.json", "layout.taps[2].noise_sigma_pa", None,
                   "within"),
    "clock NaN": (_tap("clock_deg", NAN), "shot.json", "layout.taps[2].clock_deg", None, "finite"),
    "full scale NaN": (_tap("full_scale_pa", NAN), "shot.json", "layout.taps[2].full_scale_pa",
                       None, "finite"),
    "scale prior -1": (_tap("scale_prior", -1), "shot.json", "layout.taps[2].scale_prior", None,
                       "within"),
    "format version 0": (_meta(lambda d: d.__setitem__("format_version", 0)), "shot.json",
                         "format_version", None, "format version 0"),
    "format version -7": (_meta(lambda d: d.__setitem__("format_version", -7)), "shot.json",
                          "format_version", None, "format version -7"),
    "gyro axis missing": (_meta(lambda d: _gyro(d, "x").pop("axis")), "shot.json",
                          "channels[13].axis", None, "missing"),
    "gyro axis w": (_meta(lambda d: _gyro(d, "x").__setitem__("axis", "w")), "shot.json",
                    "channels[13].axis", None, "'w'"),
    "gyro axis 7": (_meta(lambda d: _gyro(d, "x").__setitem__("axis", 7)), "shot.json",
                    "channels[13].axis", None, "7"),
    "one axis on two gyros": (_meta(lambda d: _gyro(d, "y").__setitem__("axis", "x")),
                              "shot.json", "channels", None, "axis 'x'"),
    "a table outside the shot": (
        _meta(lambda d: d["tables"].__setitem__("radar", "../../other/radar.csv")),
        "shot.json", "tables.radar", None, "outside the shot directory"),
    "an absolute table path": (_meta(lambda d: d["tables"].__setitem__("radar", "/tmp/radar.csv")),
                               "shot.json", "tables.radar", None, "inside the shot directory"),
    "truth file /etc/passwd": (_meta(lambda d: d["truth"].__setitem__("file", "/etc/passwd")),
                               "shot.json", "truth.file", None, "inside the shot directory"),
    "shot.json not UTF-8": (_bytes("shot.json", lambda b: b.replace(b'"notes": ""',
                            b'"notes": "\xff"', 1)), "shot.json", None, None, "UTF-8"),
    "radar.csv in UTF-16": (lambda d: (d / "radar.csv").write_bytes(
        (d / "radar.csv").read_text().encode("utf-16")), "radar.csv", None, 0, "UTF-8"),
    "a value not UTF-8": (_bytes("telemetry.csv", lambda b: b.replace(b"0.2", b"0.\xff2", 1)),
                          "telemetry.csv", None, 1, "UTF-8"),
    "truth_taps header not UTF-8": (_bytes("truth_taps.csv", lambda b: b.replace(b"scale",
                                    b"sc\xffale", 1)), "truth_taps.csv", None, 0, "UTF-8"),
    "radar vx -1e308": (_cell("radar.csv", 0, "vx_m_s", -1e308), "radar.csv", "vx_m_s", 1,
                        "physical"),
    "radar t 1e308": (_cell("radar.csv", -1, "t_s", 1e308), "radar.csv", "t_s", 13, "record"),
    "radar x 1e308": (_cell("radar.csv", 3, "x_m", 1e308), "radar.csv", "x_m", 4, "physical"),
    "last supercom time 1e308": (_cell("supercom.csv", -1, "t_ax_s", 1e308), "supercom.csv",
                                 "t_ax_s", 6900, "record"),
    "last t_gx_s 1e6": (_cell("telemetry.csv", -1, "t_gx_s", 1e6), "telemetry.csv", "t_gx_s",
                        1150, "record"),
    "the last t_gx_s 10 ms late": (_cell("telemetry.csv", -1, "t_gx_s", 0.71), "telemetry.csv",
                                   "t_gx_s", 1150, "corrupted time"),
    "first time -5 s": (_cell("telemetry.csv", 0, "t_P0_s", -5.0), "telemetry.csv", "t_P0_s", 1,
                        "muzzle exit"),
    "truth tap scale 1e308": (_cell("truth_taps.csv", 0, "scale", 1e308), "truth_taps.csv",
                              "scale", 1, "scale"),
    "a header of 200 000 columns": (_bytes("radar.csv", lambda b: b.replace(
        b"vz_m_s", b"vz_m_s" + b",x" * 200_000, 1)), "radar.csv", None, 0, "columns"),
    "a column twice": (_bytes("radar.csv", lambda b: b.replace(b"vz_m_s", b"vy_m_s", 1)),
                       "radar.csv", "vy_m_s", None, "more than once"),
    "booleans for pressures": (_cell("telemetry.csv", 3, "P3_pa", "True"), "telemetry.csv",
                               "P3_pa", 4, "not a number"),
    "zero rows": (lambda d: (d / "radar.csv").write_text("t_s,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s\n"),
                  "radar.csv", None, None, "no data rows"),
}  # fmt: skip


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_is_refused_naming_where(name: str, tmp_path: Path) -> None:
    edit, fname, where, row, words = CASES[name]
    shot = tmp_path / "shot"
    shutil.copytree(SAMPLE, shot)
    edit(shot)
    with pytest.raises(InputError) as info:
        read_shot(shot)
    err = info.value
    assert err.path is not None and err.path.name == fname, str(err)
    if where is not None:
        assert where in (err.field, err.column), str(err)
    if row is not None:
        assert err.row == row, str(err)
    assert words in err.message, str(err)
    assert "root:" not in str(err)  # never the content of a file outside the shot


def _parquet_shot(tmp_path: Path, fn: Callable[[pd.DataFrame], pa.Table]) -> Path:
    shot = tmp_path / "shot"
    shutil.copytree(SAMPLE, shot)
    pq.write_table(fn(pd.read_csv(shot / "telemetry.csv")), shot / "telemetry.parquet")
    (shot / "telemetry.csv").unlink()
    doc = json.loads((shot / "shot.json").read_text())
    doc["tables"]["telemetry"] = "telemetry.parquet"
    (shot / "shot.json").write_text(json.dumps(doc))
    return shot


def _with_column(df: pd.DataFrame, array: pa.Array) -> pa.Table:
    t = pa.Table.from_pandas(df, preserve_index=False)
    return t.set_column(t.schema.get_field_index("P3_pa"), "P3_pa", array)


@pytest.mark.parametrize(
    "kind",
    ["bool", "decimal", "zero rows", "a string"],
)
def test_parquet_columns_that_are_not_numbers_are_refused(kind: str, tmp_path: Path) -> None:
    def table(df: pd.DataFrame) -> pa.Table:
        n = len(df)
        if kind == "bool":
            return _with_column(df, pa.array([True] * n))
        if kind == "decimal":
            return _with_column(df, pa.array([decimal.Decimal("1.5")] * n, pa.decimal128(10, 2)))
        if kind == "zero rows":
            return pa.Table.from_pandas(df.iloc[:0], preserve_index=False)
        return _with_column(df, pa.array(["1.5"] * 7 + ["abc"] + ["2"] * (n - 8)))

    shot = _parquet_shot(tmp_path, table)
    with pytest.raises(InputError) as info:
        read_shot(shot)
    err = info.value
    assert err.path is not None and err.path.name == "telemetry.parquet", str(err)
    if kind != "zero rows":
        assert err.column == "P3_pa", str(err)
    if kind == "a string":
        assert err.row == 8, str(err)


def test_the_unaltered_parquet_shot_reads_as_the_csv_one(tmp_path: Path) -> None:
    shot = _parquet_shot(tmp_path, lambda df: pa.Table.from_pandas(df, preserve_index=False))
    a, b = read_shot(shot), read_shot(SAMPLE)
    for name, ch in b.channels.items():
        assert (a.channels[name].values == ch.values).all()


def test_a_value_beyond_any_physical_one_is_bad_data_not_an_error(tmp_path: Path) -> None:
    """docs/shot_format.md: beyond a rail or any physical magnitude, a sample is bad data."""
    shot = tmp_path / "shot"
    shutil.copytree(SAMPLE, shot)
    _cell("telemetry.csv", 5, "gx_deg_s", 1e300)(shot)
    doc = json.loads((shot / "shot.json").read_text())
    _gyro(doc, "x").pop("range_lo", None)
    _gyro(doc, "x").pop("range_hi", None)
    (shot / "shot.json").write_text(json.dumps(doc))
    gx = read_shot(shot).channels["gx"]
    assert gx.out_of_range().sum() == 1 and gx.out_of_range()[5]


def test_the_published_schema_is_the_one_the_reader_checks() -> None:
    published = json.loads((ROOT / "docs" / "shot.schema.json").read_text())
    assert published == SHOT_SCHEMA
    jsonschema.Draft202012Validator.check_schema(published)
    # The bundled shot and every simulated one are valid under it.
    jsonschema.validate(json.loads((SAMPLE / "shot.json").read_text()), published)
