"""The causal stream: the epochs of build_stream, settled only from what has arrived."""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.pipeline.inputs.ambient import shot_atmosphere
from cevkf.pipeline.inputs.rails import Rails
from cevkf.pipeline.inputs.stream_build import build_stream
from cevkf.pipeline.live.live_stream import CausalStream, frame_samples
from cevkf.pipeline.live.replay_job import ReplaySource
from cevkf.pipeline.models.priors import build_prior
from cevkf.pipeline.offline.batch_job import instant_frames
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


def _frames_numpy(times: np.ndarray, values: np.ndarray, rails: Rails) -> tuple[np.ndarray, ...]:
    """The epochs and samples of tap rows, vectorised (what the compiled loop replaced)."""
    kk, n = times.shape
    usable = np.isfinite(values) & ~(rails.saturated(values) | rails.out_of_range(values))
    y = np.where(usable, values, 0.0)
    within = np.argsort(times, axis=1, kind="stable")
    rows = np.arange(kk)[:, None]
    ep = times[:, 0].copy()
    for j in range(1, n):
        ep += times[:, j]
    return (
        ep / n,
        times[:, 0].copy(),
        n * np.arange(1, kk + 1),
        times[rows, within].reshape(-1),
        within.reshape(-1),
        y[rows, within].reshape(-1),
        usable[rows, within].reshape(-1),
    )


def test_the_compiled_frames_equal_the_vectorised_ones() -> None:
    rng = np.random.default_rng(3)
    kk, n, extra = 400, 9, 3
    lo = rng.uniform(-2e4, 0.0, n)
    hi = lo + rng.uniform(1e5, 2e5, n)
    limit = np.full(n, 1e9)
    limit[7] = 0.5 * (lo[7] + hi[7])  # a physical bound inside the rails: its upper half is bad
    rails = Rails(lo, hi, np.full(n, 5.0), 1e-9 * (hi - lo), limit)
    times = np.sort(rng.uniform(0.0, 1e-3, (kk, n)), axis=1)[:, rng.permutation(n)]
    times[::7, 3] = times[::7, 5]  # ties keep the tap order
    times[::11, 2] = np.nan  # NaN sorts last
    values = rng.uniform(lo - 10.0, hi + 10.0, (kk, n))
    values[::5, 1] = lo[1]
    values[::6, 4] = hi[4] + 2.0
    values[::9, 6] = hi[6] + 50.0
    values[::13, 0] = np.nan
    values[::17, 8] = np.inf
    # The taps are columns of a wider table.
    cols = np.array([2 * j + 1 for j in range(n)], dtype=np.int64)
    t_tab = np.zeros((kk, 2 * n + extra))
    v_tab = np.zeros((kk, 2 * n + extra))
    t_tab[:, cols] = times
    v_tab[:, cols] = values
    ns = kk * n
    i64 = np.int64
    out = (np.empty(kk), np.empty(kk), np.empty(kk, dtype=i64), np.empty(ns),
           np.empty(ns, dtype=i64), np.empty(ns), np.empty(ns, dtype=bool))  # fmt: skip
    frame_samples(t_tab, v_tab, cols, (rails.lo, rails.hi, rails.tol, rails.eps, limit), 0, *out)
    want = _frames_numpy(times, values, rails)
    for got, ref in zip(out, want, strict=True):
        np.testing.assert_array_equal(got, ref)
    assert (~out[6]).sum() > kk // 2  # unusable samples of every kind occur
