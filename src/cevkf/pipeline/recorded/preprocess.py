"""A shot's channels preprocessed onto one time base (thesis ch. 3), with a record of how.

For the IMU/radar path, the aerodynamic coefficients and plots; the
estimators keep taking raw samples. Per channel, on its own samples:

1. **bad data** dropped: samples beyond the sensor's range (``Channel.out_of_range``)
   and, with ``outlier_sigma > 0``, samples further than that many robust
   sigmas from the median of their neighbours (:func:`cevkf.core.preprocess.outlier_mask`);
2. **saturated spans** (``Channel.saturated``) of the kinds in ``repair_kinds``
   (the gyros by default) bridged by the thesis's parabola
   (:func:`cevkf.core.preprocess.repair_saturation`); saturated samples of
   other kinds, and spans at the record's ends, are dropped;
3. **running mean** over ``running_mean_s`` at the channel's own rate (so that
   the super-commutated channel's extra samples are averaged, not skipped);
4. **onto one time base**: linear interpolation onto a uniform grid at
   ``rate_hz`` (default: the median channel rate, the PCM frame rate) over the
   span every channel covers; an instant inside a gap of a channel longer
   than ``gap_factor`` of its sample interval (a dropout, or dropped samples)
   is marked *bridged* for that channel;
5. **decimation** by ``decimate`` (keep every k-th instant).

Every step is optional and recorded (:attr:`Preprocessed.record`), so that a
result can say how it was made.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from cevkf.core import preprocess as pp
from cevkf.core.types import FloatArray
from cevkf.errors import InputError
from cevkf.shot.model import Channel, Shot


@dataclass(frozen=True)
class PreprocessOptions:
    """How to preprocess; every step can be switched off.

    Attributes
    ----------
    rate_hz : float or None
        Rate of the common time base (Hz); ``None``: the median channel rate.
    running_mean_s : float
        Running-mean window (s); 0: no smoothing.
    repair_kinds : tuple of str
        Channel kinds whose saturated spans are bridged by a parabola; empty: none.
    repair_fit_s : float
        Span (s) of good samples on each side whose quadratic fit gives the slope to
        match (at least three samples).
    decimate : int
        Keep every k-th instant of the common time base; 1: all.
    outlier_sigma : float
        Drop samples beyond this many robust sigmas from their neighbours' median; 0: none.
    gap_factor : float
        A gap longer than this many sample intervals of a channel marks the
        instants interpolated across it as bridged.
    """

    rate_hz: float | None = None
    running_mean_s: float = 2e-3
    repair_kinds: tuple[str, ...] = ("gyro",)
    repair_fit_s: float = 5e-3
    decimate: int = 1
    outlier_sigma: float = 8.0
    gap_factor: float = 1.5


@dataclass(frozen=True)
class ChannelRecord:
    """What preprocessing found and did in one channel."""

    name: str
    kind: str
    axis: str | None
    rate_hz: float
    samples: int
    out_of_range: int
    outliers: int
    saturated: int
    repaired_spans: int
    repaired_samples: int
    dropped_saturated: int
    running_mean_samples: int
    bridged_instants: int


@dataclass(frozen=True)
class Preprocessed:
    """Channels on one time base.

    Attributes
    ----------
    t_s : ndarray (n,)
        Common instants (s since muzzle exit).
    values : dict
        Channel name -> values at ``t_s`` (in-memory SI units, rad/s for gyros).
    bridged : dict
        Channel name -> bool mask of instants interpolated across a gap (not measured).
    repaired : dict
        Channel name -> bool mask of instants within a repaired saturated span.
    channels : dict
        Channel name -> :class:`ChannelRecord`.
    options : PreprocessOptions
    """

    t_s: FloatArray
    values: dict[str, FloatArray]
    bridged: dict[str, np.ndarray]
    repaired: dict[str, np.ndarray]
    channels: dict[str, ChannelRecord]
    options: PreprocessOptions
    notes: list[str] = field(default_factory=list)

    def axis(self, kind: str, axis: str) -> str | None:
        """Name of the channel of a kind and axis (the one with most samples), or ``None``."""
        cands = [c.name for c in self.channels.values() if c.kind == kind and c.axis == axis]
        if not cands:
            return None
        return max(cands, key=lambda n: self.channels[n].samples)

    def vector(self, kind: str) -> FloatArray:
        """``(n, 3)`` values of the x, y, z channels of a kind (``accel``, ``gyro``, ``mag``)."""
        cols = []
        for ax in ("x", "y", "z"):
            name = self.axis(kind, ax)
            if name is None:
                raise InputError(f"the shot has no {kind} channel on axis {ax}", field="channels")
            cols.append(self.values[name])
        return np.stack(cols, axis=-1)

    def vector_bridged(self, kind: str) -> np.ndarray:
        """Instants where any axis of a kind was bridged across a gap."""
        out = np.zeros(self.t_s.shape, dtype=bool)
        for ax in ("x", "y", "z"):
            name = self.axis(kind, ax)
            if name is not None:
                out |= self.bridged[name]
        return out

    def subset(self, keep: np.ndarray) -> Preprocessed:
        """The same channels at the instants ``keep`` (a bool mask or indices) only."""
        return Preprocessed(
            t_s=self.t_s[keep],
            values={n: v[keep] for n, v in self.values.items()},
            bridged={n: v[keep] for n, v in self.bridged.items()},
            repaired={n: v[keep] for n, v in self.repaired.items()},
            channels=self.channels,
            options=self.options,
            notes=list(self.notes),
        )

    @property
    def record(self) -> dict[str, Any]:
        """Options and per-channel counts, for a result's summary."""
        return {
            "options": asdict(self.options),
            "rate_hz": float(1.0 / np.median(np.diff(self.t_s))) if self.t_s.size > 1 else None,
            "instants": int(self.t_s.shape[0]),
            "t_start_s": float(self.t_s[0]),
            "t_end_s": float(self.t_s[-1]),
            "channels": {n: asdict(c) for n, c in self.channels.items()},
            "notes": list(self.notes),
        }


