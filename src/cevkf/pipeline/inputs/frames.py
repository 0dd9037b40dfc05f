"""Group the tap samples of a shot into epochs (telemetry frames), whatever their word offsets.

Both the batch method (one instant per frame) and the sequential estimators
(one epoch per frame, every sample at its own time) start here, so that they
see the same instants.

The shot format promises that channels of one table share its rows, and that
the telemetry table has one row per minor frame (lost frames are absent
rows): when every tap channel lives in one table, a row is a frame. Taps
spread over several tables (other recording systems) are matched to the
frames of the channel with the most samples by time: each channel's typical
offset from it is removed and every sample goes to the nearest frame within
half a frame period; samples with no frame there are left out and counted.

An epoch's instant is its frame's mean tap sample time: the anchor time plus
the mean of the taps' typical offsets, so that it does not jump when a tap
is missing from one frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cevkf.core.types import FloatArray
from cevkf.errors import InputError
from cevkf.shot.model import Channel, Shot


@dataclass(frozen=True)
class FrameGroups:
    """Which sample of every tap belongs to which epoch.

    Attributes
    ----------
    epoch_t_s : ndarray (K,)
        Epoch instants (mean tap sample time of the frame).
    index : ndarray of int (K, n)
        Sample index of tap ``j`` in epoch ``k`` within its channel, -1 where
        the frame has no sample of that tap.
    unmatched : ndarray of int (n,)
        Samples of each tap that no frame took.
    by_row : bool
        True when the frames are table rows.
    anchor : int
        The tap whose samples define the frames (every frame has one of them).
    anchor_t_s : ndarray (K,)
        That tap's sample times.
    """

    epoch_t_s: FloatArray
    index: np.ndarray
    unmatched: np.ndarray
    by_row: bool
    anchor: int
    anchor_t_s: FloatArray

    @property
    def n_epochs(self) -> int:
        """K."""
        return int(self.epoch_t_s.shape[0])


def tap_channels(shot: Shot) -> list[Channel]:
    """The shot's tap channels in layout order; every tap of the layout must have one."""
    chans = []
    for tap in shot.meta.layout.tap_ids:
        if tap not in shot.channels:
            raise InputError(f"shot has no channel for tap {tap!r} of its layout")
        chans.append(shot.channels[tap])
    return chans


def group_frames(shot: Shot) -> FrameGroups:
    """Frames of the shot's tap channels (see the module docstring)."""
    chans = tap_channels(shot)
    n = len(chans)
    lengths = {c.t_s.shape[0] for c in chans}
    tables = {c.table for c in chans}
    if len(tables) == 1 and len(lengths) == 1:
        times = np.column_stack([c.t_s for c in chans])
        kk = times.shape[0]
        index = np.tile(np.arange(kk), (n, 1)).T
        return FrameGroups(times.mean(axis=1), index, np.zeros(n, dtype=int), True, 0, chans[0].t_s)
    anchor = int(np.argmax([c.t_s.shape[0] for c in chans]))
    ta = chans[anchor].t_s
    if ta.shape[0] < 2:
        raise InputError(f"tap channel {chans[anchor].name!r} has fewer than two samples")
    period = float(np.median(np.diff(ta)))
    kk = ta.shape[0]
    index = np.full((kk, n), -1, dtype=np.int64)
    offsets = np.zeros(n)
    unmatched = np.zeros(n, dtype=int)
    for j, c in enumerate(chans):
        near = _nearest(ta, c.t_s)
        offsets[j] = float(np.median(c.t_s - ta[near]))
        t = c.t_s - offsets[j]
        near = _nearest(ta, t)
        dist = np.abs(t - ta[near])
        ok = dist < 0.5 * period
        # A frame takes at most one sample of a tap: the closest.
        order = np.argsort(dist, kind="stable")
        taken = np.zeros(kk, dtype=bool)
        for i in order:
            if ok[i] and not taken[near[i]]:
                taken[near[i]] = True
                index[near[i], j] = i
        unmatched[j] = c.t_s.shape[0] - int(taken.sum())
    t_epoch = ta + float(np.mean(offsets)) - offsets[anchor]
    return FrameGroups(t_epoch, index, unmatched, False, anchor, ta)


def tap_samples(shot: Shot, groups: FrameGroups) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Sample times, readings and usability of every tap in every frame, each (K, n).

    Where a frame has no sample of a tap the time is NaN, the reading 0 and the
    sample unusable; a sample is usable when finite, not saturated and within
    its sensor's range (:meth:`cevkf.shot.model.Channel.unusable`).
    """
    kk, n = groups.index.shape
    t = np.full((kk, n), np.nan)
    y = np.zeros((kk, n))
    usable = np.zeros((kk, n), dtype=bool)
    for j, c in enumerate(tap_channels(shot)):
        idx = groups.index[:, j]
        has = idx >= 0
        t[has, j] = c.t_s[idx[has]]
        v = c.values[idx[has]]
        good = np.isfinite(v) & ~c.unusable()[idx[has]]
        y[has, j] = np.where(good, v, 0.0)
        usable[has, j] = good
    return t, y, usable


def _nearest(grid: FloatArray, t: FloatArray) -> np.ndarray:
    """Index of the nearest element of the sorted ``grid`` for every ``t``."""
    i = np.clip(np.searchsorted(grid, t), 1, grid.shape[0] - 1)
    left = grid[i - 1]
    right = grid[i]
    out: np.ndarray = np.where(np.abs(t - left) <= np.abs(right - t), i - 1, i)
    return out
