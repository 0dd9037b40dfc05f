"""A shot's sample stream built causally, as its table rows arrive (live replay, reception).

:class:`CausalStream` takes the rows of a shot's tables in the order they
arrive and builds the sequential estimators' epochs the way
:func:`cevkf.pipeline.inputs.stream_build.build_stream` builds them from a whole
shot — one epoch per telemetry frame at the frame's mean tap sample time,
every pressure sample at its own time, saturated or out-of-range samples kept
and marked unusable — but using nothing from the future:

* an epoch is **ready** once its frame has arrived and the held IMU inputs are
  settled past its instant (:class:`cevkf.pipeline.live.causal_imu.CausalImu`:
  about two IMU samples after it);
* ambient pressure and speed of sound follow the launch altitude plus the
  height of the last radar fix at or before the epoch, moved on by its climb
  rate (the batch method interpolates between fixes);
* the radar Mach prior is **extrapolated** from the last two fixes at or
  before the epoch — linearly in 1/M, which is linear in time for a constant
  drag coefficient — with the per-fix sigma inflated by the square root of the
  frames between the two fixes (so that a fix counts once, as in batch);
  before the second fix there is no Mach prior.

Everything a frame's estimate depends on is fixed when it becomes ready, so
the same rows give the same epochs however they are cut into blocks.

Only shots whose tap channels share one table (one row per minor frame, the
shot format's own layout) can be streamed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numba
import numpy as np

from cevkf.atmosphere import AtmosphereModel
from cevkf.core.types import FloatArray
from cevkf.errors import InputError, is_number
from cevkf.estimators.statespace import IMU_INPUTS
from cevkf.pipeline.inputs.ambient import ambient_at
from cevkf.pipeline.inputs.frames import tap_channels
from cevkf.pipeline.inputs.imu_inputs import DEAD_AFTER_S
from cevkf.pipeline.inputs.rails import Rails
from cevkf.pipeline.live.causal_imu import DEFAULT_WARMUP, CausalImu
from cevkf.shot.model import Channel, RadarTrack, Shot
from cevkf.telemetry.buffers import GrowingArray

# Rows of a table the stream makes room for at the start, at most (about 1.5 minutes at
# full rate); beyond, its arrays grow as rows arrive.
MAX_RESERVED_ROWS = 1 << 20


@numba.njit(cache=True)
def _before(a: float, b: float) -> bool:
    """``a`` sorts before ``b`` (NaN last, as numpy sorts)."""
    return a < b or (np.isnan(b) and not np.isnan(a))


@numba.njit(cache=True)
def frame_samples(
    times: FloatArray,
    values: FloatArray,
    cols: np.ndarray,
    rails: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    first0: int,
    out_ep: FloatArray,
    out_anchor: FloatArray,
    out_first: np.ndarray,
    out_t: FloatArray,
    out_tap: np.ndarray,
    out_p: FloatArray,
    out_ok: np.ndarray,
) -> None:
    """The epochs and samples of tap rows (``CausalStream._add_frames``), into the outputs.

    Row ``r`` of ``times``/``values`` (the table's rows; the taps are columns
    ``cols``) gives epoch ``r`` — the mean tap time summed in tap order, the
    first tap's time, its samples from ``first0 + n (r + 1)`` on — and its ``n``
    samples sorted by time (stable: ties keep the tap order, as
    ``np.argsort(kind="stable")``), unusable ones (non-finite, at or beyond a
    rail: :class:`cevkf.pipeline.inputs.rails.Rails`) read as 0 and marked.
    """
    lo, hi, tol, eps, limit = rails
    kk = times.shape[0]
    n = cols.shape[0]
    order = np.empty(n, dtype=np.int64)
    for r in range(kk):
        ep = times[r, cols[0]]
        for j in range(1, n):
            ep += times[r, cols[j]]
        out_ep[r] = ep / n
        out_anchor[r] = times[r, cols[0]]
        out_first[r] = first0 + n * (r + 1)
        for j in range(n):  # stable insertion sort of the taps by time
            t = times[r, cols[j]]
            m = j
            while m > 0 and _before(t, times[r, cols[order[m - 1]]]):
                order[m] = order[m - 1]
                m -= 1
            order[m] = j
        base = r * n
        for m in range(n):
            j = order[m]
            v = values[r, cols[j]]
            sat = (v <= lo[j] + eps[j] and v >= lo[j] - tol[j]) or (
                v >= hi[j] - eps[j] and v <= hi[j] + tol[j]
            )
            oor = v < lo[j] - tol[j] or v > hi[j] + tol[j] or abs(v) > limit[j]
            ok = np.isfinite(v) and not (sat or oor)
            out_t[base + m] = times[r, cols[j]]
            out_tap[base + m] = j
            out_p[base + m] = v if ok else 0.0
            out_ok[base + m] = ok


def _room(expected_rows: dict[str, int], table: str) -> int:
    """Rows to make room for in ``table``: those the sender declares, up to a bound past
    which the arrays grow as rows arrive (a document declaring 1e9 rows must not take the
    memory at once)."""
    return min(int(expected_rows.get(table, 0)), MAX_RESERVED_ROWS)


def in_time_order(t_s: FloatArray, last: FloatArray | None) -> np.ndarray:
    """Which rows (R, C) to take: every time finite and after the last row taken's.

    ``last`` (C,): the times of the row taken before these (None: none yet). A row
    that is dropped does not move the reference, so one corrupted row never blocks
    the rows after it.
    """
    finite: np.ndarray = np.all(np.isfinite(t_s), axis=1)
    prev = np.full(t_s.shape[1], -np.inf) if last is None else last
    if finite.all() and np.all(t_s[0] > prev) and np.all(np.diff(t_s, axis=0) > 0):
        return finite  # the usual case: all in order
    keep = np.zeros(t_s.shape[0], dtype=bool)
    for r in range(t_s.shape[0]):
        if finite[r] and np.all(t_s[r] > prev):
            keep[r] = True
            prev = t_s[r]
    return keep


@dataclass(frozen=True)
class TableLayout:
    """The channels a table holds, in the order a row gives them.

    ``channels`` are the skeleton's channel names of that table; a row has
    one time and one value per channel (memory units when handed to
    :meth:`CausalStream.add_rows`).
    """

    name: str
    channels: tuple[str, ...]


def table_layouts(shot: Shot) -> dict[str, TableLayout]:
    """Tables of the shot and their channels, in the channel list's order."""
    groups: dict[str, list[str]] = {}
    for ch in shot.channels.values():
        groups.setdefault(ch.table, []).append(ch.name)
    return {name: TableLayout(name, tuple(chans)) for name, chans in groups.items()}


