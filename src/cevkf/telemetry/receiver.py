"""Receive telemetry packets: classify and count every datagram, rebuild tables in row order.

:class:`TelemetryReceiver` reads every datagram waiting on its socket, decodes
it (:func:`cevkf.telemetry.packets.decode`) and counts it under exactly one
heading:

=============  ==============================================================
``garbage``    not a packet of this format
``truncated``  a packet cut short
``corrupt``    the right length but a wrong checksum
``foreign``    a valid packet of another sender run (session)
``duplicate``  a sequence number already received
``reordered``  valid, new, but older than the newest sequence number seen
``in_order``   valid, new, newest so far
=============  ==============================================================

and, once the end-of-shot packet (or the highest sequence number) says how
many were sent, ``lost``: sequence numbers never received intact. The
receiver locks onto the session of the first valid packet. Metadata fragments
are collected until the document is whole (and its CRC-32 matches); row
packets that come before it are kept and placed when it arrives. Rows go into
one :class:`~cevkf.telemetry.reorder.TableBuffer` per table, which releases
them in row order.
"""

from __future__ import annotations

import json
import socket
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cevkf.core.types import FloatArray
from cevkf.telemetry.packets import (
    CORRUPT,
    GARBAGE,
    MAX_DATAGRAM,
    TRUNCATED,
    Bad,
    End,
    MetaFragment,
    Rows,
    decode,
)
from cevkf.telemetry.reorder import TableBuffer
from cevkf.telemetry.sender import DOCUMENT_FORMAT, DOCUMENT_VERSION

# What a metadata document may declare: as many columns as a shot's table may hold
# (cevkf.shot.io.MAX_COLUMNS), and rows for 2.4 hours at full rate (11 500 a second).
MAX_DECLARED_COLUMNS = 2000
MAX_DECLARED_ROWS = 100_000_000


class MetadataError(ValueError):
    """The metadata document is whole and intact but not a telemetry document we read."""


@dataclass
class ReceiverCounts:
    """Datagrams by what they were (see the module docstring)."""

    datagrams: int = 0
    bytes: int = 0
    garbage: int = 0
    truncated: int = 0
    corrupt: int = 0
    foreign: int = 0
    duplicate: int = 0
    reordered: int = 0
    in_order: int = 0
    meta_fragments: int = 0
    rows_packets: int = 0
    end_packets: int = 0
    lost: int = 0
    sent: int | None = None
    examples: list[str] = field(default_factory=list)

    def note(self, what: str) -> None:
        """Keep the first few bad datagrams' descriptions for the report."""
        if len(self.examples) < 5:
            self.examples.append(what)


@dataclass(frozen=True)
class TableInfo:
    """A table of the telemetry document."""

    name: str
    columns: tuple[str, ...]
    rows: int | None


