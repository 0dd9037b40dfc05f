"""Preprocessing a simulated shot: repaired gyro spans against the unclipped record."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cevkf.errors import InputError
from cevkf.pipeline.recorded.preprocess import PreprocessOptions, preprocess_shot
from cevkf.shot.model import Shot


def _clip(shot: Shot, names: tuple[str, ...], frac: float) -> Shot:
    chans = dict(shot.channels)
    for n in names:
        c = chans[n]
        x = frac * float(np.abs(c.values).max())
        chans[n] = dataclasses.replace(c, values=np.clip(c.values, -x, x), range_lo=-x, range_hi=x)
    return dataclasses.replace(shot, channels=chans)


def test_repaired_gyro_spans_close_to_the_unclipped_record(short_sim) -> None:  # type: ignore[no-untyped-def]
    shot = short_sim.shot
    clipped = _clip(shot, ("gy", "gz"), 0.97)
    ref = preprocess_shot(shot)
    got = preprocess_shot(clipped)
    rec = got.record["channels"]
    for n in ("gy", "gz"):
        assert rec[n]["saturated"] > 0 and rec[n]["repaired_spans"] >= 1
        rep = got.repaired[n]
        assert rep.any()
        truth = np.interp(got.t_s, ref.t_s, ref.values[n])
        err = np.abs(got.values[n] - truth)[rep]
        depth = np.abs(truth[rep]) - 0.97 * float(np.abs(shot.channels[n].values).max())
        # the parabola recovers most of what the rail cut off
        assert err.max() < 0.5 * max(depth.max(), 1e-3) + np.radians(2.0)
    off = preprocess_shot(clipped, PreprocessOptions(repair_kinds=()))
    assert off.record["channels"]["gy"]["repaired_spans"] == 0
    assert off.record["options"]["repair_kinds"] == ()


def test_record_says_what_was_done(short_sim) -> None:  # type: ignore[no-untyped-def]
    opts = PreprocessOptions(running_mean_s=0.0, decimate=3, outlier_sigma=0.0)
    got = preprocess_shot(short_sim.shot, opts)
    rec = got.record
    assert rec["options"]["decimate"] == 3
    assert rec["channels"]["P0"]["running_mean_samples"] == 1
    frame = short_sim.shot.meta.telemetry["frame_rate_hz"]
    assert rec["rate_hz"] == pytest.approx(frame / 3, rel=1e-6)
    # without smoothing, values on the grid are interpolated samples: bounded by the samples
    ch = short_sim.shot.channels["P0"]
    assert got.values["P0"].min() >= ch.values.min() and got.values["P0"].max() <= ch.values.max()
    np.testing.assert_allclose(got.vector("gyro")[:, 1], got.values["gy"])


def test_dropouts_are_marked_bridged(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    got = preprocess_shot(faulty_shot, PreprocessOptions(outlier_sigma=8.0))
    t_frames = faulty_shot.channels["P0"].t_s
    dt = float(np.median(np.diff(t_frames)))
    gaps = np.diff(t_frames) > 1.5 * dt
    assert got.bridged["P0"].sum() >= gaps.sum()
    assert sum(r["outliers"] for r in got.record["channels"].values()) > 0


def test_a_dead_channel_is_an_input_error(short_sim) -> None:  # type: ignore[no-untyped-def]
    shot = short_sim.shot
    c = shot.channels["gx"]
    dead = dataclasses.replace(
        c, values=np.full_like(c.values, 1.0), range_lo=-1.0, range_hi=1.0, resolution=0.01
    )
    with pytest.raises(InputError, match="gx"):
        preprocess_shot(dataclasses.replace(shot, channels={**shot.channels, "gx": dead}))
