from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cevkf.errors import InputError
from cevkf.layouts import load_layout, read_layout, write_layout


def test_builtin_layouts() -> None:
    nine = load_layout("9tap")
    five = load_layout("5tap")
    assert nine.n_taps == 9 and five.n_taps == 5
    np.testing.assert_allclose(
        np.degrees(nine.cone_rad), [0, 12.59, 12.59, 12.59, 12.59, 19.45, 19.45, 19.45, 19.45]
    )
    np.testing.assert_allclose(np.degrees(five.clock_rad), [0, 0, 90, 180, 270])
    assert five.tap_ids == nine.tap_ids[:5]


def test_round_trip(tmp_path: Path) -> None:
    lay = load_layout("9tap")
    write_layout(lay, tmp_path / "l.csv")
    back = read_layout(tmp_path / "l.csv")
    assert back.tap_ids == lay.tap_ids
    np.testing.assert_allclose(back.cone_rad, lay.cone_rad, rtol=1e-15)


@pytest.mark.parametrize(
    ("body", "expect"),
    [
        ("P0,0,0,1e6,1e3\nP0,10,0,1e6,1e3\n", "row 2, column 'tap': duplicate"),
        ("P0,0,0,1e6,1e3\nP1,30,0,1e6,1e3\n", "row 2, column 'cone_deg'"),
        ("P0,0,0,-1,1e3\n", "row 1, column 'full_scale_pa'"),
        ("P0,0,x,1e6,1e3\n", "row 1, column 'clock_deg'"),
    ],
)
def test_bad_layouts(tmp_path: Path, body: str, expect: str) -> None:
    p = tmp_path / "bad.csv"
    p.write_text("tap,cone_deg,clock_deg,full_scale_pa,noise_sigma_pa\n" + body)
    with pytest.raises(InputError, match=expect):
        read_layout(p)


def test_unknown_layout() -> None:
    with pytest.raises(InputError, match="no such layout"):
        load_layout("7tap")


def test_layout_is_immutable() -> None:
    lay = load_layout("5tap")
    with pytest.raises(ValueError, match="read-only"):
        lay.cone_rad[0] = 1.0
