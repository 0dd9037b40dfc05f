"""Radio-link faults for testing a receiver: loss, reordering, duplicates, truncation, garbage.

:class:`FaultInjector` sits between a sender and its socket. Every packet
gets at most one fault, drawn with an explicit :class:`numpy.random.Generator`
(reproducible):

* **loss**: not sent;
* **truncation**: only a random prefix (at least its 4 magic bytes) is sent (the
  packet is lost too);
* **corruption**: one bit of its sample values flipped (the checksum catches it;
  the packet is lost too);
* **duplication**: sent twice (the copy one to three packets later);
* **reordering**: held back and sent after the next one to eight packets;

and between packets **garbage** datagrams (random bytes) are inserted. The
injector counts what it did, so that a test can hold the receiver's counts
against them.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from cevkf.telemetry.packets import HEADER_BYTES


@dataclass
class FaultCounts:
    """What the injector did."""

    packets: int = 0
    sent: int = 0
    lost: int = 0
    truncated: int = 0
    corrupted: int = 0
    duplicated: int = 0
    reordered: int = 0
    garbage: int = 0


@dataclass
class FaultInjector:
    """Apply link faults to a stream of datagrams (see the module docstring).

    Attributes
    ----------
    rng : numpy.random.Generator
    loss, truncate, corrupt, duplicate, reorder : float
        Probability of each fault per packet (they exclude each other).
    garbage : float
        Probability of a garbage datagram after a packet.
    protect : int
        Header bytes that corruption leaves alone (the flipped bit is a sample
        value's, as a bit error in a telemetry word would be).
    """

    rng: np.random.Generator
    loss: float = 0.0
    truncate: float = 0.0
    corrupt: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    garbage: float = 0.0
    protect: int = HEADER_BYTES + 16
    counts: FaultCounts = field(default_factory=FaultCounts)
    _held: deque[tuple[int, bytes]] = field(default_factory=deque)
    _later: deque[tuple[int, bytes]] = field(default_factory=deque)

    def __post_init__(self) -> None:
        total = self.loss + self.truncate + self.corrupt + self.duplicate + self.reorder
        if (
            total > 1.0
            or min(
                self.loss, self.truncate, self.corrupt, self.duplicate, self.reorder, self.garbage
            )
            < 0.0
        ):
            raise ValueError("fault probabilities must be >= 0 and add up to at most 1")

    def _garbage(self) -> bytes:
        n = int(self.rng.integers(1, 200))
        data = self.rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        if data[:4] == b"CVKF":  # pragma: no cover - 1 in 4 billion
            data = b"X" + data[1:]
        return data

    def _due(self, out: list[bytes]) -> None:
        """Datagrams held back whose turn has come (counted in packets sent since)."""
        for queue in (self._held, self._later):
            keep: deque[tuple[int, bytes]] = deque()
            while queue:
                left, data = queue.popleft()
                if left <= 0:
                    out.append(data)
                else:
                    keep.append((left, data))
            queue.extend(keep)

    def _tick(self) -> None:
        for queue in (self._held, self._later):
            for i, (left, data) in enumerate(queue):
                queue[i] = (left - 1, data)

    def process(self, packet: bytes) -> list[bytes]:
        """The datagrams to put on the wire now for ``packet`` (possibly none)."""
        c = self.counts
        c.packets += 1
        out: list[bytes] = []
        u = float(self.rng.random())
        edges = np.cumsum([self.loss, self.truncate, self.corrupt, self.duplicate, self.reorder])
        sent_intact = False
        if u < edges[0]:
            c.lost += 1
        elif u < edges[1]:
            c.truncated += 1
            # At least the magic stays: a shorter stub could not be told from garbage.
            cut = int(self.rng.integers(4, len(packet)))
            out.append(packet[:cut])
        elif u < edges[2]:
            c.corrupted += 1
            if len(packet) > self.protect + 4:
                pos = int(self.rng.integers(self.protect, len(packet) - 4))
                bit = int(self.rng.integers(0, 8))
                b = bytearray(packet)
                b[pos] ^= 1 << bit
                out.append(bytes(b))
            else:  # nothing but header: flip the checksum
                b = bytearray(packet)
                b[-1] ^= 1
                out.append(bytes(b))
        elif u < edges[3]:
            c.duplicated += 1
            out.append(packet)
            sent_intact = True
            self._later.append((int(self.rng.integers(1, 4)), packet))
        elif u < edges[4]:
            c.reordered += 1
            self._held.append((int(self.rng.integers(1, 9)), packet))
        else:
            out.append(packet)
            sent_intact = True
        if sent_intact:
            self._tick()
        self._due(out)
        if float(self.rng.random()) < self.garbage:
            c.garbage += 1
            out.append(self._garbage())
        c.sent += len(out)
        return out

    def flush(self) -> list[bytes]:
        """Everything still held back (the end of the stream)."""
        out = [d for _, d in self._held] + [d for _, d in self._later]
        self._held.clear()
        self._later.clear()
        self.counts.sent += len(out)
        return out


__all__ = ["FaultCounts", "FaultInjector"]