def parse_document(data: bytes) -> tuple[dict[str, Any], list[TableInfo]]:
    """The shot metadata and the tables of a telemetry document.

    Raises
    ------
    MetadataError
        Not JSON, another format or version, or malformed tables.
    """
    try:
        doc = json.loads(data.decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MetadataError(f"the metadata document is not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != DOCUMENT_FORMAT:
        raise MetadataError(f"the metadata document is not a {DOCUMENT_FORMAT} document")
    if doc.get("format_version") != DOCUMENT_VERSION:
        raise MetadataError(
            f"metadata format version {doc.get('format_version')!r} (this receiver reads "
            f"{DOCUMENT_VERSION})"
        )
    shot = doc.get("shot")
    tables = doc.get("tables")
    if not isinstance(shot, dict) or not isinstance(tables, list):
        raise MetadataError("the metadata document needs 'shot' (object) and 'tables' (list)")
    out = []
    for i, t in enumerate(tables):
        if (
            not isinstance(t, dict)
            or not isinstance(t.get("name"), str)
            or not isinstance(t.get("columns"), list)
            or not all(isinstance(c, str) for c in t["columns"])
        ):
            raise MetadataError(f"metadata tables[{i}] needs 'name' and 'columns' (strings)")
        rows = t.get("rows")
        if len(t["columns"]) > MAX_DECLARED_COLUMNS:
            raise MetadataError(
                f"metadata tables[{i}] ({t['name']!r}) declares {len(t['columns'])} columns "
                f"(at most {MAX_DECLARED_COLUMNS}, as a shot's table)"
            )
        if isinstance(rows, bool) or (rows is not None and not isinstance(rows, int)):
            raise MetadataError(f"metadata tables[{i}] ({t['name']!r}): rows must be an integer")
        if isinstance(rows, int) and not 0 <= rows <= MAX_DECLARED_ROWS:
            raise MetadataError(
                f"metadata tables[{i}] ({t['name']!r}) declares {rows} rows "
                f"(0 to {MAX_DECLARED_ROWS})"
            )
        out.append(TableInfo(t["name"], tuple(t["columns"]), rows))
    return shot, out


class TelemetryReceiver:
    """Packets from a socket -> counted datagrams, the metadata, tables in row order.

    Parameters
    ----------
    sock : socket.socket
        A bound, non-blocking UDP socket.
    window_s, window_wall_s : float
        How long a gap in a table's rows is waited for (shot time, wall time).
    clock : callable
        Wall clock (s).
    """

    def __init__(
        self,
        sock: socket.socket,
        *,
        window_s: float = 5e-3,
        window_wall_s: float = 0.02,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.sock = sock
        self.window_s = window_s
        self.window_wall_s = window_wall_s
        self.clock = clock
        self.counts = ReceiverCounts()
        self.session: int | None = None
        self._seen: set[int] = set()
        self._max_seq = -1
        self._frags: dict[tuple[int, int], dict[int, bytes]] = {}
        self.shot_doc: dict[str, Any] | None = None
        self.tables: list[TableInfo] = []
        self.buffers: list[TableBuffer] = []
        self._early: list[Rows] = []
        self.end: End | None = None
        self.first_packet_wall: float | None = None
        self.last_packet_wall: float | None = None
        self.metadata_wall: float | None = None
        self.clock_offset = float("inf")  # min over packets of (arrival wall - packet t_s)
        self.idle_s = 0.0  # time spent waiting for datagrams

    # --- reading --------------------------------------------------------------------------

    def poll(self, timeout_s: float, max_datagrams: int = 4096) -> int:
        """Wait up to ``timeout_s`` for datagrams, then take all that wait; returns how many."""
        import select

        t0 = self.clock()
        ready, _, _ = select.select([self.sock], [], [], max(timeout_s, 0.0))
        self.idle_s += self.clock() - t0
        if not ready:
            return 0
        n = 0
        while n < max_datagrams:
            try:
                data = self.sock.recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # an ICMP error of an earlier send: ignore
                continue
            n += 1
            self.handle(data, self.clock())
        return n

    def handle(self, data: bytes, now: float) -> None:
        """Classify, count and use one datagram."""
        c = self.counts
        c.datagrams += 1
        c.bytes += len(data)
        pk = decode(data)
        if isinstance(pk, Bad):
            if pk.why == GARBAGE:
                c.garbage += 1
            elif pk.why == TRUNCATED:
                c.truncated += 1
            else:
                assert pk.why == CORRUPT
                c.corrupt += 1
            c.note(f"datagram {c.datagrams} ({pk.size} bytes): {pk.why}: {pk.detail}")
            return
        h = pk.header
        if self.session is None:
            self.session = h.session
        if h.session != self.session:
            c.foreign += 1
            c.note(f"datagram {c.datagrams}: packet of another session ({h.session:#010x})")
            return
        if h.seq in self._seen:
            c.duplicate += 1
            return
        self._seen.add(h.seq)
        if h.seq < self._max_seq:
            c.reordered += 1
        else:
            c.in_order += 1
            self._max_seq = h.seq
        if self.first_packet_wall is None:
            self.first_packet_wall = now
        self.last_packet_wall = now
        if isinstance(pk, MetaFragment):
            c.meta_fragments += 1
            self._meta(pk, now)
        elif isinstance(pk, Rows):
            c.rows_packets += 1
            self.clock_offset = min(self.clock_offset, now - h.t_s)
            if self.shot_doc is None:
                self._early.append(pk)
            else:
                self._rows(pk)
        else:
            c.end_packets += 1
            if self.end is None:
                self.end = pk

    def _meta(self, pk: MetaFragment, now: float) -> None:
        if self.shot_doc is not None:
            return
        key = (pk.length, pk.doc_crc)
        parts = self._frags.setdefault(key, {})
        parts[pk.index] = pk.data
        if len(parts) < pk.count:
            return
        data = b"".join(parts[i] for i in range(pk.count))
        if len(data) != pk.length or zlib.crc32(data) != pk.doc_crc:
            self._frags.pop(key, None)
            self.counts.note("metadata fragments do not make the document they announce")
            return
        shot, tables = parse_document(data)
        self.shot_doc = shot
        self.tables = tables
        self.metadata_wall = now
        self.buffers = []
        for t in tables:
            tcols = [i for i, name in enumerate(t.columns) if name.endswith("_s")]
            cap = min(t.rows, 1_000_000) + 16 if t.rows is not None and t.rows >= 0 else 1024
            self.buffers.append(
                TableBuffer(len(t.columns), tcols, self.window_s, self.window_wall_s, cap)
            )
        for early in self._early:
            self._rows(early)
        self._early = []

    def _rows(self, pk: Rows) -> None:
        if not 0 <= pk.table < len(self.buffers):
            self.counts.note(f"row packet {pk.header.seq} names table {pk.table}")
            return
        self.buffers[pk.table].insert(pk.first_row, pk.values)

    # --- using ----------------------------------------------------------------------------

    def release(self, final: bool = False) -> list[tuple[str, np.ndarray, FloatArray]]:
        """Rows every table can hand on now: ``(table, row numbers, values)``."""
        now = self.clock()
        out = []
        for t, buf in zip(self.tables, self.buffers, strict=True):
            rows, values = buf.release(now, final=final)
            if rows.size:
                out.append((t.name, rows, values))
        return out

    def finish(self) -> None:
        """The end: count the packets and rows that never came."""
        c = self.counts
        sent = self.end.packets if self.end is not None else self._max_seq + 1
        c.sent = int(sent)
        got = sum(1 for s in self._seen if s < sent)
        c.lost = max(int(sent) - got, 0)
        totals = self.end.rows if self.end is not None else ()
        for i, buf in enumerate(self.buffers):
            buf.finish(totals[i] if i < len(totals) else None)


__all__ = ["MetadataError", "ReceiverCounts", "TableInfo", "TelemetryReceiver", "parse_document"]
