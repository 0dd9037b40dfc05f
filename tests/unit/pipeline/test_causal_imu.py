"""Causal IMU inputs equal the batch builder's, whatever blocks the samples come in."""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.estimators.statespace import IMU_INPUTS
from cevkf.pipeline.inputs.imu_inputs import build_imu_inputs, robust_noise_sigma
from cevkf.pipeline.inputs.rails import Rails
from cevkf.pipeline.live.causal_imu import CausalImu, merge_unique
from cevkf.shot.model import Channel, Shot
from tests.unit.pipeline.conftest import with_lever_arm


def _channels(shot: Shot) -> list[Channel]:
    out = []
    for name in IMU_INPUTS:
        kind = "gyro" if name[0] == "g" else "accel"
        out.append(next(c for c in shot.channels_of(kind) if c.axis == name[1]))
    return out


def _feed(shot: Shot, warmup: int, seed: int, check_prefix: bool = False) -> CausalImu:
    chans = _channels(shot)
    r = np.asarray(shot.meta.vehicle.get("imu_position_m", (0.0, 0.0, 0.0)), dtype=float)
    imu = CausalImu(chans, r, warmup=warmup)
    rng = np.random.default_rng(seed)
    pos = [0] * 6
    snapshots = []
    while any(pos[c] < chans[c].t_s.shape[0] for c in range(6)):
        for c in range(6):
            k = int(rng.integers(0, 40))
            imu.add(c, chans[c].t_s[pos[c] : pos[c] + k], chans[c].values[pos[c] : pos[c] + k])
            pos[c] += k
        imu.update()
        if check_prefix and imu.n_segments:
            snapshots.append((imu.n_segments, imu.valid_until, imu.inputs()))
    imu.finish()
    if check_prefix:
        final = imu.inputs()
        for n, valid, inp in snapshots:
            # What was final then is final now: same boundaries, inputs and noise.
            assert np.array_equal(inp.seg_t[1:n], final.seg_t[1:n])
            assert np.array_equal(inp.seg_u, final.seg_u[:n])
            assert np.array_equal(inp.seg_q, final.seg_q[:n])
            assert final.seg_t[n] >= valid
    return imu


@pytest.mark.parametrize("lever", [False, True])
def test_equal_to_the_batch_builder_when_the_noise_is_known(faulty_shot, lever: bool) -> None:  # type: ignore[no-untyped-def]
    shot = with_lever_arm(faulty_shot) if lever else faulty_shot
    batch = build_imu_inputs(shot)
    assert batch is not None
    assert sum(r.spikes for r in batch.channels.values()) > 0  # the screening is exercised
    imu = _feed(shot, warmup=10**9, seed=1)  # the noise from the whole record, as batch
    got = imu.inputs()
    assert np.array_equal(got.seg_t, batch.inputs.seg_t)
    assert np.array_equal(got.seg_u, batch.inputs.seg_u)
    assert np.array_equal(got.seg_q, batch.inputs.seg_q)
    for name, rep in imu.reports().items():
        b = batch.channels[name]
        assert (rep.sigma, rep.spikes, rep.saturated) == (b.sigma, b.spikes, b.saturated)


@pytest.mark.parametrize("lever", [False, True])
def test_what_is_settled_never_changes(faulty_shot, lever: bool) -> None:  # type: ignore[no-untyped-def]
    shot = with_lever_arm(faulty_shot) if lever else faulty_shot
    imu = _feed(shot, warmup=64, seed=2, check_prefix=True)
    assert imu.n_segments > 1000


