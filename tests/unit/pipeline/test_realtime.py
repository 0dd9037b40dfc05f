"""The realtime driver: blocks through the Stepper equal one filter pass; degraded mode."""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import json
import math

import numpy as np
import pytest

from cevkf.core.modelerror import DEFAULT_SHAPES, shape_names
from cevkf.estimators.batch import Prior
from cevkf.estimators.sequential import flight_estimate, run_filter
from cevkf.estimators.stream import SampleStream
from cevkf.pipeline.live.estimate_writer import EstimateWriter, format_for
from cevkf.pipeline.live.live_stream import CausalStream
from cevkf.pipeline.live.realtime import RealtimeEstimator, RealtimeOptions
from cevkf.pipeline.live.replay_job import ReplaySource, make_stream, replay


def _processed_stream(cs: CausalStream, idx: np.ndarray) -> SampleStream:
    """The stream of the epochs ``idx`` only, built here from the causal stream's arrays."""
    first = cs.first.view
    sl = [np.arange(first[k], first[k + 1]) for k in idx]
    counts = [s.size for s in sl]
    s = np.concatenate(sl)
    assert cs.imu is not None
    return SampleStream(
        cs.ep_t.view[idx],
        np.concatenate([[0], np.cumsum(counts)]),
        cs.p_inf.view[idx],
        cs.sound.view[idx],
        cs.s_t.view[s],
        cs.s_tap.view[s],
        cs.s_p.view[s],
        cs.s_ok.view[s],
        cs.imu.inputs(),
    )


@pytest.mark.parametrize(("method", "step"), [("ekf", 1), ("ekf", 3), ("ukf", 1), ("ukf", 2)])
def test_replay_in_blocks_equals_one_filter_pass(faulty_shot, method: str, step: int) -> None:  # type: ignore[no-untyped-def]
    opts = RealtimeOptions(method=method, frame_step=step, output_rate_hz=0.0, max_block_frames=7)
    rows: list[dict] = []  # type: ignore[type-arg]
    held: list[RealtimeEstimator] = []
    rep = replay(
        faulty_shot,
        opts,
        emit=rows.append,
        imu_warmup=128,
        chunk_s=1.3e-3,
        on_estimator=held.append,
    )
    est = held[0]
    cs = est.stream
    assert est.model is not None
    idx = np.flatnonzero(cs.frames(0, cs.n_frames) % step == 0)
    stream = _processed_stream(cs, idx)
    kk = idx.size
    x_mean = np.column_stack([cs.mach_radar.view[idx], np.zeros(kk), np.zeros(kk)])
    x_sigma = np.column_stack(
        [cs.mach_radar_sigma.view[idx], np.full(kk, np.inf), np.full(kk, np.inf)]
    )
    prior = Prior(x_mean, x_sigma, est.g_mean, est.g_sigma)
    ref = run_filter(est.model, stream, prior, method=method)
    fe = flight_estimate(est.model.state, stream, ref.x, ref.lead_covariances())
    assert len(rows) == kk == rep["epochs_processed"]
    got = np.array([[r["mach"], r["alpha_deg"], r["beta_deg"], r["mach_sigma"]] for r in rows])
    want = np.column_stack(
        [fe.x[:, 0], np.degrees(fe.x[:, 1]), np.degrees(fe.x[:, 2]), fe.sigma[:, 0]]
    )
    assert np.array_equal(got, want)  # bit for bit
    lay = est.model.state
    cal, n = lay.cal, lay.n_taps
    tap = cs.layout.tap_ids[4]
    assert np.array_equal([r[f"scale_{tap}"] for r in rows], ref.x[:, cal + 4])
    assert np.array_equal([r[f"bias_{tap}_pa"] for r in rows], ref.x[:, cal + n + 4])
    # The pressure model's epsilon and the shape terms (the nose level among them) are
    # estimated in flight by default, and reported at the end.
    assert lay.n_eps >= 2 and lay.n_shapes == DEFAULT_SHAPES and lay.n_shape_knots >= 1
    assert cal == lay.lead + lay.n_eps + lay.n_shape_terms
    me = rep["model_error"]
    assert me["parameters"] == [f"fads_epsilon_{b}" for b in range(lay.n_eps)] + list(
        shape_names(DEFAULT_SHAPES, lay.n_shape_knots)
    )
    assert np.array_equal(me["estimate"], ref.x[-1, lay.lead : cal])
    sig = np.sqrt(np.diag(ref.covariance(kk - 1))[lay.lead : cal])
    assert np.array_equal(me["sigma"], sig)
    # Every pressure sample is accounted for once.
    n_frame = np.diff(cs.first.view)
    skipped = int(n_frame[np.setdiff1d(np.arange(cs.n_frames), idx)].sum())
    assert rep["samples_skipped"] == skipped
    assert rep["samples_used"] + rep["samples_gated"] + rep["samples_unusable"] == stream.n_samples
    assert rep["pressure_samples"] == cs.s_t.view.size
    assert all(r["frame"] % step == 0 and r["frame_step"] == step for r in rows)


