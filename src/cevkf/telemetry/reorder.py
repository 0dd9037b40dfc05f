"""Rows of one table as they arrive — out of order, twice, or never — released in order.

A :class:`TableBuffer` stores every row it is given at its row number and
releases rows in row order: the next row as soon as it is there; a gap (rows
not received) once the rows after it reach ``window_s`` of shot time past the
gap, or ``window_wall_s`` of wall time after the gap was first seen, or at the
end. Released-over rows that arrive later are kept (the recorded shot holds
everything received) but counted as late and not released.

Its memory is bounded by ``max_rows`` (the receiver derives it from the rows the
sender declared and :data:`cevkf.telemetry.receiver.MAX_RECEIVED_BYTES`), never by
a row number a packet claims: rows beyond it, or further than :data:`MAX_ROW_JUMP`
past the highest row seen, are counted as implausible and not kept.
"""

from __future__ import annotations

import numpy as np

from cevkf.core.types import FloatArray

# A row number further than this beyond the highest seen is not believed (a corrupt
# header that passed the checksum would otherwise make the buffer allocate gigabytes).
MAX_ROW_JUMP = 10_000_000


class TableBuffer:
    """Reordering buffer of one table (see the module docstring).

    Parameters
    ----------
    n_cols : int
        Values per row.
    time_cols : sequence of int
        Columns holding sample times (s); a row's time is the latest of them.
    window_s, window_wall_s : float
        How long a gap is waited for, in shot time and in wall time.
    capacity : int
        Rows to make room for at the start (the sender's count, when known).
    max_rows : int, optional
        Row numbers at or beyond this are not kept (counted in ``rows_implausible``).
    """

    def __init__(
        self,
        n_cols: int,
        time_cols: list[int],
        window_s: float,
        window_wall_s: float,
        capacity: int = 1024,
        max_rows: int | None = None,
    ) -> None:
        self.n_cols = n_cols
        self.time_cols = np.asarray(time_cols, dtype=np.int64)
        self.window_s = float(window_s)
        self.window_wall_s = float(window_wall_s)
        self.max_rows = None if max_rows is None else max(int(max_rows), 1)
        cap = max(int(capacity), 16)
        if self.max_rows is not None:
            cap = min(cap, self.max_rows)
        self._values = np.empty((cap, n_cols))
        self._present = np.zeros(cap, dtype=bool)
        self._row_t = np.full(cap, np.nan)
        self.size = 0  # one past the highest row number received
        self.next = 0  # next row to release
        self.newest_t = -np.inf
        self._gap_seen_wall: float | None = None
        self.rows_received = 0
        self.rows_duplicate = 0
        self.rows_late = 0
        self.rows_given_up = 0  # rows released over (a gap), whether they came later or not
        self.rows_missing = 0  # rows never received (known at the end)
        self.rows_implausible = 0

    def _reserve(self, n: int) -> None:
        cap = self._values.shape[0]
        if n <= cap:
            return
        while cap < n:
            cap *= 2
        if self.max_rows is not None:
            cap = min(cap, self.max_rows)
        for name, fill in (("_values", None), ("_present", False), ("_row_t", np.nan)):
            old = getattr(self, name)
            new = np.empty((cap, *old.shape[1:]), dtype=old.dtype)
            new[: old.shape[0]] = old
            if fill is not None:
                new[old.shape[0] :] = fill
            setattr(self, name, new)

    def insert(self, first_row: int, values: FloatArray) -> None:
        """Rows ``first_row, first_row + 1, ...`` (values ``(rows, n_cols)``)."""
        n = values.shape[0]
        if n == 0:
            return
        if (
            values.shape[1] != self.n_cols
            or first_row + n > self.size + MAX_ROW_JUMP
            or (self.max_rows is not None and first_row + n > self.max_rows)
        ):
            self.rows_implausible += n
            return
        end = first_row + n
        self._reserve(end)
        t = values[:, self.time_cols].max(axis=1) if self.time_cols.size else np.zeros(n)
        if first_row >= self.size:  # new rows beyond all others (the usual case)
            self._values[first_row:end] = values
            self._present[first_row:end] = True
            self._row_t[first_row:end] = t
            self.rows_received += n
        else:
            rows = np.arange(first_row, end)
            dup = self._present[rows]
            new = ~dup
            self.rows_duplicate += int(dup.sum())
            self.rows_late += int(((rows < self.next) & new).sum())
            self.rows_received += int(new.sum())
            sel = rows[new]
            self._values[sel] = values[new]
            self._present[sel] = True
            self._row_t[sel] = t[new]
        self.newest_t = max(self.newest_t, float(t.max()))
        self.size = max(self.size, end)

    def release(self, now_wall: float, final: bool = False) -> tuple[np.ndarray, FloatArray]:
        """Rows that can be handed on now, in order: their numbers and values."""
        start = self.next
        out: list[np.ndarray] = []
        while self.next < self.size:
            present = self._present[self.next : self.size]
            if present[0]:
                # The run of rows present from here.
                gap = np.flatnonzero(~present)
                end = self.next + (int(gap[0]) if gap.size else present.shape[0])
                out.append(np.arange(self.next, end))
                self.next = end
                self._gap_seen_wall = None
                continue
            after = np.flatnonzero(present)
            if after.size == 0:
                break
            j = self.next + int(after[0])
            if self._gap_seen_wall is None:
                self._gap_seen_wall = now_wall
            waited = now_wall - self._gap_seen_wall
            if (
                final
                or self.newest_t - float(self._row_t[j]) >= self.window_s
                or waited >= self.window_wall_s
            ):
                self.rows_given_up += j - self.next
                self.next = j
                self._gap_seen_wall = None
                continue
            break
        del start
        if not out:
            return np.zeros(0, dtype=np.int64), np.zeros((0, self.n_cols))
        rows = np.concatenate(out)
        return rows, self._values[rows].copy()

    def finish(self, total_rows: int | None = None) -> None:
        """The end: rows never received, of ``total_rows`` (the sender's count) if known."""
        total = self.size if total_rows is None else max(int(total_rows), self.size)
        self.rows_missing = total - self.rows_received

    def received(self) -> tuple[np.ndarray, FloatArray]:
        """Every row received (released or late), in row order."""
        rows = np.flatnonzero(self._present[: self.size])
        return rows, self._values[rows].copy()


__all__ = ["MAX_ROW_JUMP", "TableBuffer"]
