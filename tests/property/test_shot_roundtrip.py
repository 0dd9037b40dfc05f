"""Shot files are lossless for any finite values, in both formats."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cevkf.layouts import load_layout
from cevkf.shot.io import read_shot, write_shot
from cevkf.shot.model import Calibration, Channel, Shot, ShotMetadata

LAYOUT = load_layout("5tap")
finite = st.floats(
    allow_nan=False, allow_infinity=False, min_value=-1e300, max_value=1e300, width=64
)


def _shot(values: np.ndarray, t0: float, dt: float) -> Shot:
    n = values.shape[0]
    t = t0 + dt * np.arange(n)
    # Word j of a frame is sampled j / (n_words) of a frame after it starts (docs/shot_format.md).
    channels = {
        tap: Channel(tap, "pressure", t + dt * j / 8, values[:, j % values.shape[1]], tap=tap)
        for j, tap in enumerate(LAYOUT.tap_ids)
    }
    channels["gx"] = Channel("gx", "gyro", t, values[:, 0] * 1e-3, axis="x")
    cal = Calibration(np.ones(5), np.full(5, 0.01), np.zeros(5), np.full(5, 100.0))
    meta = ShotMetadata("prop", "recorded", LAYOUT, cal, {}, {}, {})
    return Shot(meta, channels)


@settings(max_examples=25, deadline=None)
@given(
    arrays(np.float64, st.tuples(st.integers(2, 30), st.just(2)), elements=finite),
    st.floats(min_value=0.0, max_value=10.0),
    st.floats(min_value=1e-6, max_value=1.0),
    st.sampled_from(["csv", "parquet"]),
)
def test_round_trip(values: np.ndarray, t0: float, dt: float, fmt: str) -> None:
    shot = _shot(values, t0, dt)
    with tempfile.TemporaryDirectory() as tmp:
        write_shot(shot, Path(tmp) / "s", fmt=fmt)
        back = read_shot(Path(tmp) / "s")
    for name, ch in shot.channels.items():
        np.testing.assert_array_equal(back.channels[name].t_s, ch.t_s)
        if ch.kind == "gyro":  # stored in deg/s: one rounding each way
            np.testing.assert_allclose(back.channels[name].values, ch.values, rtol=1e-15)
        else:
            np.testing.assert_array_equal(back.channels[name].values, ch.values)
