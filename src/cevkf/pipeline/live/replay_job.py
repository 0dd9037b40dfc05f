"""Replay of a recorded shot through the causal filter, paced by its timestamps.

The shot's table rows are handed to a
:class:`~cevkf.pipeline.live.live_stream.CausalStream` when they would have
arrived — a telemetry row (a minor frame) once its last word is sampled, a
radar fix at its time — mapped to the wall clock at ``speed`` times real
time, or as fast as possible (``speed=None``: the rows are handed over
``chunk_s`` of shot time at a time, 200 ms by default). The
:class:`~cevkf.pipeline.live.realtime.RealtimeEstimator` takes the epochs as they
become ready.

Before the clock starts the compiled kernels are loaded and exercised on the
first frames of the same shot (a throw-away run), so that loading code does
not count as falling behind.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from cevkf.pipeline.inputs.ambient import shot_atmosphere
from cevkf.pipeline.live.causal_imu import DEFAULT_WARMUP
from cevkf.pipeline.live.live_stream import RADAR, CausalStream, TableRows, shot_rows, table_layouts
from cevkf.pipeline.live.realtime import RealtimeEstimator, RealtimeOptions, mach_prior_sigma
from cevkf.progress import Task
from cevkf.shot.model import Shot

WARM_UP_FRAMES = 600


@dataclass
class ReplaySource:
    """The rows of a shot and how far each table has been handed over."""

    rows: dict[str, TableRows]
    pos: dict[str, int]

    @classmethod
    def of(cls, shot: Shot) -> ReplaySource:
        rows = shot_rows(shot)
        return cls(rows, {k: 0 for k in rows})

    @property
    def t_first(self) -> float:
        """Arrival of the first row (s)."""
        return min(float(r.arrival_s[0]) for r in self.rows.values() if r.arrival_s.size)

    @property
    def t_last(self) -> float:
        """Arrival of the last row (s)."""
        return max(float(r.arrival_s[-1]) for r in self.rows.values() if r.arrival_s.size)

    @property
    def done(self) -> bool:
        """Every row handed over."""
        return all(self.pos[k] >= r.arrival_s.shape[0] for k, r in self.rows.items())

    def next_arrival(self) -> float:
        """Arrival of the next row not handed over (inf when done)."""
        out = math.inf
        for k, r in self.rows.items():
            if self.pos[k] < r.arrival_s.shape[0]:
                out = min(out, float(r.arrival_s[self.pos[k]]))
        return out

    def feed(self, stream: CausalStream, until_s: float) -> int:
        """Hand over every row that has arrived by shot time ``until_s``; rows handed."""
        n = 0
        for k, r in self.rows.items():
            a = self.pos[k]
            b = int(np.searchsorted(r.arrival_s, until_s, side="right"))
            if b <= a:
                continue
            if k == RADAR:
                stream.add_radar(r.t_s[a:b, 0], r.values[a:b, 0:3], r.values[a:b, 3:6])
            else:
                stream.add_rows(k, r.t_s[a:b], r.values[a:b])
            self.pos[k] = b
            n += b - a
        return n


def make_stream(
    shot: Shot,
    options: RealtimeOptions,
    imu_warmup: int = DEFAULT_WARMUP,
    expected_rows: dict[str, int] | None = None,
) -> CausalStream:
    """The causal stream of a shot under the options' prior and process model.

    ``expected_rows`` (rows of every table, when known) makes room for the
    whole record at the start.
    """
    return CausalStream(
        shot,
        shot_atmosphere(shot),
        with_imu=options.imu,
        imu_warmup=imu_warmup,
        mach_sigma=mach_prior_sigma(shot, options.prior_doc, options.prior_path),
        expected_rows=expected_rows,
    )


def head_of(shot: Shot, frames: int) -> Shot:
    """The first ``frames`` minor frames of a shot (every table cut at the same time)."""
    tap = shot.channels[shot.meta.layout.tap_ids[0]]
    n = min(frames, tap.t_s.shape[0])
    t_end = float(tap.t_s[n - 1]) + 5e-3 if n else -math.inf  # a little IMU beyond
    channels = {}
    for tl in table_layouts(shot).values():
        chans = [shot.channels[c] for c in tl.channels]
        arrival = np.max(np.column_stack([c.t_s for c in chans]), axis=1)
        rows = int(np.searchsorted(arrival, t_end, side="right"))
        for ch in chans:
            channels[ch.name] = replace(ch, t_s=ch.t_s[:rows], values=ch.values[:rows])
    radar = shot.radar
    if radar is not None:
        keep = radar.t_s <= t_end
        radar = replace(
            radar,
            t_s=radar.t_s[keep],
            position_m=radar.position_m[keep],
            velocity_m_s=radar.velocity_m_s[keep],
        )
    return replace(shot, channels=channels, radar=radar)


def warm_up(
    shot: Shot, options: RealtimeOptions, imu_warmup: int = DEFAULT_WARMUP
) -> tuple[float, float | None]:
    """Load and exercise the compiled code on the first frames of ``shot``.

    Returns the seconds taken and the filter's cost per epoch (s) measured on
    them after its start (None if too few epochs), for
    :attr:`RealtimeOptions.cost_per_epoch_s`.
    """
    t0 = time.perf_counter()
    head = head_of(shot, WARM_UP_FRAMES)
    opts = replace(options, adaptive=False, output_rate_hz=0.0, speed=None, frame_step=1)
    stream = make_stream(head, opts, imu_warmup)
    src = ReplaySource.of(head)
    est = RealtimeEstimator(stream, opts)
    src.feed(stream, math.inf)
    stream.finish()
    est.process()
    # What only a degraded run (frame step above 1) calls: loaded here, not on the clock.
    est.count_skipped(0, 1, np.zeros(1, dtype=bool))
    cost = est.cost_per_epoch if est.epochs_costed >= 16 else None
    return time.perf_counter() - t0, cost


def replay(
    shot: Shot,
    options: RealtimeOptions,
    *,
    emit: Callable[[dict[str, Any]], None] | None = None,
    imu_warmup: int = DEFAULT_WARMUP,
    chunk_s: float = 0.2,
    tick_s: float = 5e-3,
    clock: Callable[[], float] = time.perf_counter,
    sleep: Callable[[float], None] = time.sleep,
    on_estimator: Callable[[RealtimeEstimator], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    progress: Task | None = None,
) -> dict[str, Any]:
    """Replay ``shot`` through the causal filter; returns the report.

    ``options.speed`` None replays as fast as possible. ``on_estimator`` gets
    the estimator before the clock starts (so that an interrupted caller can
    still report what was done); ``should_stop`` ends the replay early (the
    report then covers what was done); ``progress`` follows the shot time.
    """
    src = ReplaySource.of(shot)
    rows = {k: int(r.arrival_s.shape[0]) for k, r in src.rows.items()}
    stream = make_stream(shot, options, imu_warmup, rows)
    paced = options.speed is not None
    speed = float(options.speed) if options.speed is not None else 1.0
    t_first = src.t_first
    wall0 = clock()

    def to_wall(t_s: float) -> float:
        return wall0 + (t_s - t_first) / speed

    est = RealtimeEstimator(
        stream, options, emit=emit, clock=clock, to_wall=to_wall if paced else None
    )
    if on_estimator is not None:
        on_estimator(est)
    wall0 = clock()
    cpu0 = time.process_time()
    t_feed = t_first
    span = max(src.t_last - t_first, 1e-9)
    if progress is not None:
        progress.update(total=1000.0 * span)
    stopped = False
    next_tick = clock()
    while not src.done:
        if should_stop is not None and should_stop():
            stopped = True
            break
        if progress is not None:
            progress.update(completed=1000.0 * min(t_feed - t_first, span))
        t_busy = clock()
        if paced:
            t_feed = t_first + (t_busy - wall0) * speed
        else:
            t_feed += chunk_s
        src.feed(stream, t_feed)
        if src.done:
            break
        stream.update()
        est.note_ready()
        est.process(budget_s=4.0 * tick_s if paced else math.inf)
        if paced:
            # One pass a tick: the work of the pass against the tick is the load.
            now = clock()
            next_tick += tick_s
            if now < next_tick:
                sleep(next_tick - now)
            else:
                next_tick = now
            est.note_load(now - t_busy, clock() - t_busy)
    if not stopped:
        stream.finish()
        est.note_ready()
        est.process()
    wall_s = clock() - wall0
    fed = min(t_feed, src.t_last) - t_first if stopped else src.t_last - t_first
    # The shot's duration is the telemetry record's (its epochs), not from the first radar
    # fix, which comes well before the record and inflated the multiple of real time 1.3x.
    ep = stream.ep_t.view
    data_s = float(ep[-1] - ep[0]) if ep.shape[0] > 1 else fed
    rep = est.report(wall_s, data_s)
    cpu = time.process_time() - cpu0
    rep["cpu_s"] = cpu
    rep["cpu_real_time_multiple"] = data_s / cpu if cpu > 0 else None
    return rep


__all__ = ["ReplaySource", "head_of", "make_stream", "replay", "warm_up"]
