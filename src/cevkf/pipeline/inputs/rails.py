"""Sensor rails of many channels at once: the shot format's saturated / out-of-range rules.

:class:`Rails` holds what :class:`cevkf.shot.model.Channel` derives from a
channel's range and resolution — the rails, how far beyond a rail a sample
still counts as at it (a few LSB), the rounding allowance inside it — as
arrays over channels, so that a block of rows of several channels is
screened with a few array operations instead of one object per channel and
block (live streams screen small blocks a thousand times a second). A test
holds the results equal to ``Channel.saturated`` and ``Channel.out_of_range``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cevkf.core.types import FloatArray
from cevkf.shot.model import PHYSICAL_LIMIT, Channel


@dataclass(frozen=True)
class Rails:
    """Rails of channels ``(n,)``: lower, upper, tolerance beyond, rounding allowance inside."""

    lo: FloatArray
    hi: FloatArray
    tol: FloatArray
    eps: FloatArray
    limit: FloatArray

    @classmethod
    def of(cls, channels: Sequence[Channel]) -> Rails:
        lo = np.array([c.range_lo for c in channels], dtype=float)
        hi = np.array([c.range_hi for c in channels], dtype=float)
        tol = np.array([c.range_tolerance for c in channels], dtype=float)
        span = hi - lo
        # Channel._rail_eps: rounding may leave a rail sample a hair inside.
        eps = np.where(np.isfinite(span), 1e-9 * np.where(np.isfinite(span), span, 0.0), 0.0)
        limit = np.array([PHYSICAL_LIMIT.get(c.kind, np.inf) for c in channels], dtype=float)
        return cls(lo, hi, tol, eps, limit)

    def saturated(self, v: FloatArray) -> np.ndarray:
        """Samples ``(rows, n)`` at a rail (within the tolerance on either side)."""
        low = (v <= self.lo + self.eps) & (v >= self.lo - self.tol)
        high = (v >= self.hi - self.eps) & (v <= self.hi + self.tol)
        out: np.ndarray = low | high
        return out

    def out_of_range(self, v: FloatArray) -> np.ndarray:
        """Samples ``(rows, n)`` beyond a rail by more than the tolerance, or beyond physics."""
        out: np.ndarray = (
            (v < self.lo - self.tol) | (v > self.hi + self.tol) | (np.abs(v) > self.limit)
        )
        return out


__all__ = ["Rails"]
