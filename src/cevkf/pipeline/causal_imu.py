"""Held IMU inputs built causally, as the samples arrive (live replay and reception).

The same inputs as :func:`cevkf.pipeline.imu_inputs.build_imu_inputs` — the
same screening (out-of-range and non-finite samples dropped, saturated ones
held at the rail with a quarter of the range as noise, spikes beyond
``spike_sigma`` noise sigmas from the median of their +-2 neighbours dropped),
the same centred hold and the same lever-arm correction — but computed from
the samples received so far, and final up to a *settled time*: an input
segment is handed to the filter only once no later sample can change it.

What cannot be known causally is fixed from the start of the record:

* the noise sigma and the sample spacing of every channel come from its first
  ``warmup`` samples (the batch builder uses the whole channel);
* the lever arm's gyro differencing step, from the gyro samples kept then.

With ``warmup`` at least the record's length everything is decided at
:meth:`CausalImu.finish` and the result equals the batch builder's exactly
(a test holds them equal).

Latency: a sample's fate (spike or not) is known once the next two samples of
its channel have arrived, and the hold of a kept sample ends half-way to the
next kept one; so the inputs are settled up to about two samples of the
slowest IMU channel before the newest (a quarter of a millisecond at
11.5 kHz). With a lever arm the gyros' rate of change is differenced over
+-0.5 ms, which adds that much.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from cevkf.core.types import FloatArray
from cevkf.estimators.statespace import IMU_INPUTS
from cevkf.estimators.stream import ImuInputs
from cevkf.pipeline.imu_inputs import ChannelReport, robust_noise_sigma
from cevkf.shot.model import Channel
from cevkf.telemetry.buffers import GrowingArray

DEFAULT_WARMUP = 128
SPIKE_WINDOW = 2  # neighbours on each side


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

    def settled(self, final: bool) -> float:
        """Time before which this channel's held input can no longer change."""
        if final:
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
    """

    def __init__(
        self,
        channels: list[Channel],
        imu_position_m: FloatArray,
        *,
        warmup: int = DEFAULT_WARMUP,
        spike_sigma: float = 8.0,
    ) -> None:
        if len(channels) != len(IMU_INPUTS):
            raise ValueError("one channel per IMU input (gx gy gz ax ay az)")
        self.states = [_ChannelState(ch) for ch in channels]
        self.r = np.asarray(imu_position_m, dtype=float)
        self.lever = bool(np.any(self.r != 0.0))
        self.warmup = max(int(warmup), 8)
        self.spike_sigma = float(spike_sigma)
        self.warm = False
        self.final = False
        self.h = [1, 1, 1]  # lever arm: gyro differencing steps
        self._h_known = False
        # Segments: boundaries (seg_lo[0] = -inf), held inputs, noise densities.
        self.seg_lo = GrowingArray()
        self.seg_u = GrowingArray((6,))
        self.seg_q = GrowingArray((6,))
        self.cuts = GrowingArray()  # every boundary found so far (sorted)
        self.valid_until = -float("inf")

    # --- input ---------------------------------------------------------------------------

    def add(self, index: int, t_s: FloatArray, values: FloatArray) -> None:
        """Samples of IMU input ``index`` (0..5), in time order, in memory units."""
        if t_s.shape[0] == 0:
            return
        st = self.states[index]
        ch = st.channel
        probe = Channel(ch.name, ch.kind, t_s, values, axis=ch.axis, range_lo=ch.range_lo,
                        range_hi=ch.range_hi, resolution=ch.resolution)  # fmt: skip
        bad = probe.out_of_range() | ~np.isfinite(values)
        st.t.extend(t_s)
        st.v.extend(values)
        st.bad.extend(bad)
        st.sat.extend(probe.saturated() & ~bad)

    def finish(self) -> None:
        """No more samples: decide the last ones and extend the last hold to +inf."""
        self.final = True
        self.update()

    # --- processing ----------------------------------------------------------------------

    def _warm_up(self) -> None:
        for st in self.states:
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
        self.warm = True

    def _decide(self, st: _ChannelState) -> None:
        """Spike screening of every sample whose neighbours have arrived."""
        n = len(st.t)
        hi = n if self.final else n - SPIKE_WINDOW
        lo = st.decided
        if hi <= lo:
            return
        v_all = st.v.view
        bad_all = st.bad.view
        w = np.where(bad_all[: min(n, hi + SPIKE_WINDOW)], np.nan, v_all[: min(n, hi + SPIKE_WINDOW)])
        idx = np.arange(lo, hi)[:, None] + np.arange(-SPIKE_WINDOW, SPIKE_WINDOW + 1)[None, :]
        win = w[np.clip(idx, 0, w.shape[0] - 1)]
        v = w[lo:hi]
        sat = st.sat.view[lo:hi]
        bad = bad_all[lo:hi]
        clean = ~sat & ~bad
        if n >= 5 and st.sigma > 0:
            # The median of five is the middle one sorted (what np.median returns, faster);
            # windows with dropped samples take the median of the others.
            med = np.sort(win, axis=1)[:, SPIKE_WINDOW]
            holes = np.isnan(win).any(axis=1)
            if holes.any():
                with np.errstate(invalid="ignore"), warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN: no spike
                    med[holes] = np.nanmedian(win[holes], axis=1)
            with np.errstate(invalid="ignore"):
                spikes = (np.abs(v - med) > self.spike_sigma * st.sigma) & clean
        else:
            spikes = np.zeros(hi - lo, dtype=bool)
        keep = ~spikes & ~bad
        kt = st.t.view[lo:hi][keep]
        kv = v_all[lo:hi][keep]
        kq = np.where(sat[keep], st.sat_sigma**2, st.sigma**2) * st.dt
        if kt.shape[0]:
            prev = st.kept_t.view[-1:] if len(st.kept_t) else kt[:0]
            both = np.concatenate([prev, kt])
            st.bounds.extend(0.5 * (both[1:] + both[:-1]))
        st.kept_t.extend(kt)
        st.kept_v.extend(kv)
        st.kept_q.extend(kq)
        st.spikes += int(spikes.sum())
        st.saturated += int(sat.sum())
        st.out_of_range += int(bad.sum())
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
        if self.lever and not self._h_known:
            for c in range(3):
                kt = self.states[c].kept_t.view
                dt = float(np.median(np.diff(kt))) if kt.shape[0] >= 2 else float("nan")
                self.h[c] = max(1, round(5e-4 / dt)) if np.isfinite(dt) and dt > 0 else 1
            self._h_known = True
        self._extend_cuts(min(st.settled(self.final) for st in self.states))
        self._extend_segments()

    def _extend_cuts(self, settled: float) -> None:
        last = float(self.cuts.view[-1]) if len(self.cuts) else -float("inf")
        new = []
        for st in self.states:
            b = st.bounds.view
            a = int(np.searchsorted(b, last, side="right"))
            e = int(np.searchsorted(b, settled, side="left"))
            if e > a:
                new.append(b[a:e])
        if new:
            self.cuts.extend(np.unique(np.concatenate(new)))

    def _values(self, probe: FloatArray) -> tuple[FloatArray, FloatArray]:
        m = probe.shape[0]
        u = np.empty((m, 6))
        q = np.empty((m, 6))
        for c, st in enumerate(self.states):
            idx = np.searchsorted(st.bounds.view, probe, side="right")
            u[:, c] = st.kept_v.view[idx]
            q[:, c] = st.kept_q.view[idx]
        return u, q

    def _lever_until(self) -> float:
        """Probes before this instant have their gyro rate of change known."""
        if self.final:
            return float("inf")
        out = float("inf")
        for c in range(3):
            kt = self.states[c].kept_t.view
            last = kt.shape[0] - 1 - self.h[c]  # the last sample with its central difference
            if last < self.h[c]:
                return -float("inf")
            out = min(out, float(kt[last]))
        return out

    def _wdot(self, probe: FloatArray) -> FloatArray:
        wdot = np.empty((probe.shape[0], 3))
        for c in range(3):
            st = self.states[c]
            t, v = st.kept_t.view, st.kept_v.view
            h = self.h[c]
            n = t.shape[0]
            if self.final:
                d = np.empty_like(v)
                d[h:-h] = (v[2 * h :] - v[: -2 * h]) / (t[2 * h :] - t[: -2 * h])
                d[:h] = d[h]
                d[-h:] = d[-h - 1]
                tt = t
            else:
                m = n - h  # d known on [0, m)
                d = np.empty(m)
                d[h:m] = (v[2 * h : m + h] - v[: m - h]) / (t[2 * h : m + h] - t[: m - h])
                d[:h] = d[h]
                tt = t[:m]
            wdot[:, c] = np.interp(probe, tt, d)
        return wdot

    def _extend_segments(self) -> None:
        """Make final the segments that are closed (and, with a lever arm, whose gyro
        rate of change is known), with the batch builder's probe instants."""
        cuts = self.cuts.view
        nseg = len(self.seg_lo)
        # Segment i spans [lower_i, upper_i): lower_0 = -inf, lower_i = cuts[i - 1],
        # upper_i = cuts[i]; the last one is closed only at the end (upper +inf).
        upper = np.concatenate([cuts, [np.inf]]) if self.final else cuts
        if upper.shape[0] <= nseg:
            return
        lower = np.concatenate([[-np.inf], cuts])[: upper.shape[0]]
        upper, lower = upper[nseg:], lower[nseg:]
        with np.errstate(invalid="ignore"):
            probe = np.where(np.isinf(lower), upper - 1.0, 0.5 * (lower + upper))
        if self.lever and not self.final:
            ok = probe < self._lever_until()
            n_new = int(np.argmin(ok)) if not ok.all() else ok.shape[0]
            if n_new == 0:
                return
            upper, lower, probe = upper[:n_new], lower[:n_new], probe[:n_new]
        u, q = self._values(probe)
        if self.lever:
            om = u[:, 0:3]
            wd = self._wdot(probe)
            u[:, 3:6] -= np.asarray(
                np.cross(wd, self.r) + np.cross(om, np.cross(om, self.r)), dtype=float
            )
        self.seg_lo.extend(lower)
        self.seg_u.extend(u)
        self.seg_q.extend(q)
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
        return ImuInputs(seg_t, self.seg_u.view[first:].copy(), self.seg_q.view[first:].copy())

    def reports(self) -> dict[str, ChannelReport]:
        """What was found in every channel so far (as the batch builder reports it)."""
        return {
            name: ChannelReport(st.channel.name, st.sigma, 1.0 / st.dt if st.dt > 0 else 0.0,
                                st.saturated, st.spikes)  # fmt: skip
            for name, st in zip(IMU_INPUTS, self.states, strict=True)
        }
