"""The causal stream: the epochs of build_stream, settled only from what has arrived."""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.pipeline.ambient import shot_atmosphere
from cevkf.pipeline.batch_job import build_prior, instant_frames
from cevkf.pipeline.live_stream import CausalStream
from cevkf.pipeline.replay_job import ReplaySource
from cevkf.pipeline.stream_build import build_stream
from cevkf.shot.model import Shot


def _feed(shot: Shot, seed: int, warmup: int = 10**9) -> tuple[CausalStream, list[int]]:
    stream = CausalStream(shot, shot_atmosphere(shot), imu_warmup=warmup, mach_sigma=0.01)
    src = ReplaySource.of(shot)
    rng = np.random.default_rng(seed)
    t = src.t_first
    ready = []
    while not src.done:
        t += float(rng.uniform(0.0, 2e-3))
        src.feed(stream, t)
        ready.append(stream.update())
        # Nothing is ready that the data so far cannot settle.
        if stream.imu is not None and stream.n_ready:
            assert stream.ep_t.view[stream.n_ready - 1] < stream.imu.valid_until
    stream.finish()
    return stream, ready


def test_the_epochs_and_samples_of_build_stream(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    shot = faulty_shot
    sb = build_stream(shot, shot_atmosphere(shot))
    cs, _ = _feed(shot, seed=0)
    s = sb.stream
    assert cs.n_ready == cs.n_frames == s.n_epochs
    np.testing.assert_allclose(cs.ep_t.view, s.epoch_t_s, rtol=0, atol=1e-15)
    for got, want in (
        (cs.first, s.first),
        (cs.s_t, s.t_s),
        (cs.s_tap, s.tap),
        (cs.s_p, s.p_pa),
        (cs.s_ok, s.ok),
    ):
        assert np.array_equal(got.view, want)
    assert cs.imu is not None and s.imu is not None
    inp = cs.imu.inputs()
    assert np.array_equal(inp.seg_t, s.imu.seg_t) and np.array_equal(inp.seg_u, s.imu.seg_u)
    # Ambient and radar Mach: extrapolated from the fixes so far, close to batch's.
    np.testing.assert_allclose(cs.p_inf.view, s.p_inf_pa, rtol=2e-4)
    np.testing.assert_allclose(cs.sound.view, s.sound_speed_m_s, rtol=2e-5)
    prior, _ = build_prior(shot, sb.instants, shot_atmosphere(shot), {})
    has = np.isfinite(cs.mach_radar_sigma.view)
    assert has.any()
    np.testing.assert_allclose(cs.mach_radar.view[has], prior.x_mean[has, 0], atol=0.01)
    frame, t_frame = instant_frames(shot, sb.groups)
    assert np.array_equal(cs.frames(0, cs.n_frames), frame)
    np.testing.assert_allclose(cs.frame_start(frame), t_frame, rtol=0, atol=1e-12)


def test_the_same_rows_give_the_same_epochs_however_they_arrive(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    a, ready_a = _feed(faulty_shot, seed=1, warmup=128)
    b, ready_b = _feed(faulty_shot, seed=2, warmup=128)
    assert ready_a != ready_b  # the blocks differed
    for name in (
        "ep_t",
        "first",
        "s_t",
        "s_p",
        "s_ok",
        "p_inf",
        "sound",
        "mach_radar",
        "mach_radar_sigma",
    ):
        assert np.array_equal(getattr(a, name).view, getattr(b, name).view), name


def test_no_mach_prior_before_two_radar_fixes(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    import dataclasses

    r = faulty_shot.radar
    keep = r.t_s >= 0.1  # the record starts at 0.1 s: a fix then, the next at 0.15 s
    radar = dataclasses.replace(
        r, t_s=r.t_s[keep], position_m=r.position_m[keep], velocity_m_s=r.velocity_m_s[keep]
    )
    cs, _ = _feed(dataclasses.replace(faulty_shot, radar=radar), seed=3)
    fixes = cs.fix_t.view
    before = cs.ep_t.view < fixes[1]
    assert before.any() and np.all(np.isinf(cs.mach_radar_sigma.view[before]))
    assert np.all(np.isfinite(cs.mach_radar_sigma.view[~before]))


def test_taps_in_several_tables_are_refused(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    import dataclasses

    from cevkf.errors import InputError

    ch = dict(faulty_shot.channels)
    ch["P3"] = dataclasses.replace(ch["P3"], table="other")
    with pytest.raises(InputError, match="every tap channel in one table"):
        CausalStream(dataclasses.replace(faulty_shot, channels=ch), shot_atmosphere(faulty_shot))
