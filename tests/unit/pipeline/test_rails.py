"""Screening many channels at once gives the shot model's saturated / out-of-range answers."""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.pipeline.inputs.rails import Rails
from cevkf.shot.model import Channel


@pytest.mark.parametrize(
    ("lo", "hi", "res"),
    [
        (0.0, 1378614.3, 336.66),
        (-34.9, 34.9, float("nan")),
        (-np.inf, np.inf, float("nan")),
        (-2000.0, 2000.0, 0.5),
    ],
)
def test_rails_equal_the_channel_rules(lo: float, hi: float, res: float) -> None:
    rng = np.random.default_rng(0)
    span = 100.0 if not np.isfinite(hi - lo) else hi - lo
    base = np.array([lo, hi]) if np.isfinite(lo) else np.array([0.0, 1.0])
    near = base[rng.integers(0, 2, 4000)] + rng.normal(scale=0.01 * span, size=4000)
    v = np.concatenate([near, rng.uniform(-2 * span, 2 * span, 1000), [np.nan, np.inf]])
    ch = Channel(
        "x", "accel", np.arange(v.size, dtype=float), v, range_lo=lo, range_hi=hi, resolution=res
    )
    r = Rails.of([ch, ch])
    both = np.column_stack([v, v])
    assert np.array_equal(r.saturated(both)[:, 1], ch.saturated())
    assert np.array_equal(r.out_of_range(both)[:, 0], ch.out_of_range())
    if np.isfinite(lo):
        assert ch.saturated().any() and ch.out_of_range().any()
