"""Receive telemetry packets: classify and count every datagram, rebuild tables in row order.

:class:`TelemetryReceiver` reads every datagram waiting on its socket, decodes
it (:func:`cevkf.telemetry.packets.decode`) and counts it under exactly one
heading:

=============  ==============================================================
``garbage``    not a packet of this format
``truncated``  a packet cut short
``corrupt``    the right length but a wrong checksum
``foreign``    a valid packet of another sender run (session)
``duplicate``  a sequence number already received (every number is
               remembered, :class:`~cevkf.telemetry.seqset.SeqSet`, so a packet
               a forged number left far behind is still told from a duplicate)
``implausible`` valid, but its sequence number jumps more than
               :data:`MAX_SEQ_JUMP` past the newest, or an end packet that
               declares fewer packets or rows than were received
``dropped``    valid, before any usable document, beyond what is kept for it
               (:data:`MAX_EARLY_BYTES`)
``refused``    a fragment of a metadata document refused before the lock
``reordered``  valid, new, but older than the newest sequence number seen
``in_order``   valid, new, newest so far
=============  ==============================================================

Memory is bounded whatever the packets claim: the packets kept before a usable
document (:data:`MAX_EARLY_BYTES`), the documents in progress, the sequence numbers
remembered (runs, at most :data:`cevkf.telemetry.seqset.MAX_RUNS`), and every
table's rows (:func:`table_row_limit`:
the rows the sender declared and 1024 more, within :data:`MAX_RECEIVED_BYTES` for
all tables; rows beyond are counted in the table's ``rows_implausible``).

and, once the end-of-shot packet (or the highest sequence number) says how
many were sent, ``lost``: sequence numbers never received intact.

The receiver locks onto the session whose metadata document is first whole
(its CRC-32 matching), readable and accepted by the caller's ``validate``;
until then it keeps every session's packets (within :data:`MAX_EARLY_BYTES`,
at most :data:`MAX_DOCUMENTS` documents in progress), so neither a foreign
packet nor an unusable document sent first takes the reception: a document
refused is noted and counted (``rejected_documents``) and the receiver waits
for another. The kept packets of the locked session are then taken in their
order of arrival; the other sessions' count as ``foreign``. Rows go into one
:class:`~cevkf.telemetry.reorder.TableBuffer` per table, which releases them
in row order. The end packet kept is the latest plausible one (the sender's
comes last), and a packet it says was never sent discards it, so an end
forged early does not decide what was sent.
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
    Packet,
    Rows,
    decode,
)
from cevkf.telemetry.reorder import TableBuffer
from cevkf.telemetry.sender import DOCUMENT_FORMAT, DOCUMENT_VERSION
from cevkf.telemetry.sender_clock import SenderClock
from cevkf.telemetry.seqset import SeqSet

# What a metadata document may declare: as many columns as a shot's table may hold
# (cevkf.shot.io.MAX_COLUMNS), and rows for 2.4 hours at full rate (11 500 a second).
MAX_DECLARED_COLUMNS = 2000
MAX_DECLARED_ROWS = 100_000_000
# Packets kept before a usable document arrives (their datagram bytes), the documents
# assembled at once, and the largest document: bounds on what a stream with no usable
# metadata, or a flood of fragments, can take.
MAX_EARLY_BYTES = 64 * 2**20
# What the tables' rows may take in all (their values, 8 bytes each, and 9 bytes of
# bookkeeping a row), shared equally between the document's tables; a table the sender
# declared the rows of holds those and 1024 more at most.
MAX_RECEIVED_BYTES = 2 * 2**30
MAX_DOCUMENTS = 8
MAX_DOCUMENT_BYTES = 16 * 2**20
# Sequence numbers remembered behind the newest (duplicates are told within them), and the
# largest forward jump believed (a million packets: minutes of a full-rate stream).
MAX_SEQ_JUMP = 1 << 20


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
    implausible: int = 0
    dropped: int = 0
    refused: int = 0
    reordered: int = 0
    in_order: int = 0
    meta_fragments: int = 0
    rows_packets: int = 0
    end_packets: int = 0
    lost: int = 0
    sent: int | None = None
    rejected_documents: int = 0
    examples: list[str] = field(default_factory=list)
    # Why each refused document was refused (the first few).
    rejections: list[str] = field(default_factory=list)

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


def table_row_limit(table: TableInfo, n_tables: int) -> int:
    """The rows of ``table`` the receiver keeps at most (see :data:`MAX_RECEIVED_BYTES`)."""
    by_memory = MAX_RECEIVED_BYTES // max(n_tables, 1) // (8 * max(len(table.columns), 1) + 9)
    if table.rows is not None and table.rows >= 0:
        return int(min(table.rows + 1024, by_memory))
    return int(by_memory)


def document_time_columns(shot: dict[str, Any]) -> set[str]:
    """The columns of a shot document's tables that hold times (s): every channel's
    ``time_column`` and the radar's ``t_s``. Not every name ending in ``_s``: a gyro's
    value column is ``gx_deg_s`` (taken as a time, its degrees per second made every gap
    of the table look too old to wait for)."""
    out = {"t_s"}
    for c in shot.get("channels") or []:
        if isinstance(c, dict) and isinstance(c.get("time_column"), str):
            out.add(c["time_column"])
    return out


class TelemetryReceiver:
    """Packets from a socket -> counted datagrams, the metadata, tables in row order.

    Parameters
    ----------
    sock : socket.socket or None
        A bound, non-blocking UDP socket (None: datagrams are given to :meth:`handle`,
        as a journal's are on recovery).
    window_s, window_wall_s : float
        How long a gap in a table's rows is waited for (shot time, wall time).
    clock : callable
        Wall clock (s).
    validate : callable, optional
        ``validate(shot, tables)`` raises :class:`MetadataError` (or ``ValueError``) for a
        readable document the caller cannot use (a shot with no taps, say): the receiver
        then waits for another document instead of locking onto it.
    """

    def __init__(
        self,
        sock: socket.socket | None,
        *,
        window_s: float = 5e-3,
        window_wall_s: float = 0.02,
        clock: Callable[[], float] = time.perf_counter,
        validate: Callable[[dict[str, Any], list[TableInfo]], None] | None = None,
    ) -> None:
        self.sock = sock
        self.window_s = window_s
        self.window_wall_s = window_wall_s
        self.clock = clock
        self.validate = validate
        self.counts = ReceiverCounts()
        self.session: int | None = None
        # Sequence numbers received (packets other than end packets), and how many.
        self._seen = SeqSet()
        self._end_seqs: set[int] = set()
        self._unique = 0
        self._max_seq = -1
        # Before the lock: documents being assembled, by (session, length, crc), and every
        # session's packets in their order of arrival (decoded, arrival time).
        self._frags: dict[tuple[int, int, int], dict[int, bytes]] = {}
        self._pre: list[tuple[Packet, float]] = []
        self._pre_bytes = 0
        self._refused: set[tuple[int, int, int]] = set()
        self.shot_doc: dict[str, Any] | None = None
        self.tables: list[TableInfo] = []
        self.buffers: list[TableBuffer] = []
        self.end: End | None = None
        self._end_packets = 0  # its packet count, unwrapped
        self.first_packet_wall: float | None = None
        self.last_packet_wall: float | None = None
        self.metadata_wall: float | None = None
        self.sender_clock = SenderClock()  # the sender's speed and shot time -> wall
        self.idle_s = 0.0  # time spent waiting for datagrams
        # Gets every datagram read off the socket with its arrival time (a journal).
        self.journal: Callable[[bytes, float], None] | None = None

    # --- reading --------------------------------------------------------------------------

    def poll(self, timeout_s: float, max_datagrams: int = 4096) -> int:
        """Wait up to ``timeout_s`` for datagrams, then take all that wait; returns how many."""
        import select

        assert self.sock is not None, "a receiver without a socket is fed by handle()"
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
            now = self.clock()
            if self.journal is not None:
                self.journal(data, now)
            self.handle(data, now)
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
            self._before_lock(pk, data, now)
            return
        if h.session != self.session:
            c.foreign += 1
            c.note(f"datagram {c.datagrams}: packet of another session ({h.session:#010x})")
            return
        self._accept(pk, now)

    def _before_lock(self, pk: Packet, data: bytes, now: float) -> None:
        """Keep a packet until a document says which session is the shot's."""
        c = self.counts
        if self._pre_bytes + len(data) > MAX_EARLY_BYTES:
            c.dropped += 1
            c.note(f"datagram {c.datagrams}: no usable metadata yet and "
                   f"{MAX_EARLY_BYTES >> 20} MB of packets kept: dropped")  # fmt: skip
            return
        self._pre.append((pk, now))
        self._pre_bytes += len(data)
        if isinstance(pk, MetaFragment):
            doc = self._assemble(pk)
            if doc is not None:
                self._lock(pk.header.session, *doc)

    def _assemble(self, pk: MetaFragment) -> tuple[dict[str, Any], list[TableInfo]] | None:
        """Add a fragment; a whole, readable and accepted document, or None."""
        c = self.counts
        if pk.length > MAX_DOCUMENT_BYTES:
            c.note(f"metadata fragment announces a {pk.length}-byte document (at most "
                   f"{MAX_DOCUMENT_BYTES}): ignored")  # fmt: skip
            return None
        key = (pk.header.session, pk.length, pk.doc_crc)
        if key not in self._frags and len(self._frags) >= MAX_DOCUMENTS:
            self._frags.pop(next(iter(self._frags)))  # the oldest document in progress
        parts = self._frags.setdefault(key, {})
        parts[pk.index] = pk.data
        if len(parts) < pk.count or not all(i in parts for i in range(pk.count)):
            return None
        data = b"".join(parts[i] for i in range(pk.count))
        self._frags.pop(key, None)
        if len(data) != pk.length or zlib.crc32(data) != pk.doc_crc:
            c.note("metadata fragments do not make the document they announce")
            return None
        try:
            shot, tables = parse_document(data)
            if self.validate is not None:
                self.validate(shot, tables)
        except ValueError as exc:  # MetadataError, or the caller's refusal
            self._refused.add(key)
            c.rejected_documents += 1
            if len(c.rejections) < 5:
                c.rejections.append(f"session {pk.header.session:#010x}: {exc}")
            c.note(f"metadata document of session {pk.header.session:#010x} refused: {exc}")
            return None
        return shot, tables

    def _lock(self, session: int, shot: dict[str, Any], tables: list[TableInfo]) -> None:
        """Take ``session``'s document, then its kept packets in their order of arrival."""
        self.session = session
        self.shot_doc = shot
        self.tables = tables
        self.metadata_wall = self.clock()
        self.buffers = []
        names = document_time_columns(shot)
        for t in tables:
            tcols = [i for i, name in enumerate(t.columns) if name in names]
            cap = min(t.rows, 1_000_000) + 16 if t.rows is not None and t.rows >= 0 else 1024
            self.buffers.append(
                TableBuffer(
                    len(t.columns),
                    tcols,
                    self.window_s,
                    self.window_wall_s,
                    cap,
                    max_rows=table_row_limit(t, len(tables)),
                )
            )
        kept, self._pre, self._pre_bytes, self._frags = self._pre, [], 0, {}
        for pk, now in kept:
            if pk.header.session != session:
                self.counts.foreign += 1
                continue
            if isinstance(pk, MetaFragment) and (session, pk.length, pk.doc_crc) in self._refused:
                self.counts.refused += 1  # not the stream's: its sequence numbers are not
                continue
            self._accept(pk, now)
        self._refused = set()

    def _unwrap(self, value: int) -> int:
        """A 32-bit sequence number (or count) as the integer nearest the newest one: a
        session longer than 2**32 packets wraps its numbers, the receiver does not."""
        value &= 0xFFFFFFFF
        ref = self._max_seq
        if ref < 0:
            return value  # the first: taken as it is
        out = (ref & ~0xFFFFFFFF) | value
        if out < ref - (1 << 31):
            out += 1 << 32
        elif out > ref + (1 << 31) and out >= 1 << 32:
            out -= 1 << 32
        return out

    def _accept(self, pk: Packet, now: float) -> None:
        """A valid packet of the locked session: sequence bookkeeping, then its content."""
        c = self.counts
        h = pk.header
        seq = self._unwrap(h.seq)
        if self._max_seq >= 0 and seq > self._max_seq + MAX_SEQ_JUMP:
            c.implausible += 1
            c.note(f"packet {h.seq}: {seq - self._max_seq} past the newest "
                   f"({self._max_seq}; at most {MAX_SEQ_JUMP}): dropped")  # fmt: skip
            return
        # End packets have sequence numbers of their own to be told apart by: one forged
        # with a data packet's number must not make that packet a duplicate.
        is_end = isinstance(pk, End)
        if seq in (self._end_seqs if is_end else self._seen):
            c.duplicate += 1
            return
        end_packets = self._unwrap(pk.packets) if isinstance(pk, End) else 0
        if isinstance(pk, End) and not self._plausible_end(pk, seq, end_packets):
            c.implausible += 1
            return
        if is_end:
            if len(self._end_seqs) >= 4096:  # a flood of plausible ends: the newest matter
                self._end_seqs = set()
            self._end_seqs.add(seq)
        else:
            self._seen.add(seq)
            self._unique += 1
        if seq < self._max_seq:
            c.reordered += 1
        else:
            c.in_order += 1
            # An end does not move the newest data packet (a forged one would make the rest
            # of the stream look late).
            self._max_seq = self._max_seq if is_end else seq
        if self.end is not None and not is_end and seq >= self._end_packets:
            # A packet the end said was never sent: that end was not the sender's last word.
            c.note(f"packet {h.seq} comes after an end packet that counted {self.end.packets}: "
                   "that end is ignored")  # fmt: skip
            self.end = None
        if self.first_packet_wall is None:
            self.first_packet_wall = now
        self.last_packet_wall = now
        if isinstance(pk, MetaFragment):
            c.meta_fragments += 1  # the document is whole already: a repeat
        elif isinstance(pk, Rows):
            c.rows_packets += 1
            self.sender_clock.observe(h.t_s, now)
            self._rows(pk)
        else:
            c.end_packets += 1
            self.end = pk  # the latest plausible end (the sender's comes last)
            self._end_packets = end_packets

    def _plausible_end(self, pk: End, seq: int, packets: int) -> bool:
        """An end packet that declares at least what was received (packets and rows);
        ``seq`` and ``packets`` are its numbers unwrapped."""
        got_rows = [b.rows_received for b in self.buffers]
        # The sender's end follows every packet it counts (its sequence number is that count).
        short = (
            packets < self._unique
            or seq < packets
            or any(r < g for r, g in zip(pk.rows, got_rows, strict=False))
        )
        if short:
            self.counts.note(f"end packet {pk.header.seq} declares {pk.packets} packets and rows "
                             f"{list(pk.rows)}, fewer than received: ignored")  # fmt: skip
        return not short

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
        sent = self._end_packets if self.end is not None else self._max_seq + 1
        c.sent = int(sent)
        # Packets received with sequence numbers the end says were sent (end packets are not
        # counted).
        got = self._unique - self._seen.count_at_least(sent)
        c.lost = max(int(sent) - got, 0)
        totals = self.end.rows if self.end is not None else ()
        for i, buf in enumerate(self.buffers):
            buf.finish(totals[i] if i < len(totals) else None)


__all__ = [
    "MetadataError",
    "ReceiverCounts",
    "TableInfo",
    "TelemetryReceiver",
    "document_time_columns",
    "parse_document",
]
