"""Turn a shot's tables into a paced sequence of telemetry packets (``docs/telemetry.md``).

Rows of every table are cut into packets of consecutive rows that fit one
datagram and span at most ``packet_s`` of shot time (latency), each sent when
its newest sample has been taken. The metadata document goes first (its
fragments ``meta_repeat`` times) and again every ``meta_every_s`` of shot
time, so that a receiver started late or one that lost a fragment still gets
it; the end-of-shot packet is sent ``end_repeat`` times after the last row.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from cevkf.core.types import FloatArray
from cevkf.telemetry.faults import FaultInjector
from cevkf.telemetry.packets import (
    encode_end,
    encode_meta,
    encode_rows,
    meta_fragments,
    rows_per_packet,
)

DOCUMENT_FORMAT = "cevkf-telemetry"
DOCUMENT_VERSION = 1


@dataclass(frozen=True)
class SenderTable:
    """One table as it is sent: file column names and units, rows in time order.

    ``time_columns`` index the columns that hold sample times (s): a row is
    complete, and may be sent, at the latest of them.
    """

    name: str
    columns: tuple[str, ...]
    values: FloatArray
    time_columns: tuple[int, ...]

    @property
    def row_time_s(self) -> FloatArray:
        """When every row is complete (s)."""
        out: FloatArray = self.values[:, list(self.time_columns)].max(axis=1)
        return out


def telemetry_document(shot_doc: dict[str, Any], tables: list[SenderTable]) -> bytes:
    """The metadata document: the shot's metadata and every table's columns, in sending order."""
    doc = {
        "format": DOCUMENT_FORMAT,
        "format_version": DOCUMENT_VERSION,
        "shot": shot_doc,
        "tables": [
            {"name": t.name, "columns": list(t.columns), "rows": int(t.values.shape[0])}
            for t in tables
        ],
    }
    return json.dumps(doc, separators=(",", ":")).encode()


@dataclass(frozen=True)
class Scheduled:
    """One packet and when it goes out (shot time), and whether it ends the shot."""

    t_s: float
    data: bytes
    end: bool = False


class Transport(Protocol):
    """Where datagrams go."""

    def send(self, data: bytes) -> None:
        """Send one datagram."""
        ...


def schedule(
    tables: list[SenderTable],
    document: bytes,
    *,
    session: int,
    max_datagram: int = 1400,
    packet_s: float = 5e-4,
    meta_every_s: float = 0.1,
    meta_repeat: int = 3,
    end_repeat: int = 3,
    end_delay_s: float = 0.02,
) -> Iterator[Scheduled]:
    """Every packet of the shot in sending order, sequence numbers assigned."""
    plan: list[tuple[float, int, int, int]] = []  # (send time, table, first row, rows)
    for ti, tab in enumerate(tables):
        t_row = tab.row_time_s
        n = t_row.shape[0]
        per = rows_per_packet(len(tab.columns), max_datagram)
        i = 0
        while i < n:
            j = min(i + per, n)
            span_end = int(np.searchsorted(t_row, t_row[i] + packet_s, side="right"))
            j = max(i + 1, min(j, span_end))
            plan.append((float(t_row[j - 1]), ti, i, j - i))
            i = j
    plan.sort(key=lambda p: (p[0], p[1], p[2]))
    if not plan:
        return
    frags = meta_fragments(document, max_datagram)
    t0 = plan[0][0]
    t_end = plan[-1][0]
    seq = 0

    def meta_round(t: float) -> Iterator[Scheduled]:
        nonlocal seq
        for i, chunk in enumerate(frags):
            yield Scheduled(t, encode_meta(session, seq, t, i, len(frags), document, chunk))
            seq += 1

    for _ in range(meta_repeat):
        yield from meta_round(t0)
    next_meta = t0 + meta_every_s
    for t, ti, first, rows in plan:
        while t >= next_meta:
            yield from meta_round(next_meta)
            next_meta += meta_every_s
        vals = tables[ti].values[first : first + rows]
        yield Scheduled(t, encode_rows(session, seq, t, ti, first, vals))
        seq += 1
    sent = seq
    counts = [int(t.values.shape[0]) for t in tables]
    for k in range(end_repeat):
        t = t_end + end_delay_s * (k + 1)
        yield Scheduled(t, encode_end(session, seq, t_end, sent, counts), end=True)
        seq += 1


@dataclass
class SendStats:
    """What a paced send did."""

    packets: int = 0
    datagrams: int = 0
    bytes: int = 0
    wall_s: float = 0.0
    data_s: float = 0.0
    max_late_s: float = 0.0
    interrupted: bool = False


def send_paced(
    packets: Iterator[Scheduled],
    transport: Transport,
    *,
    speed: float = 1.0,
    injector: FaultInjector | None = None,
    clock: Callable[[], float] = time.perf_counter,
    sleep: Callable[[float], None] = time.sleep,
    should_stop: Callable[[], bool] | None = None,
) -> SendStats:
    """Send the scheduled packets at ``speed`` times real time (faults before the end packets)."""
    stats = SendStats()
    wall0: float | None = None
    t0 = 0.0
    flushed = False
    for pk in packets:
        if should_stop is not None and should_stop():
            stats.interrupted = True
            break
        if wall0 is None:
            wall0, t0 = clock(), pk.t_s
        due = wall0 + (pk.t_s - t0) / speed
        now = clock()
        if due - now > 2e-4:
            sleep(due - now)
            now = clock()
        stats.max_late_s = max(stats.max_late_s, now - due)
        out = [pk.data]
        if pk.end and injector is not None and not flushed:
            out = injector.flush() + out
            flushed = True
        elif injector is not None and not pk.end:
            out = injector.process(pk.data)
        for d in out:
            transport.send(d)
            stats.datagrams += 1
            stats.bytes += len(d)
        stats.packets += 1
        stats.data_s = pk.t_s - t0
    if injector is not None and not flushed:
        for d in injector.flush():
            transport.send(d)
            stats.datagrams += 1
    stats.wall_s = 0.0 if wall0 is None else clock() - wall0
    if math.isnan(stats.max_late_s):  # pragma: no cover
        stats.max_late_s = 0.0
    return stats


__all__ = [
    "DOCUMENT_FORMAT",
    "DOCUMENT_VERSION",
    "Scheduled",
    "SendStats",
    "SenderTable",
    "Transport",
    "schedule",
    "send_paced",
    "telemetry_document",
]
