"""Held IMU inputs built causally, as the samples arrive (live replay and reception).

The same inputs as :func:`cevkf.pipeline.inputs.imu_inputs.build_imu_inputs` — the
same screening (out-of-range and non-finite samples dropped, saturated ones
held at the rail with a quarter of the range as noise, spikes beyond
``spike_sigma`` noise sigmas from the median of their +-2 neighbours dropped),
the same centred hold and the same lever-arm correction — but computed from
the samples received so far, and final up to a *settled time*: an input
segment is handed to the filter only once no later sample can change it.

What cannot be known causally is fixed from the start of the record:

* the noise sigma, the sample spacing and the typical slew (the drift of a hold
  across a gap, :mod:`cevkf.pipeline.inputs.hold_drift`) of every channel come
  from its first ``warmup`` samples (the batch builder uses the whole channel);
* the lever arm's gyro differencing step, from the gyro samples kept then.

With ``warmup`` at least the record's length everything is decided at
:meth:`CausalImu.finish` and the result equals the batch builder's exactly
(a test holds them equal).

A **dead channel** — with ``dead_after_s`` given (the live stream gives
:data:`cevkf.pipeline.inputs.imu_inputs.DEAD_AFTER_S`), one whose last kept sample is
more than :func:`~cevkf.pipeline.inputs.imu_inputs.dead_bound` (40 sample spacings, and
at least ``dead_after_s``) older than the newest sample of any IMU channel: a
silent gyro, or one sending only non-finite values — would otherwise hold the
inputs back for good (its hold reaches only half-way to a
next sample that does not come). It is declared dead: its last value is held
from then on with a saturated sample's sigma (a quarter of its range, the same
"value unknown within the range" the screening gives a sample at the rail) as a
noise correlated over :data:`~cevkf.pipeline.inputs.imu_inputs.DEAD_NOISE_S`, and it
no longer holds the others back. (The live filter goes on pressure-only from that instant:
:class:`cevkf.pipeline.live.realtime.RealtimeEstimator`; a held rate is no
information.) Should its samples come again it is alive again (both timed in
:attr:`CausalImu.dead`); samples at or before the instant it was declared dead
at come too late for inputs already settled and are dropped (counted).

Latency: a sample's fate (spike or not) is known once the next two samples of
its channel have arrived, and the hold of a kept sample ends half-way to the
next kept one; so the inputs are settled up to about two samples of the
slowest IMU channel before the newest (a quarter of a millisecond at
11.5 kHz). With a lever arm the gyros' rate of change is differenced over
+-0.5 ms, which adds that much.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

from cevkf.core.types import FloatArray
from cevkf.estimators.statespace import IMU_INPUTS
from cevkf.estimators.stream import ImuInputs
from cevkf.pipeline.inputs.hold_drift import TAU0_SPACINGS, add_hold_drift, typical_slew
from cevkf.pipeline.inputs.imu_inputs import (
    DEAD_NOISE_S,
    ChannelReport,
    dead_bound,
    robust_noise_sigma,
)
from cevkf.pipeline.inputs.rails import Rails
from cevkf.shot.model import Channel
from cevkf.telemetry.buffers import GrowingArray

DEFAULT_WARMUP = 256
SPIKE_WINDOW = 2  # neighbours on each side


@numba.njit(cache=True)
def _median_of(w: FloatArray, scratch: FloatArray) -> float:
    """np.median of the finite values of a short window (NaN when none): the middle one
    sorted, or the mean of the two middle ones (insertion sort into ``scratch``)."""
    m = 0
    for x in w:
        if np.isnan(x):
            continue
        j = m
        while j > 0 and scratch[j - 1] > x:
            scratch[j] = scratch[j - 1]
            j -= 1
        scratch[j] = x
        m += 1
    if m == 0:
        return np.nan
    if m % 2 == 1:
        return float(scratch[m // 2])
    return float((scratch[m // 2 - 1] + scratch[m // 2]) / 2.0)


@numba.njit(cache=True)
def _median5(a: float, b: float, c: float, d: float, e: float) -> float:
    """The middle one of five numbers (none NaN): an optimal sorting network's third output.

    The same value as :func:`_median_of` (np.median) of the five: the median of an odd
    count is one of them, whatever the order they are sorted in.
    """
    if b < a:
        a, b = b, a
    if e < d:
        d, e = e, d
    if e < c:
        c, e = e, c
    if d < c:
        c, d = d, c
    if d < a:
        a, d = d, a
    if c < a:
        a, c = c, a
    if e < b:
        b, e = e, b
    if d < b:
        b, d = d, b
    if c < b:
        b, c = c, b
    return c


@numba.njit(cache=True)
def screen_samples(
    t: FloatArray,
    v: FloatArray,
    bad: np.ndarray,
    sat: np.ndarray,
    lo: int,
    hi: int,
    sigma: float,
    k: float,
    dt: float,
    noise_var: float,
    sat_var: float,
    kept: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    n_kept: int,
) -> tuple[int, int, int, int]:
    """Spike screening of samples ``lo .. hi - 1`` (``imu_inputs._spikes``), one at a time.

    The window is the sample and its two neighbours each side, clipped to the
    samples there are (the batch builder pads with the first and last), bad
    samples left out. Kept samples (not bad, not a spike) are appended at
    ``n_kept`` to ``kept = (times, values, noise densities, hold boundaries)``
    (boundary ``j`` lies half-way between kept samples ``j`` and ``j + 1``).
    Returns (kept in all, spikes, saturated, bad) of the range.
    """
    kt, kv, kq, kb = kept
    n = t.shape[0]
    w = np.empty(2 * SPIKE_WINDOW + 1)
    scratch = np.empty(2 * SPIKE_WINDOW + 1)
    spikes = 0
    n_sat = 0
    n_bad = 0
    test = n >= 5 and sigma > 0
    for i in range(lo, hi):
        if bad[i]:
            n_bad += 1
            continue
        if sat[i]:
            n_sat += 1
        elif test:
            clean = True
            for j in range(-SPIKE_WINDOW, SPIKE_WINDOW + 1):
                jj = min(max(i + j, 0), n - 1)
                if bad[jj]:
                    clean = False
                    w[j + SPIKE_WINDOW] = np.nan
                else:
                    w[j + SPIKE_WINDOW] = v[jj]
            # Bad samples are the only NaN (non-finite ones are bad): a clean window of
            # five takes the sorting network, any other the general median.
            if clean and SPIKE_WINDOW == 2:
                med = _median5(w[0], w[1], w[2], w[3], w[4])
            else:
                med = _median_of(w, scratch)
            if abs(v[i] - med) > k * sigma:
                spikes += 1
                continue
        kt[n_kept] = t[i]
        kv[n_kept] = v[i]
        kq[n_kept] = (sat_var if sat[i] else noise_var) * dt
        if n_kept > 0:
            kb[n_kept - 1] = 0.5 * (kt[n_kept - 1] + kt[n_kept])
        n_kept += 1
    return n_kept, spikes, n_sat, n_bad


@numba.njit(cache=True)
def held_values(
    bounds: tuple[FloatArray, ...],
    kept_v: tuple[FloatArray, ...],
    kept_q: tuple[FloatArray, ...],
    kept_t: tuple[FloatArray, ...],
    probe: FloatArray,
    u: FloatArray,
    q: FloatArray,
    t_held: FloatArray,
) -> None:
    """The held sample of every channel at increasing ``probe`` instants: its value,
    noise density and time into ``u, q, t_held``.

    Channel ``c`` holds kept sample ``j`` on ``[bounds[c][j - 1], bounds[c][j])``:
    the index is ``np.searchsorted(bounds[c], probe, side="right")``, found by
    one binary search for the first probe and a forward walk for the others.
    """
    m = probe.shape[0]
    if m == 0:
        return
    for c in range(len(bounds)):
        b = bounds[c]
        v = kept_v[c]
        qq = kept_q[c]
        tt = kept_t[c]
        nb = b.shape[0]
        j = np.searchsorted(b, probe[0], side="right")
        for i in range(m):
            x = probe[i]
            while j < nb and b[j] <= x:
                j += 1
            u[i, c] = v[j]
            q[i, c] = qq[j]
            t_held[i, c] = tt[j]


@numba.njit(cache=True)
def channel_samples(
    t_tab: FloatArray,
    v_tab: FloatArray,
    col: int,
    rail: tuple[float, float, float, float, float],
    out_t: FloatArray,
    out_v: FloatArray,
    out_bad: np.ndarray,
    out_sat: np.ndarray,
) -> None:
    """Column ``col`` of table rows into a channel's samples: time, value, bad (non-finite
    or beyond a rail), saturated (at a rail, not bad) — :class:`Rails`' rules."""
    lo, hi, tol, eps, limit = rail
    for r in range(t_tab.shape[0]):
        v = v_tab[r, col]
        bad = (v < lo - tol or v > hi + tol or abs(v) > limit) or not np.isfinite(v)
        sat = (v <= lo + eps and v >= lo - tol) or (v >= hi - eps and v <= hi + tol)
        out_t[r] = t_tab[r, col]
        out_v[r] = v
        out_bad[r] = bad
        out_sat[r] = sat and not bad


