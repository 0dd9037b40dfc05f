"""Arrays that grow at the end in amortised constant time (live telemetry, causal streams)."""

from __future__ import annotations

from typing import Any

import numpy as np


class GrowingArray:
    """A numpy array of rows that can be appended to; :attr:`view` is the filled part.

    Parameters
    ----------
    shape : tuple of int
        Shape of one row (``()`` for a 1-D array of scalars).
    dtype : numpy dtype
    capacity : int
        Rows allocated at first; doubled whenever full.

    The rows allocated are written (zeros) when they are allocated: the
    operating system maps fresh memory page by page on its first write, a
    fault per 4 KiB that costs more than filling it on some machines, and
    that cost belongs where the room is made (a stream's start, room for the
    whole record), not to the appends that follow.
    """

    def __init__(
        self, shape: tuple[int, ...] = (), dtype: Any = float, capacity: int = 1024
    ) -> None:
        self._data = np.empty((max(int(capacity), 1), *shape), dtype=dtype)
        self._data.fill(0)
        self._n = 0

    def __len__(self) -> int:
        return self._n

    @property
    def capacity(self) -> int:
        """Rows allocated."""
        return int(self._data.shape[0])

    @property
    def view(self) -> np.ndarray:
        """The filled rows (a view: valid until the next append)."""
        return self._data[: self._n]

    def _reserve(self, n: int) -> None:
        if n <= self._data.shape[0]:
            return
        cap = self._data.shape[0]
        while cap < n:
            cap *= 2
        new = np.empty((cap, *self._data.shape[1:]), dtype=self._data.dtype)
        new[: self._n] = self._data[: self._n]
        new[self._n :].fill(0)
        self._data = new

    def reserve(self, extra: int) -> np.ndarray:
        """Room for ``extra`` more rows; returns the whole underlying array (fill it past
        ``len(self)``, then :meth:`resize`)."""
        self._reserve(self._n + int(extra))
        return self._data

    def resize(self, n: int) -> None:
        """Set the number of filled rows (after writing into :meth:`reserve`'s array)."""
        if not 0 <= n <= self._data.shape[0]:
            raise ValueError("size beyond the reserved rows")
        self._n = int(n)

    def extend(self, rows: Any) -> None:
        """Append rows (an array of shape ``(k, *shape)``)."""
        k = len(rows)
        n = self._n
        if n + k > self._data.shape[0]:
            self._reserve(n + k)
        self._data[n : n + k] = rows
        self._n = n + k

    def append(self, row: Any) -> None:
        """Append one row."""
        self._reserve(self._n + 1)
        self._data[self._n] = row
        self._n += 1
