"""Rows out of order, twice or never: released in order, gaps given up on in time."""

from __future__ import annotations

import numpy as np

from cevkf.telemetry.reorder import TableBuffer


def _rows(first: int, n: int, dt: float = 1e-3) -> np.ndarray:
    r = np.arange(first, first + n, dtype=float)
    return np.column_stack([r * dt, r * 10.0])  # a time column, a value column


def _buf() -> TableBuffer:
    return TableBuffer(2, [0], window_s=5e-3, window_wall_s=0.1)


def test_rows_in_order_are_released_at_once() -> None:
    b = _buf()
    b.insert(0, _rows(0, 4))
    rows, vals = b.release(0.0)
    assert rows.tolist() == [0, 1, 2, 3] and np.array_equal(vals, _rows(0, 4))
    assert b.release(0.0)[0].size == 0


def test_reordered_rows_wait_for_the_gap_to_fill() -> None:
    b = _buf()
    b.insert(0, _rows(0, 2))
    b.insert(4, _rows(4, 2))  # 2, 3 late
    assert b.release(0.0)[0].tolist() == [0, 1]
    b.insert(2, _rows(2, 2))
    assert b.release(0.001)[0].tolist() == [2, 3, 4, 5]
    assert b.rows_given_up == 0 and b.rows_late == 0


def test_a_gap_is_given_up_after_the_window_of_shot_time() -> None:
    b = _buf()
    b.insert(0, _rows(0, 2))
    b.insert(4, _rows(4, 3))  # newest row time 6 ms; the row after the gap 4 ms
    assert b.release(0.0)[0].tolist() == [0, 1]
    b.insert(7, _rows(7, 2))  # newest 8 ms: 4 ms past the gap, not yet 5
    assert b.release(0.0)[0].size == 0
    b.insert(9, _rows(9, 1))  # newest 9 ms: 5 ms past the gap
    assert b.release(0.0)[0].tolist() == [4, 5, 6, 7, 8, 9]
    assert b.rows_given_up == 2
    b.insert(2, _rows(2, 2))  # too late now: kept, counted, not released
    assert b.release(0.0)[0].size == 0 and b.rows_late == 2
    rows, _ = b.received()
    assert rows.tolist() == list(range(10))
    b.finish(12)
    assert b.rows_missing == 2 and b.rows_received == 10


def test_a_gap_is_given_up_after_the_wall_window() -> None:
    b = _buf()
    b.insert(0, _rows(0, 1))
    b.insert(2, _rows(2, 1))
    assert b.release(10.0)[0].tolist() == [0]  # the gap is seen now
    assert b.release(10.05)[0].size == 0
    assert b.release(10.2)[0].tolist() == [2]


def test_duplicates_and_implausible_rows_are_counted_and_ignored() -> None:
    b = _buf()
    b.insert(0, _rows(0, 3))
    b.insert(1, _rows(1, 1) + 99.0)  # a duplicate with other values: the first copy stays
    b.insert(10**9, _rows(0, 1))  # a row number no sender would use
    b.insert(3, np.zeros((1, 5)))  # the wrong number of columns
    rows, vals = b.release(0.0)
    assert rows.tolist() == [0, 1, 2] and np.array_equal(vals, _rows(0, 3))
    assert b.rows_duplicate == 1 and b.rows_implausible == 2


def test_the_end_releases_everything_received() -> None:
    b = _buf()
    b.insert(5, _rows(5, 1))
    b.insert(0, _rows(0, 1))
    assert b.release(0.0)[0].tolist() == [0]
    assert b.release(0.0, final=True)[0].tolist() == [5]
    assert b.rows_given_up == 4


def test_rows_beyond_the_limit_are_not_kept_and_memory_stays_bounded() -> None:
    """Row numbers a packet claims do not decide the memory: at most ``max_rows`` rows."""
    b = TableBuffer(2, [0], window_s=5e-3, window_wall_s=0.1, capacity=10**6, max_rows=5000)
    assert b._values.shape[0] <= 5000
    b.insert(0, _rows(0, 100))
    for first in (4990, 9_000_000, 5000):  # across the limit, far past it, at it
        b.insert(first, _rows(first, 20))
    assert b._values.shape[0] <= 5000 and b.size == 100
    assert b.rows_received == 100 and b.rows_implausible == 60
    b.insert(4980, _rows(4980, 20))  # up to the limit: kept
    assert b.rows_received == 120 and b._values.shape[0] == 5000