def test_blocks_do_not_matter(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    a = _feed(faulty_shot, warmup=128, seed=3).inputs()
    b = _feed(faulty_shot, warmup=128, seed=4).inputs()
    assert np.array_equal(a.seg_t, b.seg_t) and np.array_equal(a.seg_u, b.seg_u)
    assert np.array_equal(a.seg_q, b.seg_q)


def test_the_noise_comes_from_the_first_samples(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    imu = _feed(faulty_shot, warmup=200, seed=5)
    for st in imu.states:
        v = st.v.view[:200]
        clean = ~st.sat.view[:200] & ~st.bad.view[:200]
        assert st.sigma == robust_noise_sigma(v[clean])
        assert st.dt == float(np.median(np.diff(st.t.view[:200])))


def test_nothing_is_settled_before_the_warm_up(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    chans = _channels(faulty_shot)
    imu = CausalImu(chans, np.zeros(3), warmup=100)
    for c in range(6):
        imu.add(c, chans[c].t_s[:99], chans[c].values[:99])
    imu.update()
    assert imu.n_segments == 0 and imu.valid_until == -np.inf
    for c in range(6):
        imu.add(c, chans[c].t_s[99:120], chans[c].values[99:120])
    imu.update()
    assert imu.n_segments > 0
    # Settled up to about two samples of the slowest channel before the newest.
    newest = min(float(chans[c].t_s[119]) for c in range(6))
    assert newest - 3.5 / 11500 < imu.valid_until <= newest


def test_the_compiled_sample_flags_follow_the_rails(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    chans = _channels(faulty_shot)
    imu = CausalImu(chans, np.zeros(3))
    rng = np.random.default_rng(5)
    rows = 500
    t = np.sort(rng.uniform(0.0, 1.0, rows))
    vals = np.empty((rows, 6))
    for c, ch in enumerate(chans):
        lo, hi = ch.range_lo, ch.range_hi
        v = rng.uniform(lo - 0.01 * (hi - lo), hi + 0.01 * (hi - lo), rows)
        v[::7] = lo
        v[1::7] = hi + 0.5 * ch.range_tolerance
        v[2::11] = np.nan
        v[3::13] = -np.inf
        vals[:, c] = v
    # Columns of a wider table, in another order.
    cols = [5, 3, 1, 0, 2, 4]
    t_tab = np.repeat(t[:, None], 7, axis=1)
    v_tab = np.zeros((rows, 7))
    v_tab[:, cols] = vals
    imu.add_columns(list(range(6)), cols, t_tab, v_tab)
    rails = Rails.of(chans)
    bad = rails.out_of_range(vals) | ~np.isfinite(vals)
    sat = rails.saturated(vals) & ~bad
    for c, st in enumerate(imu.states):
        np.testing.assert_array_equal(st.t.view, t)
        np.testing.assert_array_equal(st.v.view, vals[:, c])
        np.testing.assert_array_equal(st.bad.view, bad[:, c])
        np.testing.assert_array_equal(st.sat.view, sat[:, c])
    assert bad.any() and sat.any()


def test_the_cut_merge_is_np_unique() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        parts = tuple(
            np.sort(rng.integers(0, 50, rng.integers(0, 30)).astype(float) * 0.1) for _ in range(6)
        )
        hi = np.array([rng.integers(0, p.size + 1) for p in parts], dtype=np.int64)
        lo = np.array([rng.integers(0, h + 1) for h in hi], dtype=np.int64)
        out = np.empty(200)
        n = merge_unique(parts, lo, hi, out)
        want = np.unique(np.concatenate([p[a:b] for p, a, b in zip(parts, lo, hi, strict=True)]))
        np.testing.assert_array_equal(out[:n], want)


def _by_time(chans: list[Channel], dt: float = 1e-3):  # type: ignore[no-untyped-def]
    """Every channel's samples in windows of ``dt`` of shot time, as a live stream has them."""
    t0 = min(float(c.t_s[0]) for c in chans)
    t1 = max(float(c.t_s[-1]) for c in chans)
    for lo in np.arange(t0, t1 + dt, dt):
        yield [(c.t_s >= lo) & (c.t_s < lo + dt) for c in chans]


AFTER_S = 5e-3  # dead after 5 ms (the live stream's 50 ms would outlast this short shot)


@pytest.mark.parametrize("how", ["silent", "not finite"])
def test_a_dead_channel_is_declared_and_no_longer_holds_the_others_back(
    faulty_shot, how: str
) -> None:  # type: ignore[no-untyped-def]
    """The z gyro stops half-way (no samples, or only non-finite values): the inputs go on
    being settled behind the other channels, gz held at its last kept value with a
    saturated sample's noise from the declared instant on, the others' inputs as they
    are with gz alive; reported with its time."""
    import cevkf.pipeline.inputs.imu_inputs as imu_inputs
    import cevkf.pipeline.live.causal_imu as causal_imu

    chans = _channels(faulty_shot)
    t_mid = float(np.median(chans[2].t_s))
    r = np.zeros(3)
    alive = CausalImu(chans, r, warmup=64, dead_after_s=AFTER_S)
    dead = CausalImu(chans, r, warmup=64, dead_after_s=AFTER_S)
    for sel in _by_time(chans):
        for c in range(6):
            t, v = chans[c].t_s[sel[c]], chans[c].values[sel[c]]
            alive.add(c, t, v)
            if c == 2:
                late = t > t_mid
                if how == "silent":
                    t, v = t[~late], v[~late]
                else:
                    v = np.where(late, np.nan, v)
            dead.add(c, t, v)
        alive.update()
        dead.update()
    t_end = min(float(c.t_s[-1]) for c in chans)
    assert not alive.dead
    assert [d[0] for d in dead.dead] == ["gz"] and dead.dead[0][2] is None
    t_dead = dead.dead[0][1]
    st = dead.states[2]
    bound = max(imu_inputs.DEAD_SAMPLES * st.dt, AFTER_S)
    last_kept = float(st.kept_t.view[-2])
    assert last_kept <= t_mid and t_dead == pytest.approx(last_kept + bound)
    # Not held back: settled to within a millisecond of where the alive one is.
    assert dead.valid_until > alive.valid_until - 1e-3 > t_end - 3e-3
    got = dead.inputs()
    ref = alive.inputs()
    seg = np.searchsorted(got.seg_t, 0.5 * (last_kept + t_dead), side="right") - 1
    after = np.arange(seg + 1, got.seg_u.shape[0])
    assert after.size > 10
    assert np.all(got.seg_u[after, 2] == st.kept_v.view[-1])
    assert np.allclose(got.seg_q[after, 2], st.sat_sigma**2 * causal_imu.DEAD_NOISE_S)
    # The other inputs where both are settled: the same.
    m = min(ref.seg_u.shape[0], got.seg_u.shape[0])
    common = np.intersect1d(ref.seg_t[1:m], got.seg_t[1:m])
    ia = np.searchsorted(ref.seg_t, common, side="right") - 1
    ib = np.searchsorted(got.seg_t, common, side="right") - 1
    others = [0, 1, 3, 4, 5]
    assert np.array_equal(ref.seg_u[ia][:, others], got.seg_u[ib][:, others])


def test_a_channel_that_comes_back_is_alive_again(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    chans = _channels(faulty_shot)
    t = chans[2].t_s
    gap = (t > np.quantile(t, 0.3)) & (t < np.quantile(t, 0.6))
    imu = CausalImu(chans, np.zeros(3), warmup=64, dead_after_s=AFTER_S)
    for sel in _by_time(chans):
        for c in range(6):
            keep = sel[c] & ~gap if c == 2 else sel[c]
            imu.add(c, chans[c].t_s[keep], chans[c].values[keep])
        imu.update()
    ((name, t0, t1),) = imu.dead
    assert name == "gz" and t1 is not None and t0 < t1 <= float(t[~gap & (t > t0)][0]) + 1e-3
    assert imu.states[2].dead_since is None
    imu.finish()
    assert np.all(np.diff(imu.inputs().seg_t) > 0)


def _with_dead_gz(shot: Shot, after_s: float) -> Shot:
    """The shot with its z gyro beyond its physical limit (bad data) ``after_s`` in."""
    import dataclasses

    ch = next(c for c in shot.channels.values() if c.kind == "gyro" and c.axis == "z")
    v = np.where(ch.t_s > ch.t_s[0] + after_s, 1e9, ch.values)
    chans = {**shot.channels, ch.name: dataclasses.replace(ch, values=v)}
    return dataclasses.replace(shot, channels=chans)


def test_offline_a_dead_input_makes_the_stream_pressure_only(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    """Offline, the same bound: an input silent for longer (while the others go on) is
    dead, the stream is built without the IMU and says why; with --imu it is bad input;
    the lost frames of the shot (every channel silent at once) are no dead input."""
    from cevkf.errors import InputError
    from cevkf.pipeline.inputs.ambient import shot_atmosphere
    from cevkf.pipeline.inputs.imu_inputs import build_imu_inputs
    from cevkf.pipeline.inputs.stream_build import build_stream

    ok = build_imu_inputs(faulty_shot)
    assert ok is not None and ok.dead == []
    shot = _with_dead_gz(faulty_shot, 0.004)
    imu = build_imu_inputs(shot)
    assert imu is not None and [d[0] for d in imu.dead] == ["gz"]
    atm = shot_atmosphere(shot)
    build = build_stream(shot, atm)
    assert build.imu is None and build.stream.imu is None
    assert any("gz from t" in n and "pressure-only" in n for n in build.notes)
    with pytest.raises(InputError, match="--imu: IMU inputs without a usable sample"):
        build_stream(shot, atm, require_imu=True)
