"""Aero database files: round trip and precise errors for malformed tables."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cevkf.aerodb import (
    AeroDatabase,
    bind,
    database_to_frame,
    default_database,
    read_database,
    write_database,
)
from cevkf.errors import InputError
from tests.helpers import layout_at


def _small_db() -> AeroDatabase:
    rng = np.random.default_rng(5)
    mach = np.array([0.5, 1.0, 1.5, 2.0, 2.5])
    cone = np.radians([0.0, 10.0, 20.0])
    return AeroDatabase(mach, cone, rng.normal(size=(5, 3, 7)), 1.4, {"source": "test"})


def test_round_trip_is_exact(tmp_path: Path) -> None:
    db = _small_db()
    path = tmp_path / "db.csv"
    write_database(db, path)
    back = read_database(path)
    np.testing.assert_array_equal(back.mach, db.mach)
    np.testing.assert_allclose(back.cone_rad, db.cone_rad, rtol=1e-15)
    np.testing.assert_array_equal(back.coeffs, db.coeffs)
    assert back.metadata["source"] == "test"
    assert back.gamma == 1.4


def test_harmonic_round_trip_and_form_errors(tmp_path: Path) -> None:
    rng = np.random.default_rng(6)
    db = AeroDatabase(
        np.array([0.5, 1.0, 1.5, 2.0]), np.radians([0.0, 12.0]), rng.normal(size=(4, 2, 10)),
        form="harmonic",
    )  # fmt: skip
    path = tmp_path / "h.csv"
    write_database(db, path)
    text = path.read_text()
    assert "# form: harmonic" in text and ",h10" in text
    back = read_database(path)
    assert back.form == "harmonic"
    np.testing.assert_array_equal(back.coeffs, db.coeffs)
    # The same columns declared as the seven-term series: the series' columns are missing.
    bad = tmp_path / "bad.csv"
    bad.write_text(text.replace("# form: harmonic", "# form: series"))
    with pytest.raises(InputError, match=r"column 'c1': missing required column"):
        read_database(bad)
    bad.write_text(text.replace("# form: harmonic", "# form: tabulated"))
    with pytest.raises(InputError, match=r"'form' is 'tabulated'; known forms") as info:
        read_database(bad)
    assert str(bad) in str(info.value)
    with pytest.raises(ValueError, match=r"expected \(4, 2, 7\)"):
        AeroDatabase(db.mach, db.cone_rad, db.coeffs)


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    return p


def _table(tmp_path: Path) -> str:
    path = tmp_path / "good.csv"
    write_database(_small_db(), path)
    return path.read_text()


def _lines(text: str) -> tuple[list[str], list[str]]:
    lines = text.splitlines()
    header = [ln for ln in lines if ln.startswith("#")]
    body = [ln for ln in lines if not ln.startswith("#")]
    return header, body


@pytest.mark.parametrize(
    ("mutate", "expect"),
    [
        (
            lambda b: [b[0].replace(",c7", "")] + [",".join(r.split(",")[:-1]) for r in b[1:]],
            "column 'c7': missing required column",
        ),
        (
            lambda b: [b[0], b[1].replace(b[1].split(",")[2], "nan", 1), *b[2:]],
            "row 1, column 'c1': value",
        ),
        (lambda b: [b[0], b[2], b[1], *b[3:]], "not strictly increasing"),
        (lambda b: [b[0], *b[1:7], *b[8:]], "has no row at Mach"),
        (lambda b: [b[0] + ",alpha", *[r + ",1" for r in b[1:]]], "column 'alpha': unknown column"),
        (lambda b: [b[0]], "header but no data rows"),
        (
            lambda b: [b[0], *[r for r in b[1:] if not r.startswith(("1.5,", "2,", "2.5,"))]],
            "at least 4 needed",
        ),
    ],
    ids=[
        "missing-column",
        "nan",
        "non-monotone",
        "missing-cone",
        "unknown-column",
        "no-rows",
        "too-few-mach",
    ],
)
def test_malformed_tables_are_explained(tmp_path: Path, mutate, expect: str) -> None:  # type: ignore[no-untyped-def]
    header, body = _lines(_table(tmp_path))
    bad = _write(tmp_path, "\n".join(header + mutate(body)) + "\n")
    with pytest.raises(InputError) as info:
        read_database(bad)
    assert expect in str(info.value)
    assert str(bad) in str(info.value)


def test_empty_and_missing_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="empty"):
        read_database(_write(tmp_path, ""))
    with pytest.raises(InputError, match="not found"):
        read_database(tmp_path / "nope.csv")


def test_bad_gamma(tmp_path: Path) -> None:
    text = _table(tmp_path).replace("# gamma: 1.4", "# gamma: 3")
    with pytest.raises(InputError, match="gamma"):
        read_database(_write(tmp_path, text))


def test_cone_interpolation_needs_four_cones_and_stays_inside() -> None:
    db = _small_db()
    # On-grid cone angles bind without interpolation.
    bind(db, layout_at([0.0, 20.0], [0.0, 90.0]))
    with pytest.raises(InputError, match="fewer than 4 cone angles"):
        bind(db, layout_at([5.0], [0.0]))
    with pytest.raises(InputError, match="outside the database"):
        bind(default_database(), layout_at([24.5], [0.0]))


def test_cone_interpolation_is_c1_and_exact_on_grid() -> None:
    db = default_database()
    lam = db.cone_rad[5]
    e = 1e-6
    vals = db.cone_coefficients(np.array([lam - e, lam, lam + e]))
    np.testing.assert_array_equal(vals[:, 1], db.coeffs[:, 5])
    # Continuous and with matching one-sided slopes at a knot.
    left = (vals[:, 1] - vals[:, 0]) / e
    right = (vals[:, 2] - vals[:, 1]) / e
    np.testing.assert_allclose(left, right, atol=1e-4)


def test_frame_has_units_in_names() -> None:
    df = database_to_frame(_small_db())
    assert list(df.columns) == ["mach", "cone_deg", "c1", "c2", "c3", "c4", "c5", "c6", "c7"]
    assert len(df) == 15