@numba.njit(cache=True)
def merge_unique(
    parts: tuple[FloatArray, ...], lo: np.ndarray, hi: np.ndarray, out: FloatArray
) -> int:
    """Sorted distinct values of ``parts[c][lo[c]:hi[c]]`` (each sorted) into ``out``; their
    number (``np.unique`` of their concatenation, for values without NaN)."""
    k = len(parts)
    pos = lo.copy()
    n = 0
    while True:
        best = np.inf
        found = False
        for c in range(k):
            if pos[c] < hi[c]:
                v = parts[c][pos[c]]
                if not found or v < best:
                    best = v
                    found = True
        if not found:
            return n
        if n == 0 or out[n - 1] != best:
            out[n] = best
            n += 1
        for c in range(k):
            while pos[c] < hi[c] and parts[c][pos[c]] == best:
                pos[c] += 1


@dataclass
class _ChannelState:
    """One IMU channel: received samples, their screening, the kept ones."""

    channel: Channel
    t: GrowingArray = field(default_factory=GrowingArray)
    v: GrowingArray = field(default_factory=GrowingArray)
    bad: GrowingArray = field(default_factory=lambda: GrowingArray(dtype=bool))
    sat: GrowingArray = field(default_factory=lambda: GrowingArray(dtype=bool))
    decided: int = 0
    kept_t: GrowingArray = field(default_factory=GrowingArray)
    kept_v: GrowingArray = field(default_factory=GrowingArray)
    kept_q: GrowingArray = field(default_factory=GrowingArray)
    bounds: GrowingArray = field(default_factory=GrowingArray)
    sigma: float = float("nan")
    dt: float = float("nan")
    sat_sigma: float = float("nan")
    spikes: int = 0
    saturated: int = 0
    out_of_range: int = 0
    dead_since: float | None = None  # shot time it was declared dead at (None: alive)
    # Samples at or before the last instant held dead come too late to be used.
    floor_t: float = -float("inf")
    too_late: int = 0

    def settled(self, final: bool) -> float:
        """Time before which this channel's held input can no longer change."""
        if final or self.dead_since is not None:
            return float("inf")
        nk = len(self.kept_t)
        if nk == 0:
            return -float("inf")
        last_kept = float(self.kept_t.view[-1])
        n = len(self.t)
        nxt = float(self.t.view[self.decided]) if self.decided < n else float(self.t.view[-1])
        # The next kept sample comes at or after `nxt`: the hold of the last kept one
        # reaches at least half-way there.
        return 0.5 * (last_kept + nxt) if nxt > last_kept else last_kept