def _clean(
    ch: Channel, options: PreprocessOptions
) -> tuple[FloatArray, FloatArray, np.ndarray, dict[str, int]]:
    """Steps 1-3 on one channel's samples: times, values, repaired mask, counts."""
    t = ch.t_s
    v = ch.values
    oor = ch.out_of_range()
    sat = ch.saturated()
    outl = np.zeros(t.shape, dtype=bool)
    if options.outlier_sigma > 0:
        outl = pp.outlier_mask(np.where(oor, np.nan, v) if oor.any() else v, options.outlier_sigma)
        outl &= ~sat & ~oor
    keep = ~(oor | outl)
    t, v, sat = t[keep], v[keep], sat[keep]
    rep_mask = np.zeros(t.shape, dtype=bool)
    n_spans = 0
    dropped_sat = 0
    if ch.kind in options.repair_kinds and sat.any():
        n_fit = max(3, round(options.repair_fit_s / float(np.median(np.diff(t)))) + 1)
        v, spans, dropped_sat = pp.repair_saturation(t, v, sat, n_fit)
        n_spans = len(spans)
        for a, b in spans:
            rep_mask[a:b] = True
        drop = sat & ~rep_mask
    else:
        drop = sat
        dropped_sat = int(sat.sum())
    t, v, rep_mask = t[~drop], v[~drop], rep_mask[~drop]
    window = 1
    if options.running_mean_s > 0 and t.shape[0] > 1:
        rate = float(1.0 / np.median(np.diff(t)))
        window = max(1, round(options.running_mean_s * rate))
        window += 1 - window % 2  # odd: centred
        v = pp.running_mean(v, window)
    counts = {
        "out_of_range": int(oor.sum()),
        "outliers": int(outl.sum()),
        "saturated": int(ch.saturated().sum()),
        "repaired_spans": n_spans,
        "repaired_samples": int(rep_mask.sum()),
        "dropped_saturated": int(dropped_sat),
        "running_mean_samples": int(window),
    }
    return t, v, rep_mask, counts


def preprocess_shot(
    shot: Shot,
    options: PreprocessOptions | None = None,
    kinds: tuple[str, ...] = ("accel", "gyro", "mag", "pressure", "blind_pressure"),
) -> Preprocessed:
    """Preprocess every channel of the given kinds onto one time base (see the module docstring).

    Raises
    ------
    InputError
        A channel with fewer than two usable samples, or channels that share no time span.
    """
    opt = options or PreprocessOptions()
    chans = [c for c in shot.channels.values() if c.kind in kinds]
    if not chans:
        raise InputError(f"the shot has no channel of kinds {', '.join(kinds)}", field="channels")
    cleaned: dict[str, tuple[FloatArray, FloatArray, np.ndarray, dict[str, int]]] = {}
    for ch in chans:
        t, v, rep, counts = _clean(ch, opt)
        if t.shape[0] < 2:
            raise InputError(
                f"channel {ch.name} has fewer than two usable samples (the rest saturated or bad)",
                field=f"channels.{ch.name}",
            )
        cleaned[ch.name] = (t, v, rep, counts)
    start = max(float(c[0][0]) for c in cleaned.values())
    end = min(float(c[0][-1]) for c in cleaned.values())
    if not end > start:
        raise InputError("the channels share no common time span", field="channels")
    rate = opt.rate_hz or float(np.median([c.rate_hz for c in chans]))
    grid = pp.uniform_grid(start, end, rate)
    keep = slice(0, None, opt.decimate)
    t_out = grid[keep]
    values: dict[str, FloatArray] = {}
    bridged: dict[str, np.ndarray] = {}
    repaired: dict[str, np.ndarray] = {}
    records: dict[str, ChannelRecord] = {}
    notes: list[str] = []
    for ch in chans:
        t, v, rep, counts = cleaned[ch.name]
        dt = float(np.median(np.diff(ch.t_s)))
        values[ch.name] = pp.resample(t, v, t_out)
        bridged[ch.name] = pp.gap_mask(t, t_out, opt.gap_factor * dt)
        repaired[ch.name] = np.interp(t_out, t, rep.astype(float)) > 0
        records[ch.name] = ChannelRecord(
            name=ch.name,
            kind=ch.kind,
            axis=ch.axis,
            rate_hz=ch.rate_hz,
            samples=int(ch.t_s.shape[0]),
            bridged_instants=int(bridged[ch.name].sum()),
            **counts,
        )
        if counts["dropped_saturated"] and ch.kind in opt.repair_kinds:
            notes.append(
                f"channel {ch.name}: {counts['dropped_saturated']} saturated samples at the "
                "record's ends could not be bridged (dropped)"
            )
    return Preprocessed(
        t_s=t_out,
        values=values,
        bridged=bridged,
        repaired=repaired,
        channels=records,
        options=opt,
        notes=notes,
    )
