"""Shot directories: lossless round trips and a precise error for each kind of damage."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cevkf.errors import InputError
from cevkf.shot.io import read_shot, write_shot
from cevkf.shot.model import Shot


def _assert_same(a: Shot, b: Shot, rtol: float) -> None:
    assert list(a.channels) == list(b.channels)
    for name, ca in a.channels.items():
        cb = b.channels[name]
        assert (ca.kind, ca.axis, ca.tap, ca.table) == (cb.kind, cb.axis, cb.tap, cb.table)
        if rtol == 0:
            np.testing.assert_array_equal(ca.t_s, cb.t_s)
            np.testing.assert_array_equal(ca.values, cb.values)
        else:
            np.testing.assert_allclose(ca.t_s, cb.t_s, rtol=rtol)
            np.testing.assert_allclose(ca.values, cb.values, rtol=rtol)
        assert ca.range_hi == pytest.approx(cb.range_hi, rel=1e-12)
    assert a.radar is not None and b.radar is not None
    np.testing.assert_allclose(a.radar.position_m, b.radar.position_m, rtol=max(rtol, 1e-300))
    assert a.truth is not None and b.truth is not None
    pd.testing.assert_frame_equal(a.truth.table, b.truth.table, rtol=1e-12)
    assert a.truth_taps is not None and b.truth_taps is not None
    np.testing.assert_allclose(a.truth_taps.bias_pa, b.truth_taps.bias_pa, rtol=1e-12)
    assert a.meta.layout.tap_ids == b.meta.layout.tap_ids
    np.testing.assert_allclose(a.meta.layout.cone_rad, b.meta.layout.cone_rad, rtol=1e-12)
    np.testing.assert_allclose(a.meta.calibration.bias_sigma_pa, b.meta.calibration.bias_sigma_pa)
    assert a.meta.simulation["seed"] == b.meta.simulation["seed"]


def test_parquet_round_trip_is_bit_exact(short_sim, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    shot = short_sim.shot
    write_shot(shot, tmp_path / "s", fmt="parquet")
    _assert_same(shot, read_shot(tmp_path / "s"), rtol=0)


def test_csv_round_trip_within_1e_12(short_sim, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    shot = short_sim.shot
    write_shot(shot, tmp_path / "s", fmt="csv")
    back = read_shot(tmp_path / "s")
    _assert_same(shot, back, rtol=1e-12)
    # Gyro values are stored in deg/s and read back to rad/s.
    df = pd.read_csv(tmp_path / "s" / "telemetry.csv")
    np.testing.assert_allclose(np.radians(df["gx_deg_s"]), back.channels["gx"].values, rtol=1e-15)


def test_existing_directory_is_kept_until_the_new_shot_is_complete(
    short_sim,
    tmp_path: Path,  # type: ignore[no-untyped-def]
) -> None:
    target = tmp_path / "s"
    write_shot(short_sim.shot, target)
    with pytest.raises(InputError, match="not empty"):
        write_shot(short_sim.shot, target)
    before = (target / "shot.json").read_text()
    write_shot(short_sim.shot, target, overwrite=True)
    assert (target / "shot.json").read_text() == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    other = tmp_path / "notashot"
    other.mkdir()
    (other / "precious.txt").write_text("keep me")
    with pytest.raises(InputError, match="not a shot"):
        write_shot(short_sim.shot, other, overwrite=True)
    assert (other / "precious.txt").read_text() == "keep me"


# --- damage ----------------------------------------------------------------------------------

Damage = Callable[[Path], None]


def _csv(path: Path, fn: Callable[[pd.DataFrame], pd.DataFrame]) -> None:
    df = pd.read_csv(path)
    fn(df).to_csv(path, index=False, float_format="%.17g")


def _set(df: pd.DataFrame, col: str, row: int, value: object) -> pd.DataFrame:
    df = df.astype({col: object}) if not isinstance(value, float) else df
    df.loc[row, col] = value
    return df


def _meta(path: Path, fn: Callable[[dict], None]) -> None:  # type: ignore[type-arg]
    doc = json.loads((path / "shot.json").read_text())
    fn(doc)
    (path / "shot.json").write_text(json.dumps(doc))


def _truncate(path: Path) -> None:
    text = (path / "telemetry.csv").read_text()
    (path / "telemetry.csv").write_text(text[: len(text) - 300])


def _swap_rows(df: pd.DataFrame) -> pd.DataFrame:
    df.loc[[5, 6], "t_P3_s"] = df.loc[[6, 5], "t_P3_s"].to_numpy()
    return df


def _duplicate(df: pd.DataFrame) -> pd.DataFrame:
    df.loc[9, "t_P3_s"] = df.loc[8, "t_P3_s"]
    return df


CASES: dict[str, tuple[Damage, list[str]]] = {
    "missing-column": (
        lambda p: _csv(p / "telemetry.csv", lambda d: d.drop(columns="P4_pa")),
        ["telemetry.csv", "column 'P4_pa'", "missing column"],
    ),
    "unsorted-time": (
        lambda p: _csv(p / "telemetry.csv", _swap_rows),
        ["telemetry.csv", "row 7", "column 't_P3_s'", "unsorted"],
    ),
    "duplicated-time": (
        lambda p: _csv(p / "telemetry.csv", _duplicate),
        ["telemetry.csv", "row 10", "column 't_P3_s'", "duplicated"],
    ),
    "nan": (
        lambda p: _csv(p / "telemetry.csv", lambda d: _set(d, "gy_deg_s", 41, np.nan)),
        ["telemetry.csv", "row 42", "column 'gy_deg_s'", "missing"],
    ),
    "wrong-type": (
        lambda p: _csv(p / "telemetry.csv", lambda d: _set(d, "mx_ut", 3, "12,5")),
        ["telemetry.csv", "row 4", "column 'mx_ut'", "wrong type"],
    ),
    "wrong-unit": (
        lambda p: _meta(p, lambda d: d["channels"][13].update(unit="rad/s")),
        ["shot.json", "field 'channels[13].unit'", "wrong unit 'rad/s'", "deg/s"],
    ),
    "unknown-tap": (
        lambda p: _meta(p, lambda d: d["channels"][2].update(tap="P9")),
        ["shot.json", "channels[2].tap", "unknown tap 'P9'"],
    ),
    "truncated-csv": (_truncate, ["telemetry.csv", "truncated"]),
    "truncated-parquet": (
        lambda p: (p / "radar.parquet").write_bytes((p / "radar.parquet").read_bytes()[:200]),
        ["radar.parquet", "truncated or corrupt"],
    ),
    "empty-file": (lambda p: (p / "supercom.csv").write_text(""), ["supercom.csv", "empty"]),
    "inconsistent-rate": (
        lambda p: _meta(p, lambda d: d["telemetry"].update(frame_rate_hz=1e4)),
        ["shot.json", "telemetry.frame_rate_hz", "11500"],
    ),
    "missing-metadata": (lambda p: (p / "shot.json").unlink(), ["shot.json", "missing metadata"]),
    "missing-field": (
        lambda p: _meta(p, lambda d: d.pop("channels")),
        ["shot.json", "'channels'", "missing metadata field"],
    ),
    "bad-tap-geometry": (
        lambda p: _meta(p, lambda d: d["layout"]["taps"][4].update(cone_deg=40)),
        ["shot.json", "row 5", "cone_deg", "outside the spherical forebody"],
    ),
    "truth-unknown-tap": (
        lambda p: _csv(p / "truth_taps.csv", lambda d: _set(d, "tap", 2, "PX")),
        ["truth_taps.csv", "row 3", "unknown tap 'PX'"],
    ),
    "table-not-listed": (
        lambda p: _meta(p, lambda d: d["tables"].pop("supercom")),
        ["shot.json", "table 'supercom' is not listed"],
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_damaged_shot_is_explained(case: str, short_sim, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    damage, expect = CASES[case]
    fmt = "parquet" if case == "truncated-parquet" else "csv"
    target = tmp_path / "s"
    write_shot(short_sim.shot, target, fmt=fmt)
    damage(target)
    with pytest.raises(InputError) as info:
        read_shot(target)
    msg = str(info.value)
    for part in expect:
        assert part in msg, f"{part!r} not in {msg!r}"


def test_not_a_directory(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not found"):
        read_shot(tmp_path / "none")
    shutil.rmtree(tmp_path)