class CausalImu:
    """Causal held IMU inputs (see the module docstring).

    Parameters
    ----------
    channels : sequence of 6 Channel
        The gyro x, y, z and accelerometer x, y, z channels (descriptors: their
        ``t_s``/``values`` are not used), in :data:`IMU_INPUTS` order.
    imu_position_m : (3,) array
        IMU position relative to the centre of gravity, body axes (m).
    warmup : int
        Samples of every channel that fix its noise sigma and spacing.
    spike_sigma : float
        Spike threshold in noise sigmas.
    expected : list of int, optional
        Samples of every channel to make room for.
    dead_after_s : float, optional
        Shot time behind the newest IMU sample after which a silent channel is dead
        (module docstring; None: never).
    """

    def __init__(
        self,
        channels: list[Channel],
        imu_position_m: FloatArray,
        *,
        warmup: int = DEFAULT_WARMUP,
        spike_sigma: float = 8.0,
        expected: list[int] | None = None,
        dead_after_s: float | None = None,
    ) -> None:
        if len(channels) != len(IMU_INPUTS):
            raise ValueError("one channel per IMU input (gx gy gz ax ay az)")
        self.states = [_ChannelState(ch) for ch in channels]
        if expected is not None:  # room for the whole record: no reallocation mid-stream
            for st, n in zip(self.states, expected, strict=True):
                for g in (st.t, st.v, st.bad, st.sat, st.kept_t, st.kept_v, st.kept_q, st.bounds):
                    g.reserve(n + 16)
        self._rails: dict[tuple[int, ...], Rails] = {}
        self.r = np.asarray(imu_position_m, dtype=float)
        self.lever = bool(np.any(self.r != 0.0))
        self.warmup = max(int(warmup), 8)
        self.spike_sigma = float(spike_sigma)
        self.warm = False
        # Per channel, from the warm-up: slew (unit/s), reach without drift (s), cap.
        self._slew, self._tau0, self._cap = np.zeros(6), np.zeros(6), np.zeros(6)
        self.final = False
        self.h = [1, 1, 1]  # lever arm: gyro differencing steps
        self._h_known = False
        # Segments: boundaries (seg_lo[0] = -inf), held inputs, noise densities.
        room = 1024 if expected is None else sum(expected) + 16
        self.seg_lo = GrowingArray(capacity=room)
        self.seg_u = GrowingArray((6,), capacity=room)
        self.seg_q = GrowingArray((6,), capacity=room)
        self.cuts = GrowingArray(capacity=room)  # every boundary found so far (sorted)
        self.valid_until = -float("inf")
        # Channels declared dead: (input name, shot time declared, shot time alive again).
        self.dead_after_s = dead_after_s
        self.dead: list[tuple[str, float, float | None]] = []

    # --- input ---------------------------------------------------------------------------

    def add(self, index: int, t_s: FloatArray, values: FloatArray) -> None:
        """Samples of IMU input ``index`` (0..5), in time order, in memory units."""
        self.add_many([index], t_s[:, None], values[:, None])

    def add_many(self, indices: list[int], t_s: FloatArray, values: FloatArray) -> None:
        """Samples of several IMU inputs sampled together: ``(rows, len(indices))`` arrays."""
        self.add_columns(indices, list(range(len(indices))), t_s, values)

    def add_columns(
        self, indices: list[int], cols: list[int], t_s: FloatArray, values: FloatArray
    ) -> None:
        """Samples of IMU inputs ``indices`` from columns ``cols`` of a table's rows
        ``(rows, columns)`` (compiled: :func:`channel_samples`)."""
        k = t_s.shape[0]
        if k == 0:
            return
        t_tab = np.ascontiguousarray(t_s, dtype=float)
        v_tab = np.ascontiguousarray(values, dtype=float)
        for i, col in zip(indices, cols, strict=True):
            st = self.states[i]
            rail = self._rails.get((i,))
            if rail is None:
                rail = self._rails[(i,)] = Rails.of([st.channel])
            n = len(st.t)
            channel_samples(
                t_tab,
                v_tab,
                col,
                (
                    float(rail.lo[0]),
                    float(rail.hi[0]),
                    float(rail.tol[0]),
                    float(rail.eps[0]),
                    float(rail.limit[0]),
                ),
                st.t.reserve(k)[n : n + k],
                st.v.reserve(k)[n : n + k],
                st.bad.reserve(k)[n : n + k],
                st.sat.reserve(k)[n : n + k],
            )
            for g in (st.t, st.v, st.bad, st.sat):
                g.resize(n + k)
            if st.floor_t > -np.inf:
                late = st.t.view[n : n + k] <= st.floor_t
                if late.any():
                    st.bad.view[n : n + k] |= late
                    st.too_late += int(late.sum())

    def finish(self) -> None:
        """No more samples: decide the last ones and extend the last hold to +inf."""
        self.final = True
        self.update()

    # --- processing ----------------------------------------------------------------------

    def _warm_up(self) -> None:
        for c, st in enumerate(self.states):
            n = min(len(st.t), self.warmup) if not self.final else len(st.t)
            t = st.t.view[:n]
            v = st.v.view[:n]
            bad = st.bad.view[:n]
            sat = st.sat.view[:n]
            clean = ~sat & ~bad
            st.dt = float(np.median(np.diff(t))) if n >= 2 else float("nan")
            st.sigma = (
                robust_noise_sigma(v[clean]) if clean.sum() >= 8 else robust_noise_sigma(v[~bad])
            )
            ch = st.channel
            span = max(abs(ch.range_lo), abs(ch.range_hi))
            st.sat_sigma = 0.25 * span if np.isfinite(span) else 10.0 * st.sigma
            # What a hold's drift across a gap is given (hold_drift.add_hold_drift).
            self._slew[c] = typical_slew(t[clean], v[clean], st.dt)
            self._tau0[c] = TAU0_SPACINGS * st.dt
            self._cap[c] = st.sat_sigma**2 * DEAD_NOISE_S
        self.warm = True

    def _decide(self, st: _ChannelState) -> None:
        """Spike screening of every sample whose neighbours have arrived."""
        n = len(st.t)
        hi = n if self.final else n - SPIKE_WINDOW
        lo = st.decided
        if hi <= lo:
            return
        m = hi - lo
        nk = len(st.kept_t)
        bufs = (
            st.kept_t.reserve(m),
            st.kept_v.reserve(m),
            st.kept_q.reserve(m),
            st.bounds.reserve(m + 1),
        )
        total, spikes, n_sat, n_bad = screen_samples(
            st.t.view,
            st.v.view,
            st.bad.view,
            st.sat.view,
            lo,
            hi,
            st.sigma,
            self.spike_sigma,
            st.dt,
            st.sigma**2,
            st.sat_sigma**2,
            bufs,
            nk,
        )
        for g in (st.kept_t, st.kept_v, st.kept_q):
            g.resize(total)
        st.bounds.resize(max(total - 1, 0))
        st.spikes += spikes
        st.saturated += n_sat
        st.out_of_range += n_bad
        st.decided = hi

    def update(self) -> None:
        """Decide what the samples received so far allow; extend the settled segments."""
        if not self.warm:
            if not self.final and any(len(st.t) < self.warmup for st in self.states):
                return
            self._warm_up()
        for st in self.states:
            self._decide(st)
        if any(len(st.kept_t) == 0 for st in self.states):
            return
        if not self.final and self.dead_after_s is not None:
            self._watch_dead(self.dead_after_s)
        if self.lever and not self._h_known:
            for c in range(3):
                kt = self.states[c].kept_t.view
                dt = float(np.median(np.diff(kt))) if kt.shape[0] >= 2 else float("nan")
                self.h[c] = max(1, round(5e-4 / dt)) if np.isfinite(dt) and dt > 0 else 1
            self._h_known = True
        self._extend_cuts(min(st.settled(self.final) for st in self.states))
        self._extend_segments()

    def _watch_dead(self, after_s: float) -> None:
        """Declare dead the channels silent behind the newest sample (module docstring);
        alive again those whose kept samples caught up."""
        newest = max(float(st.t.view[-1]) for st in self.states)
        for name, st in zip(IMU_INPUTS, self.states, strict=True):
            last = float(st.kept_t.view[-1])
            bound = dead_bound(st.dt, after_s)
            if st.dead_since is None:
                if newest - last <= bound:
                    continue
                t_dead = last + bound
                # One more kept sample: the last value, its noise that of a saturated one,
                # held from half-way on (as the centred hold holds every kept sample).
                n = len(st.kept_t)
                for g, v in ((st.kept_t, t_dead), (st.kept_v, float(st.kept_v.view[-1])),
                             (st.kept_q, st.sat_sigma**2 * DEAD_NOISE_S)):  # fmt: skip
                    g.reserve(1)[n] = v
                    g.resize(n + 1)
                nb = len(st.bounds)
                st.bounds.reserve(1)[nb] = 0.5 * (last + t_dead)
                st.bounds.resize(nb + 1)
                st.dead_since = st.floor_t = t_dead
                pending = st.t.view[st.decided :] <= t_dead  # not yet screened: too late
                st.bad.view[st.decided :] |= pending
                st.too_late += int(pending.sum())
                self.dead.append((name, t_dead, None))
            elif last > st.dead_since and newest - last <= 0.5 * bound:
                st.dead_since = None
                k = max(i for i, d in enumerate(self.dead) if d[0] == name)
                self.dead[k] = (name, self.dead[k][1], last)

    def _extend_cuts(self, settled: float) -> None:
        """Every channel's hold boundaries after the last cut and before ``settled``, merged
        (sorted, distinct) onto the cuts."""
        last = float(self.cuts.view[-1]) if len(self.cuts) else -float("inf")
        parts = tuple(st.bounds.view for st in self.states)
        lo = np.array([np.searchsorted(b, last, side="right") for b in parts], dtype=np.int64)
        hi = np.array([np.searchsorted(b, settled, side="left") for b in parts], dtype=np.int64)
        room = int(np.maximum(hi - lo, 0).sum())
        if room == 0:
            return
        n = len(self.cuts)
        got = merge_unique(parts, lo, hi, self.cuts.reserve(room)[n : n + room])
        self.cuts.resize(n + got)

    def _values(
        self, lower: FloatArray, upper: FloatArray, probe: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Held inputs and noise densities (a hold's drift across a gap included) of the
        segments ``[lower, upper)`` through ``probe``, in the segment buffers' free room
        (views: :meth:`_extend_segments` then takes them in)."""
        m = probe.shape[0]
        n = len(self.seg_u)
        u = self.seg_u.reserve(m)[n : n + m]
        q = self.seg_q.reserve(m)[n : n + m]
        t_held = np.empty((m, 6))
        held_values(
            tuple(st.bounds.view for st in self.states),
            tuple(st.kept_v.view for st in self.states),
            tuple(st.kept_q.view for st in self.states),
            tuple(st.kept_t.view for st in self.states),
            np.ascontiguousarray(probe),
            u,
            q,
            t_held,
        )
        add_hold_drift(
            np.ascontiguousarray(lower, dtype=float),
            np.ascontiguousarray(upper, dtype=float),
            t_held,
            self._slew,
            self._tau0,
            self._cap,
            q,
        )
        return u, q

    def _lever_until(self) -> float:
        """Probes before this instant have their gyro rate of change known."""
        if self.final:
            return float("inf")
        out = float("inf")
        for c in range(3):
            if self.states[c].dead_since is not None:
                continue  # held: its rate of change is zero from its last kept samples on
            kt = self.states[c].kept_t.view
            last = kt.shape[0] - 1 - self.h[c]  # the last sample with its central difference
            if last < self.h[c]:
                return -float("inf")
            out = min(out, float(kt[last]))
        return out

    def _wdot(self, probe: FloatArray) -> FloatArray:
        """Gyro rate of change at the probes: the batch builder's +-h central difference,
        interpolated — computed on the stretch of samples around the probes only."""
        wdot = np.empty((probe.shape[0], 3))
        for c in range(3):
            st = self.states[c]
            t, v = st.kept_t.view, st.kept_v.view
            h = self.h[c]
            n = t.shape[0]
            n_d = n if self.final else n - h  # differences known on [0, n_d)
            i0 = max(int(np.searchsorted(t, probe[0], side="right")) - 2, 0)
            i1 = min(int(np.searchsorted(t, probe[-1], side="right")) + 2, n_d)
            i = np.arange(i0, i1)
            # d[i] for i < h is d[h]; at the end of the record d[i] for i >= n - h is d[n-h-1].
            j = np.maximum(i, h)
            if self.final:
                j = np.minimum(j, n - h - 1)
            d = (v[j + h] - v[j - h]) / (t[j + h] - t[j - h])
            wdot[:, c] = np.interp(probe, t[i0:i1], d)
        return wdot

    def _extend_segments(self) -> None:
        """Make final the segments that are closed (and, with a lever arm, whose gyro
        rate of change is known), with the batch builder's probe instants."""
        cuts = self.cuts.view
        nseg = len(self.seg_lo)
        # Segment i spans [lower_i, upper_i): lower_0 = -inf, lower_i = cuts[i - 1],
        # upper_i = cuts[i]; the last one is closed only at the end (upper +inf).
        n_closed = cuts.shape[0] + 1 if self.final else cuts.shape[0]
        if n_closed <= nseg:
            return
        upper = cuts[nseg:]
        if self.final:
            upper = np.concatenate([upper, [np.inf]])
        lower = cuts[max(nseg - 1, 0) : n_closed - 1]
        if nseg == 0:
            lower = np.concatenate([[-np.inf], lower])
        with np.errstate(invalid="ignore"):
            probe = np.where(np.isinf(lower), upper - 1.0, 0.5 * (lower + upper))
        if self.lever and not self.final:
            ok = probe < self._lever_until()
            n_new = int(np.argmin(ok)) if not ok.all() else ok.shape[0]
            if n_new == 0:
                return
            upper, lower, probe = upper[:n_new], lower[:n_new], probe[:n_new]
        u, q = self._values(lower, upper, probe)
        if self.lever:
            om = u[:, 0:3]
            wd = self._wdot(probe)
            u[:, 3:6] -= np.asarray(
                np.cross(wd, self.r) + np.cross(om, np.cross(om, self.r)), dtype=float
            )
        self.seg_lo.extend(lower)
        self.seg_u.resize(len(self.seg_u) + u.shape[0])  # u, q were written in place
        self.seg_q.resize(len(self.seg_q) + q.shape[0])
        self.valid_until = float(upper[-1])

    # --- output --------------------------------------------------------------------------

    @property
    def n_segments(self) -> int:
        """Final segments so far."""
        return len(self.seg_lo)

    def segment_of(self, t_s: float) -> int:
        """Index of the final segment holding instant ``t_s``."""
        return int(np.searchsorted(self.seg_lo.view, t_s, side="right")) - 1

    def inputs(self, first: int = 0) -> ImuInputs:
        """Held inputs from segment ``first`` on (its lower boundary becomes -inf)."""
        lo = self.seg_lo.view[first:]
        seg_t = np.concatenate([lo, [np.inf]])
        seg_t[0] = -np.inf
        # Views: appends write past the filled rows only, so these rows never change.
        return ImuInputs(seg_t, self.seg_u.view[first:], self.seg_q.view[first:])

    def reports(self) -> dict[str, ChannelReport]:
        """What was found in every channel so far (as the batch builder reports it)."""
        return {
            name: ChannelReport(
                st.channel.name,
                st.sigma,
                1.0 / st.dt if st.dt > 0 else 0.0,
                st.saturated,
                st.spikes,
            )
            for name, st in zip(IMU_INPUTS, self.states, strict=True)
        }
