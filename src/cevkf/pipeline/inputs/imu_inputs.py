"""IMU channels of a shot -> held inputs for the IMU-aided filter.

Reads only what the shot format promises: ``gyro`` channels (body rates) and
``accel`` channels (specific force, body axes) with an ``axis`` each, their
own timestamps and ranges, and ``vehicle.imu_position_m`` (IMU position
relative to the centre of gravity, body axes; (0, 0, 0) when absent).

* **Noise** of every channel is estimated from the data: the fourth
  difference of a smooth signal is almost pure noise, so
  ``sigma = 1.4826 MAD(d4) / sqrt(70)`` (never below the quantisation step
  over sqrt 12). A held sample of noise ``sigma`` over ``dt`` is white noise of
  spectral density ``sigma^2 dt``.
* **Saturated** samples (at a rail) are held at the rail, with a noise of a
  quarter of the range: the true value lies beyond it by an unknown amount,
  and the pressures carry the filter through.
* **Spikes** (corrupt words) that stand out from their neighbours' median by
  more than ``spike_sigma`` noise sigmas are dropped; their neighbours are
  held across them.
* **Lever arm**: an IMU off the centre of gravity feels
  ``dw/dt x r + w x (w x r)`` more than the CG does; it is removed, with
  ``dw/dt`` from a central difference of the gyros over about a millisecond.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from cevkf.core.types import FloatArray
from cevkf.errors import InputError
from cevkf.estimators.statespace import IMU_INPUTS
from cevkf.estimators.stream import ImuInputs
from cevkf.pipeline.inputs.hold_drift import TAU0_SPACINGS, add_hold_drift, typical_slew
from cevkf.shot.model import Channel, Shot


@dataclass(frozen=True)
class ChannelReport:
    """What was found in one IMU channel."""

    name: str
    sigma: float
    rate_hz: float
    saturated: int
    spikes: int


@dataclass(frozen=True)
class ImuBuild:
    """Held inputs and what happened on the way."""

    inputs: ImuInputs
    channels: dict[str, ChannelReport]
    imu_position_m: FloatArray
    notes: list[str] = field(default_factory=list)
    # Stretches an input has no usable sample in (a dead channel): (input, from, to), s.
    dead: list[tuple[str, float, float]] = field(default_factory=list)


def robust_noise_sigma(values: FloatArray) -> float:
    """White-noise sigma of a sampled smooth signal from its fourth differences (MAD)."""
    if values.shape[0] < 8:
        return 0.0
    d4 = np.diff(values, 4)
    mad = float(np.median(np.abs(d4 - np.median(d4))))
    sigma = 1.4826 * mad / np.sqrt(70.0)
    steps = np.abs(np.diff(values))
    steps = steps[steps > 0]
    lsb = float(np.min(steps)) if steps.size else 0.0
    return float(max(sigma, lsb / np.sqrt(12.0)))


def _pick(shot: Shot, kind: str, axis: str) -> Channel | None:
    cands = [c for c in shot.channels_of(kind) if c.axis == axis]
    if not cands:
        return None
    return max(cands, key=lambda c: c.t_s.shape[0])


def _spikes(v: FloatArray, sigma: float, k: float) -> np.ndarray:
    """Samples further than ``k`` sigma from the median of their +-2 neighbours (NaN: ignored)."""
    n = v.shape[0]
    if n < 5 or sigma <= 0:
        return np.zeros(n, dtype=bool)
    pad = np.concatenate([np.full(2, v[0]), v, np.full(2, v[-1])])
    win = np.lib.stride_tricks.sliding_window_view(pad, 5)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        # A window of bad samples only (a dead channel) has no median: NaN, no spike.
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(win, axis=1) if np.isnan(v).any() else np.median(win, axis=1)
        out: np.ndarray = np.abs(v - med) > k * sigma
    return out


def build_imu_inputs(shot: Shot, *, spike_sigma: float = 8.0) -> ImuBuild | None:
    """Held gyro and accelerometer inputs of a shot, or None when it has no full IMU."""
    picked: list[Channel] = []
    for name in IMU_INPUTS:
        kind = "gyro" if name[0] == "g" else "accel"
        ch = _pick(shot, kind, name[1])
        if ch is None:
            return None
        picked.append(ch)
    notes: list[str] = []
    reports: dict[str, ChannelReport] = {}
    times: list[FloatArray] = []
    values: list[FloatArray] = []
    qs: list[FloatArray] = []
    slews, tau0s, caps = np.zeros(6), np.zeros(6), np.zeros(6)
    for c, (name, ch) in enumerate(zip(IMU_INPUTS, picked, strict=True)):
        if ch.t_s.shape[0] < 8:
            raise InputError(f"IMU channel {ch.name!r} has fewer than 8 samples")
        v = np.asarray(ch.values, dtype=float)
        dt = float(np.median(np.diff(ch.t_s)))
        # Beyond the range by more than a few LSB (or non-finite): bad data, dropped.
        bad = ch.out_of_range() | ~np.isfinite(v)
        sat = ch.saturated() & ~bad
        clean = ~sat & ~bad
        sigma = robust_noise_sigma(v[clean]) if clean.sum() >= 8 else robust_noise_sigma(v[~bad])
        spikes = _spikes(np.where(bad, np.nan, v), sigma, spike_sigma) & clean
        keep = ~spikes & ~bad
        if keep.sum() < 2:
            raise InputError(f"IMU channel {ch.name!r} has fewer than 2 usable samples")
        t = ch.t_s[keep]
        vv = v[keep]
        span = max(abs(ch.range_lo), abs(ch.range_hi))
        sat_sigma = 0.25 * span if np.isfinite(span) else 10.0 * sigma
        q = np.where(sat[keep], sat_sigma**2, sigma**2) * dt
        slews[c] = typical_slew(ch.t_s[clean], v[clean], dt)
        tau0s[c] = TAU0_SPACINGS * dt
        caps[c] = sat_sigma**2 * DEAD_NOISE_S
        times.append(t)
        values.append(vv)
        qs.append(q)
        reports[name] = ChannelReport(ch.name, sigma, 1.0 / dt, int(sat.sum()), int(spikes.sum()))
        if sat.any():
            notes.append(
                f"IMU channel {ch.name}: {int(sat.sum())} saturated samples held at the rail"
            )
        if spikes.any():
            notes.append(f"IMU channel {ch.name}: {int(spikes.sum())} spikes dropped")
        if bad.any():
            notes.append(f"IMU channel {ch.name}: {int(bad.sum())} out-of-range samples dropped")
    dead = dead_stretches(
        list(IMU_INPUTS), times, [float(np.median(np.diff(ch.t_s))) for ch in picked],
        min(float(ch.t_s[0]) for ch in picked), max(float(ch.t_s[-1]) for ch in picked),
    )  # fmt: skip
    # Centred hold: sample i of a channel is held on [mid(i-1, i), mid(i, i+1)).
    bounds = [0.5 * (t[1:] + t[:-1]) for t in times]
    cuts = np.unique(np.concatenate(bounds))
    seg_t = np.concatenate([[-np.inf], cuts, [np.inf]])
    mids = 0.5 * (seg_t[1:-1] + seg_t[2:])
    probe = np.concatenate([[cuts[0] - 1.0], mids])  # one instant inside every segment
    m = probe.shape[0]
    seg_u = np.empty((m, 6))
    seg_q = np.empty((m, 6))
    t_held = np.empty((m, 6))
    for c in range(6):
        idx = np.searchsorted(bounds[c], probe, side="right")
        seg_u[:, c] = values[c][idx]
        seg_q[:, c] = qs[c][idx]
        t_held[:, c] = times[c][idx]
    # A hold across a gap drifts from the truth (cevkf.pipeline.inputs.hold_drift).
    add_hold_drift(seg_t[:-1], seg_t[1:], t_held, slews, tau0s, caps, seg_q)
    r = np.asarray(shot.meta.vehicle.get("imu_position_m", (0.0, 0.0, 0.0)), dtype=float)
    if r.shape != (3,) or not np.all(np.isfinite(r)):
        raise InputError("vehicle.imu_position_m must be three finite numbers (m)")
    if np.any(r != 0.0):
        seg_u[:, 3:6] -= _lever_arm(probe, seg_u[:, 0:3], times[0:3], values[0:3], r)
        notes.append(f"accelerations moved from the IMU at {r.tolist()} m to the centre of gravity")
    return ImuBuild(ImuInputs(seg_t, seg_u, seg_q), reports, r, notes, dead)


# An input without a usable sample for this long (and DEAD_SAMPLES of its spacings) is
# dead there: the causal stream's bound (cevkf.pipeline.live.causal_imu), offline too.
DEAD_AFTER_S = 0.05
DEAD_SAMPLES = 40
# A dead input's held value: a saturated sample's variance over this long (s) of noise
# density, as a rate unknown within its range and correlated over about a coning period;
# also the most a held value's drift across a gap is given (hold_drift).
DEAD_NOISE_S = 0.1


def dead_bound(dt: float, after_s: float = DEAD_AFTER_S) -> float:
    """How long an input of sample spacing ``dt`` (s) may go without a usable sample
    before it is dead: :data:`DEAD_SAMPLES` spacings, and at least ``after_s``."""
    return max(DEAD_SAMPLES * dt, after_s) if dt > 0 else after_s


def dead_stretches(
    names: list[str], kept_t: list[FloatArray], dts: list[float], t_lo: float, t_hi: float
) -> list[tuple[str, float, float]]:
    """Where each input's kept samples leave a gap longer than its dead bound, within the
    IMU record ``[t_lo, t_hi]`` (its start and end included), while another input has
    samples there (a link dropout that silences every channel at once is no dead
    input): (input, from, to), s."""
    out = []
    for c, (name, t, dt) in enumerate(zip(names, kept_t, dts, strict=True)):
        bound = dead_bound(dt)
        edges = np.concatenate([[t_lo], t, [t_hi]])
        for g in np.flatnonzero(np.diff(edges) > bound):
            a, b = float(edges[g]), float(edges[g + 1])
            others = max(
                int(np.searchsorted(o, b, "left") - np.searchsorted(o, a, "right"))
                for k, o in enumerate(kept_t)
                if k != c
            )
            if others > DEAD_SAMPLES:
                out.append((name, a, b))
    return out


def _lever_arm(
    probe: FloatArray,
    omega: FloatArray,
    g_times: list[FloatArray],
    g_values: list[FloatArray],
    r: FloatArray,
) -> FloatArray:
    """``dw/dt x r + w x (w x r)`` on every segment (m/s^2); ``probe`` is an instant in each."""
    wdot = np.empty_like(omega)
    for c in range(3):
        t, v = g_times[c], g_values[c]
        dt = float(np.median(np.diff(t)))
        h = max(1, round(5e-4 / dt))  # +- 0.5 ms
        d = np.empty_like(v)
        d[h:-h] = (v[2 * h :] - v[: -2 * h]) / (t[2 * h :] - t[: -2 * h])
        d[:h] = d[h]
        d[-h:] = d[-h - 1]
        wdot[:, c] = np.interp(probe, t, d)
    return np.asarray(np.cross(wdot, r) + np.cross(omega, np.cross(omega, r)), dtype=float)
