"""The sender's clock as the receiver sees it: how fast shot time runs on the wall clock.

A sender paces its packets by the shot's timestamps at some speed (1: real time,
as a range's telemetry does; ``cevkf replay --send --speed 0.2``: a fifth of it)
and a packet leaves once its newest sample has been taken, so the freshest
packets satisfy ``arrival ~ offset + t_s / speed`` plus the link's latency. From
the row packets' ``(t_s, arrival)`` the receiver estimates

* ``speed``: the Theil–Sen slope (median of pairwise slopes, robust to bursts
  and to a minority of packets with forged times) of ``t_s`` against arrival
  over the last :data:`WINDOW_S` of wall time, one point per :data:`BIN_S` (the
  bin's first packet: choosing the freshest would let every forged time win its
  bin), once :data:`MIN_SPAN_S` of arrivals are in;
* ``to_wall(t_s)``: ``offset + t_s / speed`` with the offset a low quantile of
  ``arrival - t_s / speed`` over the window (the packets with the least latency).

Before enough packets came the speed is unknown (``None``) and ``to_wall`` uses
speed 1 (as a real-time sender implies) and the same low quantile of
``arrival - t_s``.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

WINDOW_S = 3.0
BIN_S = 0.02
MIN_SPAN_S = 0.25
REFIT_S = 0.1


class SenderClock:
    """Estimate the sender's speed and map shot time to wall time (module docstring)."""

    def __init__(self) -> None:
        # (arrival, t_s) of the freshest packet of every bin, oldest first.
        self._points: deque[tuple[float, float]] = deque()
        self._bin = -math.inf
        self._fit: tuple[float, float] | None = None  # (speed, offset)
        self._fit_at = -math.inf
        self._fallback = math.nan  # the offset at speed 1, before the speed is known

    def observe(self, t_s: float, arrival: float) -> None:
        """A row packet whose newest sample time is ``t_s`` arrived at ``arrival`` (s)."""
        if not (math.isfinite(t_s) and math.isfinite(arrival)):
            return
        b = math.floor(arrival / BIN_S)
        if b == self._bin and self._points:
            return  # the bin's first packet stands for it (a forged time rarely is one)
        self._bin = b
        self._points.append((arrival, t_s))
        while self._points and self._points[0][0] < arrival - WINDOW_S:
            self._points.popleft()
        if len(self._points) <= 2:  # the first packets: map at once
            self._fit_at = -math.inf

    def _refit(self) -> tuple[float, float] | None:
        if len(self._points) < 8:
            return None
        p = np.array(self._points)
        a, t = p[:, 0], p[:, 1]
        if a[-1] - a[0] < MIN_SPAN_S:
            return None
        i, j = np.triu_indices(len(a), k=1)
        da = a[j] - a[i]
        ok = da > 0.5 * BIN_S
        if not ok.any():
            return None
        speed = float(np.median((t[j] - t[i])[ok] / da[ok]))
        if not (math.isfinite(speed) and speed > 0):
            return None
        offset = float(np.quantile(a - t / speed, 0.05))
        return speed, offset

    def _current(self) -> None:
        if not self._points or self._points[-1][0] - self._fit_at < REFIT_S:
            return
        self._fit_at = self._points[-1][0]
        self._fit = self._refit()
        if self._fit is None:  # speed 1 (a real-time sender) until the speed is known
            p = np.array(self._points)
            self._fallback = float(np.quantile(p[:, 0] - p[:, 1], 0.05))

    def speed(self) -> float | None:
        """The sender's speed (shot seconds per wall second), or None while unknown."""
        self._current()
        return None if self._fit is None else self._fit[0]

    def to_wall(self, t_s: float) -> float:
        """When a sample at shot time ``t_s`` was taken, on the receiver's wall clock (nan
        before any packet)."""
        self._current()
        if self._fit is None:
            return self._fallback + t_s
        speed, offset = self._fit
        return offset + t_s / speed


__all__ = ["SenderClock"]