def frame_numbering(shot: Shot) -> tuple[float, float, float | None]:
    """``(rate_hz, offset_s, start_s)`` of :func:`cevkf.pipeline.offline.batch_job.instant_frames`.

    Frame ``rint((t_anchor - offset - start) * rate)`` of the first tap's sample
    time ``t_anchor``; ``start`` None: the first frame's own start (set by the stream).
    """
    tel = shot.meta.telemetry
    rate = tel.get("frame_rate_hz")
    rate_f = float(rate) if is_number(rate) and rate > 0 else float("nan")
    offset = 0.0
    slots = tel.get("word_slots")
    n_words = tel.get("n_words")
    first = shot.meta.layout.tap_ids[0]
    if isinstance(slots, dict) and is_number(n_words) and n_words > 0 and np.isfinite(rate_f):
        mine = slots.get(shot.channels[first].name) if first in shot.channels else None
        if isinstance(mine, list) and mine and is_number(mine[0]):
            offset = float(mine[0]) / (rate_f * float(n_words))
    start = tel.get("record_start_s")
    return rate_f, offset, float(start) if is_number(start) else None


class AmbientTable:
    """Static pressure and speed of sound against altitude, tabulated as they are needed.

    The atmosphere model is evaluated on a grid of ``step_m`` and interpolated
    linearly: a relative error of about ``(step / 8 km)^2 / 8`` (1e-9 at the
    default 0.25 m) for a fraction of the cost of a model call per block. The
    grid covers ``span_m`` around the launch altitude from the start (built
    before any data arrive) and grows by ``chunk_m`` pieces beyond it.
    """

    def __init__(
        self,
        atmosphere: AtmosphereModel,
        alt0: float,
        *,
        step_m: float = 0.25,
        chunk_m: float = 256.0,
        span_m: tuple[float, float] = (-256.0, 1024.0),
    ) -> None:
        self.atmosphere = atmosphere
        self.alt0 = alt0
        self.step = step_m
        self.chunk = chunk_m
        lo = self.chunk * np.floor((alt0 + span_m[0]) / self.chunk)
        hi = self.chunk * np.ceil((alt0 + span_m[1]) / self.chunk)
        self.h = np.zeros(0)
        self.p = np.zeros(0)
        self.a = np.zeros(0)
        self._add(lo, hi)

    def _add(self, lo: float, hi: float) -> None:
        """Tabulate [lo, hi] (whole chunks next to the grid there is)."""
        n = round((hi - lo) / self.step)
        h: FloatArray = np.asarray(lo + self.step * np.arange(n + 1), dtype=float)
        amb = ambient_at(self.atmosphere, h, self.alt0)
        p = np.asarray(amb.p_pa, dtype=float).reshape(-1)
        a = np.asarray(amb.a_m_s, dtype=float).reshape(-1)
        if self.h.size == 0:
            self.h, self.p, self.a = h, p, a
        elif lo >= self.h[-1]:
            self.h = np.concatenate([self.h, h[1:]])
            self.p = np.concatenate([self.p, p[1:]])
            self.a = np.concatenate([self.a, a[1:]])
        else:
            self.h = np.concatenate([h[:-1], self.h])
            self.p = np.concatenate([p[:-1], self.p])
            self.a = np.concatenate([a[:-1], self.a])

    def at(self, h: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Pressure (Pa) and speed of sound (m/s) at altitudes ``h`` (m)."""
        if h.size == 0:
            return np.zeros(0), np.zeros(0)
        while float(np.max(h)) > self.h[-1]:
            self._add(float(self.h[-1]), float(self.h[-1]) + self.chunk)
        while float(np.min(h)) < self.h[0]:
            self._add(float(self.h[0]) - self.chunk, float(self.h[0]))
        return np.interp(h, self.h, self.p), np.interp(h, self.h, self.a)


def _pick(shot: Shot, kind: str, axis: str) -> Channel | None:
    """The channel of a kind and axis with the most samples (the batch builder's choice)."""
    cands = [c for c in shot.channels_of(kind) if c.axis == axis]
    return max(cands, key=lambda c: c.t_s.shape[0]) if cands else None


class CausalStream:
    """Epochs of a shot built causally from its table rows (see the module docstring).

    Parameters
    ----------
    skeleton : Shot
        The shot's metadata and channel list (the channels' samples are not used).
    atmosphere : AtmosphereModel
        The shot's atmosphere (:func:`cevkf.pipeline.inputs.ambient.shot_atmosphere`).
    with_imu : bool or None
        Build IMU inputs (None: when the shot has a full IMU; True: it must).
    imu_warmup : int
        IMU samples per channel that fix the channel noise (:mod:`causal_imu`).
    mach_sigma : float
        One radar fix's Mach sigma (``inf``: no Mach prior).
    expected_rows : dict, optional
        Rows each table will have (when known): room is made for them at the
        start, so that no array is reallocated (a latency spike) mid-stream.
    imu_dead_after_s : float or None
        An IMU channel silent this long behind the others is declared dead and held
        (:mod:`causal_imu`; None: waited for however long, as before).
    """

    def __init__(
        self,
        skeleton: Shot,
        atmosphere: AtmosphereModel,
        *,
        with_imu: bool | None = None,
        imu_warmup: int = DEFAULT_WARMUP,
        mach_sigma: float = float("inf"),
        expected_rows: dict[str, int] | None = None,
        imu_dead_after_s: float | None = DEAD_AFTER_S,
    ) -> None:
        self.skeleton = skeleton
        self.atmosphere = atmosphere
        self.layout = skeleton.meta.layout
        self.tables = table_layouts(skeleton)
        # Per table: the times of the last row taken, and the rows dropped because some
        # time of theirs was not after it (or not finite): a corrupted or foreign row.
        self._last_t: dict[str, FloatArray] = {}
        self.rows_out_of_order: dict[str, int] = {}
        taps = tap_channels(skeleton)
        tap_tables = {c.table for c in taps}
        if len(tap_tables) != 1:
            raise InputError(
                "replay and live reception need every tap channel in one table (one row per "
                f"minor frame); this shot has them in {', '.join(sorted(tap_tables))}",
                field="channels",
            )
        self.tap_table = tap_tables.pop()
        cols = self.tables[self.tap_table].channels
        self._tap_cols = np.array([cols.index(c.name) for c in taps])
        self._tap_chans = taps
        self._tap_rails = Rails.of(taps)
        self.alt0 = float(skeleton.meta.launch.get("altitude_m", 0.0))
        self.ambient = AmbientTable(atmosphere, self.alt0)
        self.rate_hz, self._offset, self._start = frame_numbering(skeleton)
        self.mach_sigma = float(mach_sigma)
        # IMU: the channels the batch builder would pick.
        picked: list[Channel | None] = []
        for name in IMU_INPUTS:
            picked.append(_pick(skeleton, "gyro" if name[0] == "g" else "accel", name[1]))
        full = all(c is not None for c in picked)
        if with_imu is True and not full:
            raise InputError(
                "--imu: the shot has no gyro and accelerometer on all three axes", field="channels"
            )
        self.imu: CausalImu | None = None
        self._imu_cols: dict[str, list[tuple[int, int]]] = {}
        if full and with_imu is not False:
            chans = [c for c in picked if c is not None]
            r = np.asarray(skeleton.meta.vehicle.get("imu_position_m", (0.0, 0.0, 0.0)), float)
            if r.shape != (3,) or not np.all(np.isfinite(r)):
                raise InputError(
                    "vehicle.imu_position_m must be three finite numbers (m)",
                    field="vehicle.imu_position_m",
                )
            expected = None
            if expected_rows is not None:
                expected = [_room(expected_rows, ch.table) for ch in chans]
            self.imu = CausalImu(chans, r, warmup=imu_warmup, expected=expected,
                                 dead_after_s=imu_dead_after_s)  # fmt: skip
            for i, ch in enumerate(chans):
                col = self.tables[ch.table].channels.index(ch.name)
                self._imu_cols.setdefault(ch.table, []).append((i, col))
        # Frames (all tap rows received, in order) and their samples.
        n = self.layout.n_taps
        kk = 1024 if expected_rows is None else _room(expected_rows, self.tap_table) + 16
        self.ep_t = GrowingArray(capacity=kk)
        self.anchor_t = GrowingArray(capacity=kk)
        self.first = GrowingArray(dtype=np.int64, capacity=kk + 1)
        self.first.append(0)
        self.s_t = GrowingArray(capacity=n * kk)
        self.s_tap = GrowingArray(dtype=np.int64, capacity=n * kk)
        self.s_p = GrowingArray(capacity=n * kk)
        self.s_ok = GrowingArray(dtype=bool, capacity=n * kk)
        # Settled per-epoch quantities (for the ready epochs).
        self.p_inf = GrowingArray(capacity=kk)
        self.sound = GrowingArray(capacity=kk)
        self.mach_radar = GrowingArray(capacity=kk)
        self.mach_radar_sigma = GrowingArray(capacity=kk)
        self.n_ready = 0
        self.final = False
        # Radar fixes so far.
        self.fix_t = GrowingArray(capacity=64)
        self.fix_y = GrowingArray(capacity=64)
        self.fix_mach = GrowingArray(capacity=64)
        self.fix_vel = GrowingArray((3,), capacity=64)
        self.fix_pos = GrowingArray((3,), capacity=64)
        # The first rows of every table (for the head shot the filter model is built from).
        self._head: dict[str, list[tuple[FloatArray, FloatArray]]] | None = {
            name: [] for name in self.tables
        }
        self._n_taps = n

    # --- input ---------------------------------------------------------------------------

    def add_rows(self, table: str, t_s: FloatArray, values: FloatArray) -> None:
        """Rows of ``table`` in row order: times and values ``(rows, channels)``, memory units.

        A row some of whose times are not finite or not after the same column's time in
        the last row taken is dropped and counted (:attr:`rows_out_of_order`): every
        channel's times, and so the epochs, stay strictly increasing whatever arrives.
        """
        if t_s.shape[0] == 0:
            return
        keep = in_time_order(t_s, self._last_t.get(table))
        if not keep.all():
            self.rows_out_of_order[table] = self.rows_out_of_order.get(table, 0) + int(
                np.sum(~keep)
            )
            t_s, values = t_s[keep], values[keep]
            if t_s.shape[0] == 0:
                return
        self._last_t[table] = t_s[-1].copy()
        if self._head is not None:
            self._head[table].append((t_s.copy(), values.copy()))
        imu = self._imu_cols.get(table)
        if imu:
            assert self.imu is not None
            self.imu.add_columns([i for i, _ in imu], [c for _, c in imu], t_s, values)
        if table == self.tap_table:
            self._add_frames(t_s, values)

    def _add_frames(self, times: FloatArray, values: FloatArray) -> None:
        """Epochs and samples of tap-table rows (compiled: :func:`frame_samples`)."""
        kk = times.shape[0]
        n = self._n_taps
        k0 = len(self.ep_t)
        s0 = len(self.s_t)
        f0 = len(self.first)
        r = self._tap_rails
        frame_samples(
            np.ascontiguousarray(times, dtype=float),
            np.ascontiguousarray(values, dtype=float),
            self._tap_cols,
            (r.lo, r.hi, r.tol, r.eps, r.limit),
            int(self.first.view[-1]),
            self.ep_t.reserve(kk)[k0 : k0 + kk],
            self.anchor_t.reserve(kk)[k0 : k0 + kk],
            self.first.reserve(kk)[f0 : f0 + kk],
            self.s_t.reserve(n * kk)[s0 : s0 + n * kk],
            self.s_tap.reserve(n * kk)[s0 : s0 + n * kk],
            self.s_p.reserve(n * kk)[s0 : s0 + n * kk],
            self.s_ok.reserve(n * kk)[s0 : s0 + n * kk],
        )
        for g, m in ((self.ep_t, k0 + kk), (self.anchor_t, k0 + kk), (self.first, f0 + kk)):
            g.resize(m)
        for g in (self.s_t, self.s_tap, self.s_p, self.s_ok):
            g.resize(s0 + n * kk)

    def add_radar(self, t_s: FloatArray, position_m: FloatArray, velocity_m_s: FloatArray) -> None:
        """Radar fixes in time order (range frame, m and m/s)."""
        if t_s.shape[0] == 0:
            return
        speed = np.linalg.norm(velocity_m_s, axis=1)
        a = self.ambient.at(self.alt0 + position_m[:, 1])[1]
        self.fix_t.extend(t_s)
        self.fix_y.extend(position_m[:, 1])
        self.fix_mach.extend(speed / a)
        self.fix_vel.extend(velocity_m_s)
        self.fix_pos.extend(position_m)

    def finish(self) -> None:
        """No more rows: every frame received becomes ready."""
        self.final = True
        if self.imu is not None:
            self.imu.finish()
        self.update()

    # --- settling ------------------------------------------------------------------------

    def update(self) -> int:
        """Settle what the rows so far allow; returns the number of ready epochs."""
        if self.imu is not None and not self.final:
            self.imu.update()
        k = len(self.ep_t)
        if self.imu is not None and not self.final:
            k = int(np.searchsorted(self.ep_t.view, self.imu.valid_until, side="left"))
            if self.imu.n_segments == 0:
                k = 0
        if k > self.n_ready:
            self._settle(self.n_ready, k)
            self.n_ready = k
        return self.n_ready

    def _settle(self, k0: int, k1: int) -> None:
        t = self.ep_t.view[k0:k1]
        ft = self.fix_t.view
        j = np.searchsorted(ft, t, side="right") - 1
        # Altitude: launch altitude plus the last fix's height, moved on by its climb rate.
        y = np.zeros(t.shape[0])
        has = j >= 0
        if np.any(has):
            jj = j[has]
            y[has] = self.fix_y.view[jj] + self.fix_vel.view[jj, 1] * (t[has] - ft[jj])
        # Mach: 1/M is linear in time for a constant drag coefficient (dV/dt ~ -V^2), so
        # it is extrapolated linearly from the last two fixes (a tenth of the error of
        # extrapolating M on a simulated shot's deceleration).
        mach = np.full(t.shape[0], 1.0)
        msig = np.full(t.shape[0], np.inf)
        two = j >= 1
        if np.any(two):
            jj = j[two]
            t0, t1 = ft[jj - 1], ft[jj]
            inv = 1.0 / self.fix_mach.view
            mach[two] = 1.0 / (inv[jj] + (inv[jj] - inv[jj - 1]) * (t[two] - t1) / (t1 - t0))
            rate = self.frame_rate()
            msig[two] = self.mach_sigma * np.sqrt(np.maximum((t1 - t0) * rate, 1.0))
        p_inf, sound = self.ambient.at(self.alt0 + y)
        self.p_inf.extend(p_inf)
        self.sound.extend(sound)
        self.mach_radar.extend(mach)
        self.mach_radar_sigma.extend(msig)

    def frame_rate(self) -> float:
        """Frames per second: the metadata's, else measured from the first frames."""
        if np.isfinite(self.rate_hz):
            return self.rate_hz
        t = self.ep_t.view[:64]
        return 1.0 / float(np.median(np.diff(t))) if t.shape[0] >= 2 else 1.0

    # --- what the filter needs -----------------------------------------------------------

    @property
    def n_frames(self) -> int:
        """Frames received (ready or not)."""
        return len(self.ep_t)

    def frames(self, k0: int, k1: int) -> np.ndarray:
        """Minor-frame numbers of epochs ``k0 .. k1 - 1`` (as ``estimates.csv`` numbers them)."""
        ta = self.anchor_t.view[k0:k1]
        rate = self.frame_rate()
        if self._start is None:
            self._start = float(self.anchor_t.view[0]) - self._offset
        out: np.ndarray = np.rint((ta - self._offset - self._start) * rate).astype(np.int64)
        return out

    def frame_start(self, frame: np.ndarray) -> FloatArray:
        """Start time of minor frames (s)."""
        if self._start is None:
            self._start = float(self.anchor_t.view[0]) - self._offset
        out: FloatArray = self._start + frame / self.frame_rate()
        return out

    def radar_velocity_before(self, t_s: float) -> FloatArray | None:
        """Velocity of the last radar fix at or before ``t_s`` (else the first one), or None."""
        if len(self.fix_t) == 0:
            return None
        j = max(int(np.searchsorted(self.fix_t.view, t_s, side="right")) - 1, 0)
        out: FloatArray = self.fix_vel.view[j].copy()
        return out

    def head_shot(self) -> Shot:
        """The shot as received so far (the rows kept for the start), for building the model."""
        if self._head is None:
            raise RuntimeError("the head rows were released")
        channels: dict[str, Channel] = {}
        for name, tl in self.tables.items():
            blocks = self._head.get(name, [])
            if blocks:
                t = np.concatenate([b[0] for b in blocks])
                v = np.concatenate([b[1] for b in blocks])
            else:
                t = np.zeros((0, len(tl.channels)))
                v = np.zeros((0, len(tl.channels)))
            for c, chname in enumerate(tl.channels):
                ch = self.skeleton.channels[chname]
                channels[chname] = dataclasses.replace(
                    ch, t_s=t[:, c].copy(), values=v[:, c].copy()
                )
        radar = None
        if self.skeleton.radar is not None:
            sk = self.skeleton.radar
            radar = RadarTrack(
                self.fix_t.view.copy(),
                self.fix_pos.view.copy(),
                self.fix_vel.view.copy(),
                sk.position_sigma_m,
                sk.velocity_sigma_m_s,
            )
        return dataclasses.replace(
            self.skeleton, channels=channels, radar=radar, truth=None, truth_taps=None
        )

    def release_head(self) -> None:
        """Stop keeping rows for :meth:`head_shot`."""
        self._head = None


@dataclass(frozen=True)
class TableRows:
    """All rows of one table of a recorded shot, as a source replays them.

    ``t_s`` and ``values`` are ``(rows, channels)`` in memory units, in the
    table's channel order; ``arrival_s`` (rows,) is when a row is complete (its
    latest sample time).
    """

    name: str
    t_s: FloatArray
    values: FloatArray
    arrival_s: FloatArray


def shot_rows(shot: Shot) -> dict[str, TableRows]:
    """The shot's tables as rows (the radar as ``radar``: t, x y z, vx vy vz)."""
    out: dict[str, TableRows] = {}
    for name, tl in table_layouts(shot).items():
        chans = [shot.channels[c] for c in tl.channels]
        t = np.column_stack([c.t_s for c in chans])
        v = np.column_stack([c.values for c in chans])
        out[name] = TableRows(name, t, v, t.max(axis=1))
    if shot.radar is not None:
        r = shot.radar
        vals = np.column_stack([r.position_m, r.velocity_m_s])
        t = np.repeat(r.t_s[:, None], 6, axis=1)
        out[RADAR] = TableRows(RADAR, t, vals, r.t_s.copy())
    return out


RADAR = "radar"

__all__ = [
    "RADAR",
    "CausalStream",
    "TableLayout",
    "TableRows",
    "frame_numbering",
    "shot_rows",
    "table_layouts",
]