def test_the_model_knots_span_the_flight_from_its_start(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    """The causal knots run from the true Mach at the start (read off truth) down to half."""
    rep = replay(faulty_shot, RealtimeOptions(output_rate_hz=0.0), imu_warmup=128)
    me = rep["model_error"]
    eps = [k for k, name in enumerate(me["parameters"]) if name.startswith("fads_epsilon_")]
    knots = np.array(me["mach"])[eps]
    truth = faulty_shot.truth
    assert truth is not None
    m0 = float(truth.mach[0])
    assert abs(knots[-1] - (m0 + 0.05)) < 0.03  # nose tap read with the nominal calibration
    assert abs(knots[0] - (0.5 * m0 - 0.05)) < 0.03
    assert np.all(np.diff(knots) <= 0.3 + 1e-12) and knots.size >= 2
    off = replay(faulty_shot, RealtimeOptions(model_cal=False), imu_warmup=128)
    assert off["model_error"] is None
    eps_only = replay(faulty_shot, RealtimeOptions(output_rate_hz=0.0, shapes=0), imu_warmup=128)
    assert eps_only["model_error"]["parameters"] == [f"fads_epsilon_{b}" for b in range(knots.size)]


def test_the_output_rate_decimates(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    rows: list[dict] = []  # type: ignore[type-arg]
    replay(faulty_shot, RealtimeOptions(output_rate_hz=500.0), emit=rows.append, imu_warmup=128)
    t = np.array([r["t_s"] for r in rows])
    bins = np.floor(t * 500.0)
    assert np.all(np.diff(bins) >= 1)  # one per 2 ms period at most
    assert 0.9 * 0.06 * 500 < len(rows) <= 0.06 * 500 + 1


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_the_frame_step_follows_the_load(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    """A loop with 0.2 of other work and a filter costing ``c`` frame periods per epoch."""
    clock = _Clock()
    opts = RealtimeOptions(adaptive=True, speed=1.0, max_frame_step=64, util_tau_s=0.03, hold_s=0.1)
    est = RealtimeEstimator(make_stream(faulty_shot, opts), opts, clock=clock)
    est._epochs_costed = 100
    period = 1.0 / 11500.0
    tick = 5e-3

    def run(c: float, seconds: float) -> None:
        est._cost_per_epoch = c * period
        for _ in range(round(seconds / tick)):
            clock.t += tick
            filt = min(c / est.step, 1.0)
            est._filter_since = filt * tick
            est.note_load(min(0.2 + filt, 1.0) * tick, tick)

    run(2.0, 0.2)  # the UKF at full rate: twice too slow
    assert est.step == 4  # straight to the step predicted at 0.2 + 2/4 = 0.7
    run(2.0, 0.5)
    assert est.step == 4  # between the thresholds nothing changes
    run(0.2, 0.5)  # the load falls: halved, one step per hold_s at most
    assert est.step == 1
    assert [(c.old, c.new) for c in est.changes] == [(1, 4), (4, 2), (2, 1)]
    walls = [c.wall_s for c in est.changes]
    assert all(b - a >= 0.1 - 1e-9 for a, b in itertools.pairwise(walls[1:]))
    run(500.0, 0.3)  # hopeless: the largest step, and it says so
    assert est.step == 64
    assert any("even at frame step 64" in w for w in est.warnings)


@pytest.mark.parametrize(
    ("cost_periods", "adaptive", "want"), [(3.1, True, 8), (0.3, True, 1), (3.1, False, 1)]
)
def test_the_first_step_comes_from_the_warm_up_cost(  # type: ignore[no-untyped-def]
    faulty_shot, cost_periods: float, adaptive: bool, want: int
) -> None:
    """0.25 of other work plus ``c`` frame periods per epoch at one epoch per M frames:
    the smallest power of two M with 0.25 + c / M <= 0.7 (3.1: the UKF at full rate, 8)."""
    period = 1.0 / 11500.0
    opts = RealtimeOptions(
        adaptive=adaptive, speed=1.0, cost_per_epoch_s=cost_periods * period, output_rate_hz=0.0
    )
    est = RealtimeEstimator(make_stream(faulty_shot, opts), opts)
    src = ReplaySource.of(faulty_shot)
    src.feed(est.stream, math.inf)
    est.stream.finish()
    est.process()
    assert est.step_initial == want
    rows = est.report(1.0, 1.0)
    assert rows["frame_step_initial"] == want
    assert est.epochs_processed == int(
        np.sum(est.stream.frames(0, est.stream.n_frames) % want == 0)
    )


def test_one_slow_block_counts_twice_its_cost_at_most(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    """A block interrupted for 20 times its cost moves the cost per epoch to twice, not 20x."""
    clock = _Clock()
    c0 = 0.4 / 11500.0
    opts = RealtimeOptions(adaptive=True, speed=1.0, cost_per_epoch_s=c0, max_block_frames=64)
    est = RealtimeEstimator(make_stream(faulty_shot, opts), opts, clock=clock)
    src = ReplaySource.of(faulty_shot)
    src.feed(est.stream, math.inf)
    est.stream.finish()
    seen: list[float] = []

    def advance(sel, frames, first_block):  # type: ignore[no-untyped-def]
        # No filter: the clock says what each block cost; the third block is interrupted.
        seen.append(est.cost_per_epoch)
        clock.t += (20.0 if len(seen) == 3 else 1.0) * c0 * sel.size

    est.stepper = object()  # type: ignore[assignment]  # started: every block is costed
    est._advance = advance  # type: ignore[method-assign]
    est.process()
    seen.append(est.cost_per_epoch)
    assert len(seen) > 6 and seen[0] == c0
    assert max(seen) == pytest.approx(2.0 * c0)  # the interrupted block, clipped
    assert seen[-1] == pytest.approx(c0, rel=0.05)  # and the blocks after it bring it back


def test_without_adaptation_the_step_stays(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    clock = _Clock()
    opts = RealtimeOptions(adaptive=False, speed=1.0, frame_step=4)
    est = RealtimeEstimator(make_stream(faulty_shot, opts), opts, clock=clock)
    est.caught_up = True
    for _ in range(200):
        clock.t += 2e-3
        est.note_load(2e-3, 2e-3)
    assert est.step == 4 and est.utilisation == pytest.approx(1.0)


def test_estimate_writer_formats() -> None:
    row = {"t_s": 0.1, "frame": 3, "mach": float("nan"), "age_ms": None}
    buf = io.StringIO()
    w = EstimateWriter(buf, "jsonl", list(row))
    w.write(row)
    assert json.loads(buf.getvalue()) == {"t_s": 0.1, "frame": 3, "mach": None, "age_ms": None}
    buf = io.StringIO()
    w = EstimateWriter(buf, "csv", list(row))
    w.write(row)
    assert buf.getvalue() == "t_s,frame,mach,age_ms\n0.1,3,,\n"
    assert format_for("-", None) == "jsonl" and format_for("a.CSV", None) == "csv"
    assert format_for("a.ndjson", None) == "jsonl" and format_for("a.txt", "csv") == "csv"
    with pytest.raises(ValueError, match="--format"):
        format_for("a.txt", None)


def test_estimate_writer_writes_a_value_alike_on_either_path() -> None:
    # The fast template and the value-by-value path (taken when a row holds a non-finite
    # number or another type) write the same text for the same value.
    cols = ["a", "b", "c", "d"]
    for fmt in ("jsonl", "csv"):
        buf = io.StringIO()
        w = EstimateWriter(buf, fmt, cols)
        w.write({"a": 2.0, "b": -0.0, "c": 123456789012.0, "d": 0.5})
        w.write({"a": 2.0, "b": -0.0, "c": 123456789012.0, "d": float("nan")})
        w.write({"a": 2.0, "b": -0.0, "c": 123456789012.0, "d": 10**400})
        lines = buf.getvalue().splitlines()[(1 if fmt == "csv" else 0) :]
        sep = ", " if fmt == "jsonl" else ","
        heads = [ln.rsplit(sep, 1)[0] for ln in lines]
        assert heads[0] == heads[1] == heads[2], heads
        if fmt == "jsonl":
            assert json.loads(lines[2])["d"] == 10**400


def test_estimate_writer_template_equals_the_general_path() -> None:
    # The cached %-template of a line must write what json / the CSV rules write of the
    # same row rounded to 12 digits, whatever the types and however odd the names.
    rng = np.random.default_rng(7)
    cols = ["t_s", "frame", "age_ms", "odd %d name", 'quote"d'] + [f"x{i}" for i in range(30)]
    for fmt in ("jsonl", "csv"):
        buf = io.StringIO()
        w = EstimateWriter(buf, fmt, cols)
        rows = []
        for r in range(40):
            row: dict = {c: float(rng.normal() * 10.0 ** rng.integers(-9, 9)) for c in cols}  # type: ignore[type-arg]
            row["frame"] = int(rng.integers(0, 10**9))
            row["age_ms"] = None if r % 2 else 1.5
            if r % 7 == 3:
                row["x4"] = float("inf")
            rows.append(row)
            w.write(row)
        lines = buf.getvalue().splitlines()[(1 if fmt == "csv" else 0) :]
        assert len(lines) == len(rows)
        for line, row in zip(lines, rows, strict=True):
            want = {
                c: None
                if v is None or not np.isfinite(v)
                else (v if isinstance(v, int) else float(f"{v:.12g}"))
                for c, v in row.items()
            }
            if fmt == "jsonl":
                assert json.loads(line) == want
            else:
                fields = next(csv.reader([line]))
                got = {
                    c: None if f == "" else int(f) if isinstance(want[c], int) else float(f)
                    for c, f in zip(cols, fields, strict=True)
                }
                assert got == want


def test_tap_noise_scale_scales_the_filters_tap_variance(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    models = []
    for scale in (1.0, 4.0):
        held: list[RealtimeEstimator] = []
        opts = RealtimeOptions(output_rate_hz=0.0, tap_noise_scale=scale)
        replay(faulty_shot, opts, imu_warmup=128, on_estimator=held.append)
        assert held[0].model is not None
        models.append(held[0].model)
    np.testing.assert_allclose(models[1].r_var, 4.0 * models[0].r_var, rtol=1e-12)


def test_an_unstartable_first_frame_is_skipped(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    # The first frame's taps all at a rail: the filter starts at the next frame.
    ch = dict(faulty_shot.channels)
    for tap in faulty_shot.meta.layout.tap_ids:
        c = ch[tap]
        v = c.values.copy()
        v[0] = c.range_hi
        ch[tap] = dataclasses.replace(c, values=v)
    shot = dataclasses.replace(faulty_shot, channels=ch)
    rows: list[dict] = []  # type: ignore[type-arg]
    rep = replay(shot, RealtimeOptions(output_rate_hz=0.0), emit=rows.append, imu_warmup=128)
    assert rep["start_frames_skipped"] == 1 and rows[0]["frame"] == 1
    assert "fewer than 3 usable taps" in rep["warnings"][0]


def test_the_report_tallies_the_innovations_of_every_epoch(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    # Every epoch's row carries its NIS sum and taps used: the report's NIS / dof and share
    # of epochs inside their chi-square 95 % bounds (scipy's quantiles) are theirs.
    from scipy.stats import chi2

    rows: list[dict] = []  # type: ignore[type-arg]
    rep = replay(faulty_shot, RealtimeOptions(output_rate_hz=0.0), emit=rows.append,
                 imu_warmup=128)  # fmt: skip
    m = np.array([r["taps_used"] for r in rows])
    nis = np.array([r["nis"] for r in rows], dtype=float)
    use = m > 0
    assert rep["nis"]["epochs"] == int(use.sum()) == rep["epochs_processed"]
    assert rep["nis"]["nis_per_dof"] == pytest.approx(nis[use].sum() / m[use].sum(), rel=1e-12)
    inside = (nis[use] >= chi2.ppf(0.025, m[use])) & (nis[use] <= chi2.ppf(0.975, m[use]))
    assert rep["nis"]["fraction_of_epochs_in_95_bounds"] == pytest.approx(inside.mean())
    lo, hi = rep["nis_allowed"]["nis_per_dof_interval"]
    dof = int(m[use].sum())
    assert lo < chi2.ppf(0.025, dof) / dof and hi > chi2.ppf(0.975, dof) / dof


def test_innovations_outside_their_band_are_warned(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    # A filter told the taps are 5x noisier than they are: NIS / dof far below its band.
    rep = replay(faulty_shot, RealtimeOptions(tap_noise_scale=5.0), imu_warmup=128)
    lo, _hi = rep["nis_allowed"]["nis_per_dof_interval"]
    ratio = rep["nis"]["nis_per_dof"]
    assert ratio < lo
    assert any(f"NIS / dof over the shot is {ratio:.3f}, below" in w for w in rep["warnings"])
    # Told they are 5x quieter: this short shot's static error allows NIS / dof up to ~27
    # (its shape is 24x the white noise's variance), but few epochs keep their NIS in bounds.
    rep = replay(faulty_shot, RealtimeOptions(tap_noise_scale=0.2), imu_warmup=128)
    frac = rep["nis"]["fraction_of_epochs_in_95_bounds"]
    assert frac < 0.5
    assert any(f"only {frac:.0%} of the instants" in w for w in rep["warnings"])
    # At the shot's own noise, neither.
    rep = replay(faulty_shot, RealtimeOptions(), imu_warmup=128)
    assert not any("NIS" in w for w in rep["warnings"])


def test_rows_whose_times_run_backwards_are_dropped_as_if_never_received(
    faulty_shot, monkeypatch
) -> None:  # type: ignore[no-untyped-def]
    # A tenth of the rows of every table arrive with times 0.3 s too early (a corrupted
    # or foreign sender): the reception goes on, says how many it dropped, and estimates
    # exactly what it estimates when those rows never arrive.
    import cevkf.pipeline.live.replay_job as replay_job
    from cevkf.pipeline.live.live_stream import RADAR, TableRows, in_time_order, shot_rows

    rows = shot_rows(faulty_shot)
    rng = np.random.default_rng(11)
    bad = {k: rng.random(r.t_s.shape[0]) < 0.1 for k, r in rows.items() if k != RADAR}
    for k in bad:
        bad[k][0] = False  # the first row of each table is good (else none is "before")
    shifted = {
        k: r
        if k not in bad
        else TableRows(r.name, np.where(bad[k][:, None], r.t_s - 0.3, r.t_s), r.values, r.arrival_s)
        for k, r in rows.items()
    }
    without = {
        k: r
        if k not in bad
        else TableRows(r.name, r.t_s[~bad[k]], r.values[~bad[k]], r.arrival_s[~bad[k]])
        for k, r in rows.items()
    }
    out = []
    for table_rows in (shifted, without):
        monkeypatch.setattr(replay_job, "shot_rows", lambda shot, tr=table_rows: tr)
        emitted: list[dict] = []  # type: ignore[type-arg]
        rep = replay(faulty_shot, RealtimeOptions(output_rate_hz=0.0), emit=emitted.append,
                     imu_warmup=128)  # fmt: skip
        out.append((rep, emitted))
    (rep_s, rows_s), (rep_w, rows_w) = out
    assert rep_s["rows_out_of_time_order"] == {k: int(v.sum()) for k, v in bad.items() if v.any()}
    assert rep_w["rows_out_of_time_order"] == {}
    assert any("dropped: some of their times were not after" in w for w in rep_s["warnings"])
    assert len(rows_s) == len(rows_w) > 100
    for a, b in zip(rows_s, rows_w, strict=True):
        assert a["t_s"] == b["t_s"]
        np.testing.assert_allclose(
            [a["mach"], a["alpha_deg"], a["beta_deg"]],
            [b["mach"], b["alpha_deg"], b["beta_deg"]],
            rtol=0,
            atol=1e-12,
        )
    # The row test alone: a dropped row does not move the reference, a NaN time is dropped.
    t = np.array([[1.0, 1.1], [2.0, 2.1], [0.5, 2.2], [3.0, np.nan], [3.1, 3.2]])
    np.testing.assert_array_equal(in_time_order(t, None), [True, True, False, False, True])
    np.testing.assert_array_equal(in_time_order(t[:2], np.array([1.5, 0.0])), [False, True])


def test_the_shot_duration_is_the_telemetry_record_not_from_the_first_radar_fix(
    faulty_shot,  # type: ignore[no-untyped-def]
) -> None:
    """``data_s`` (which the multiple of real time divides) spans the telemetry's epochs:
    the radar's first fix comes before the record and is not part of it."""
    rep = replay(faulty_shot, RealtimeOptions(), imu_warmup=128)
    taps = [c for c in faulty_shot.channels.values() if c.kind == "pressure"]
    first = min(float(c.t_s[0]) for c in taps)
    last = max(float(c.t_s[-1]) for c in taps)
    frame = float(np.median(np.diff(taps[0].t_s)))
    assert rep["data_s"] == pytest.approx(last - first, abs=2 * frame)
    if faulty_shot.radar is not None:
        assert float(faulty_shot.radar.t_s[0]) < first - 2 * frame  # the case it is about
    if rep["age_ms"] is not None:
        assert rep["age_max_ms"] >= rep["age_ms"]["max"]


def test_a_static_error_adds_its_reason_to_the_lower_bound() -> None:
    from cevkf.pipeline.live.realtime import LIMIT_LINEARISATION, LIMIT_STATIC_ERROR
    from cevkf.pipeline.live.replay_job import make_stream
    from cevkf.shot.io import read_shot

    shot = read_shot("data/sample_shot")  # its transducers carry a static error
    assert np.any(shot.meta.calibration.static_error_bounds(shot.meta.layout.full_scale_pa) > 0)
    est = RealtimeEstimator(make_stream(shot, RealtimeOptions()), RealtimeOptions())
    assert est.sigma_limits == [LIMIT_LINEARISATION, LIMIT_STATIC_ERROR]
