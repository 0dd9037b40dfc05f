"""How far a held IMU input drifts from the truth across a gap in its samples.

A held input is the sample nearest in time; its noise density ``sigma^2 dt``
says how wrong one sample is, not how far the true rate or specific force
moves while the sample is held. Within a clean record the hold reaches half a
spacing from its sample and that motion is part of the sample's error budget.
Across a gap — frames lost in a burst, samples dropped as spikes or as out of
range — it reaches much further: a gyro held for 20 ms through a coning
cycle is wrong by a large fraction of the rate, while the filter, told the
sample's noise only, trusts it and loses the flight (issue 19).

The motion is bounded here by the channel's typical slew ``s`` (its rate of
change, from differences over about :data:`SLEW_LAG_S`): ``tau`` from its
sample the held value is off by about ``s tau``, an error correlated over the
hold. It is given as a white noise of density ``8 s^2 (|tau| - tau0)^3`` beyond
``tau0`` (:data:`TAU0_SPACINGS` sample spacings, so a clean record is unchanged),
whose integral over a hold of length ``h`` has the variance ``~ s^2 h^4 / 4``
of the integrated drift ``s h^2 / 2`` at its largest. A segment carries that
density's mean over its span (exact: the integral is a quartic), so the
result does not depend on how other channels cut the hold into segments, and
it needs only the segment's ends and its sample's time: the causal builder
computes it as the batch builder does. It never exceeds what a dead input is
given (:data:`cevkf.pipeline.inputs.imu_inputs.DEAD_NOISE_S` times a saturated
sample's variance): a held value is never less known than no value at all.
"""

from __future__ import annotations

import numba
import numpy as np

from cevkf.core.types import FloatArray

SLEW_LAG_S = 1e-3
TAU0_SPACINGS = 0.75


def typical_slew(t: FloatArray, v: FloatArray, dt: float) -> float:
    """Median |rate of change| of a channel over lags of about :data:`SLEW_LAG_S` (unit/s).

    ``t, v`` are the channel's clean samples in time order; ``dt`` its spacing (s).
    """
    n = t.shape[0]
    if n < 2 or not dt > 0:
        return 0.0
    k = int(min(max(1, round(SLEW_LAG_S / dt)), n - 1))
    span = t[k:] - t[:-k]
    ok = span > 0
    if not ok.any():
        return 0.0
    return float(np.median(np.abs(v[k:] - v[:-k])[ok] / span[ok]))


@numba.njit(cache=True)
def _g(tau: float, tau0: float) -> float:
    """Odd antiderivative / 2 of ``8 (|tau| - tau0)_+^3``: ``sign(tau) (|tau| - tau0)_+^4``."""
    a = abs(tau) - tau0
    if a <= 0.0:
        return 0.0
    return a**4 if tau > 0 else -(a**4)


@numba.njit(cache=True)
def add_hold_drift(
    lo: FloatArray,
    hi: FloatArray,
    t_held: FloatArray,
    slew: FloatArray,
    tau0: FloatArray,
    cap: FloatArray,
    q: FloatArray,
) -> None:
    """Add the drift density of every segment ``[lo[i], hi[i])`` to ``q[i, c]`` in place.

    ``t_held[i, c]`` is the time of the sample channel ``c`` holds there; ``slew``,
    ``tau0`` and ``cap`` per channel (unit/s, s, unit^2 s). Segments with an
    infinite end (before the first cut, after the last) are left alone.
    """
    m, k = q.shape
    for i in range(m):
        a = lo[i]
        b = hi[i]
        if not (np.isfinite(a) and np.isfinite(b)) or b <= a:
            continue
        for c in range(k):
            if slew[c] <= 0.0:
                continue
            ts = t_held[i, c]
            mean = 2.0 * slew[c] ** 2 * (_g(b - ts, tau0[c]) - _g(a - ts, tau0[c])) / (b - a)
            room = cap[c] - q[i, c]
            if room > 0.0:
                q[i, c] += min(mean, room)
