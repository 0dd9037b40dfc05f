"""The sequence numbers a receiver has seen, as runs: exact, and small for a real stream.

A stream's sequence numbers arrive almost in order with a few gaps (lost
packets), so they are held as sorted, disjoint runs ``[start, end)``: a clean
stream is one run, each loss adds one. Unlike a window of recent numbers, every
number is remembered, so a packet whose number a forged one has left far behind
is still told from a duplicate. Beyond :data:`MAX_RUNS` runs (a flood of
scattered forged numbers) the two lowest runs are joined, the gap between them
taken as seen: the memory stays bounded, and what the join costs — packets of
the gap, should they come, counted as duplicates — is counted in
:attr:`SeqSet.joined`.
"""

from __future__ import annotations

from bisect import bisect_right

MAX_RUNS = 1 << 16


class SeqSet:
    """Non-negative integers as sorted disjoint runs (see the module docstring)."""

    def __init__(self) -> None:
        self._starts: list[int] = []
        self._ends: list[int] = []  # exclusive
        self.joined = 0  # numbers taken as seen by joining runs at the bound

    def __len__(self) -> int:
        """The number of runs."""
        return len(self._starts)

    def __contains__(self, x: int) -> bool:
        i = bisect_right(self._starts, x) - 1
        return i >= 0 and x < self._ends[i]

    def add(self, x: int) -> bool:
        """Add ``x``; whether it was new."""
        starts, ends = self._starts, self._ends
        i = bisect_right(starts, x) - 1  # the run starting at or before x
        if i >= 0 and x < ends[i]:
            return False
        joins_left = i >= 0 and ends[i] == x
        joins_right = i + 1 < len(starts) and starts[i + 1] == x + 1
        if joins_left and joins_right:
            ends[i] = ends[i + 1]
            del starts[i + 1], ends[i + 1]
        elif joins_left:
            ends[i] = x + 1
        elif joins_right:
            starts[i + 1] = x
        else:
            starts.insert(i + 1, x)
            ends.insert(i + 1, x + 1)
            if len(starts) > MAX_RUNS:
                self.joined += starts[1] - ends[0]
                ends[0] = ends[1]
                del starts[1], ends[1]
        return True

    def count_at_least(self, x: int) -> int:
        """How many numbers >= ``x`` are in the set."""
        total = 0
        for k in range(len(self._starts) - 1, -1, -1):
            s, e = self._starts[k], self._ends[k]
            if e <= x:
                break
            total += e - max(s, x)
        return total


__all__ = ["MAX_RUNS", "SeqSet"]
