"""The telemetry packet format (version 1): encode, decode and classify datagrams.

Every packet is one UDP datagram, little-endian (``docs/telemetry.md``)::

    header   24 bytes  magic "CVKF", version (u8), kind (u8), flags (u16),
                       session (u32), sequence number (u32), time t_s (f64)
    payload            by kind (below)
    checksum  4 bytes  CRC-32 (zlib) of header and payload

* ``META`` (1): one fragment of the metadata document (UTF-8 JSON: the shot's
  ``shot.json`` and the column order of every table): fragment index (u16),
  fragment count (u16), document length (u32), document CRC-32 (u32),
  fragment length (u16), two reserved bytes, then the fragment's bytes. Sent at
  the start and repeated, so that a receiver that lost some, or started late,
  still gets the whole document.
* ``ROWS`` (2): consecutive rows of one table: table index (u16, the order of
  the document's ``tables``), columns (u16), first row (u32), rows (u16), two
  reserved bytes, then rows x columns float64 values, row by row, in the
  table file's columns and units.
* ``END`` (3): the end of the shot: packets sent before it (u32), tables (u16),
  then the rows sent of every table (u32 each). Sent a few times.

``t_s`` is the newest sample time the packet carries (shot seconds; the
end packet: the last sample time). The sequence number counts every packet of a
session from 0; the session is a random number of the sender's run, so that a
receiver never mixes two runs.

:func:`decode` never raises on a bad datagram: it returns a :class:`Bad` that
says what was wrong (garbage, truncated, corrupt), so that the receiver can
count it and carry on.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

import numpy as np

from cevkf.core.types import FloatArray

MAGIC = b"CVKF"
VERSION = 1
KIND_META = 1
KIND_ROWS = 2
KIND_END = 3
KINDS = {KIND_META: "meta", KIND_ROWS: "rows", KIND_END: "end"}

_HEADER = struct.Struct("<4sBBHIId")
_META = struct.Struct("<HHIIH2x")
_ROWS = struct.Struct("<HHIH2x")
_END = struct.Struct("<IH")
_CRC = struct.Struct("<I")
HEADER_BYTES = _HEADER.size
OVERHEAD_BYTES = _HEADER.size + _CRC.size
MAX_DATAGRAM = 65507

# What a bad datagram was.
GARBAGE = "garbage"  # not a packet of this format (magic, version or kind wrong, too short)
TRUNCATED = "truncated"  # a packet of this format, shorter than its header says
CORRUPT = "corrupt"  # the right length, but the checksum fails (or longer than declared)


@dataclass(frozen=True)
class Header:
    """The fields every packet starts with."""

    kind: int
    session: int
    seq: int
    t_s: float


@dataclass(frozen=True)
class MetaFragment:
    """One fragment of the metadata document."""

    header: Header
    index: int
    count: int
    length: int
    doc_crc: int
    data: bytes


@dataclass(frozen=True)
class Rows:
    """Consecutive rows of one table: ``values`` (rows, columns), file units."""

    header: Header
    table: int
    first_row: int
    values: FloatArray


@dataclass(frozen=True)
class End:
    """End of the shot: packets sent before it, rows sent of every table."""

    header: Header
    packets: int
    rows: tuple[int, ...]


@dataclass(frozen=True)
class Bad:
    """A datagram that is not a valid packet, and why."""

    why: str  # GARBAGE, TRUNCATED or CORRUPT
    detail: str
    size: int


Packet = MetaFragment | Rows | End


def _seal(header: bytes, payload: bytes) -> bytes:
    body = header + payload
    return body + _CRC.pack(zlib.crc32(body))


def _header(kind: int, session: int, seq: int, t_s: float) -> bytes:
    return _HEADER.pack(MAGIC, VERSION, kind, 0, session & 0xFFFFFFFF, seq & 0xFFFFFFFF, t_s)


def encode_meta(
    session: int, seq: int, t_s: float, index: int, count: int, document: bytes, chunk: bytes
) -> bytes:
    """A metadata fragment packet."""
    payload = _META.pack(index, count, len(document), zlib.crc32(document), len(chunk)) + chunk
    return _seal(_header(KIND_META, session, seq, t_s), payload)


def encode_rows(
    session: int, seq: int, t_s: float, table: int, first_row: int, values: FloatArray
) -> bytes:
    """A packet of consecutive rows ``values`` (rows, columns) of table ``table``."""
    v = np.ascontiguousarray(values, dtype="<f8")
    n_rows, n_cols = v.shape
    payload = _ROWS.pack(table, n_cols, first_row, n_rows) + v.tobytes()
    return _seal(_header(KIND_ROWS, session, seq, t_s), payload)


def encode_end(session: int, seq: int, t_s: float, packets: int, rows: list[int]) -> bytes:
    """An end-of-shot packet."""
    payload = _END.pack(packets, len(rows)) + struct.pack(f"<{len(rows)}I", *rows)
    return _seal(_header(KIND_END, session, seq, t_s), payload)


def meta_fragments(document: bytes, max_datagram: int) -> list[bytes]:
    """Split the metadata document into chunks that fit one datagram each."""
    room = max_datagram - OVERHEAD_BYTES - _META.size
    if room < 64:
        raise ValueError(f"a datagram of {max_datagram} bytes leaves no room for metadata")
    return [document[i : i + room] for i in range(0, len(document), room)] or [b""]


def rows_per_packet(n_cols: int, max_datagram: int) -> int:
    """How many rows of ``n_cols`` float64 columns fit one datagram.

    Raises
    ------
    ValueError
        Not even one row fits.
    """
    room = max_datagram - OVERHEAD_BYTES - _ROWS.size
    if room < 8 * n_cols:
        need = OVERHEAD_BYTES + _ROWS.size + 8 * n_cols
        raise ValueError(f"a row of {n_cols} values needs datagrams of {need} bytes at least")
    return min(room // (8 * n_cols), 0xFFFF)


def _expected_size(kind: int, data: bytes) -> int | None:
    """Total size the header and fixed payload declare, or None if they are cut off."""
    start = HEADER_BYTES
    if kind == KIND_META:
        if len(data) < start + _META.size:
            return None
        chunk = int(_META.unpack_from(data, start)[4])
        return start + _META.size + chunk + _CRC.size
    if kind == KIND_ROWS:
        if len(data) < start + _ROWS.size:
            return None
        _table, n_cols, _first, n_rows = _ROWS.unpack_from(data, start)
        return start + _ROWS.size + 8 * int(n_cols) * int(n_rows) + _CRC.size
    if len(data) < start + _END.size:
        return None
    _packets, n_tables = _END.unpack_from(data, start)
    return start + _END.size + 4 * int(n_tables) + _CRC.size


def decode(data: bytes) -> Packet | Bad:
    """A datagram -> the packet it holds, or :class:`Bad` saying what is wrong."""
    size = len(data)
    if size < 4 or data[:4] != MAGIC:
        return Bad(GARBAGE, "no packet magic", size)
    if size < HEADER_BYTES:
        return Bad(TRUNCATED, f"{size} bytes, shorter than a header", size)
    _magic, version, kind, _flags, session, seq, t_s = _HEADER.unpack_from(data, 0)
    if version != VERSION:
        return Bad(GARBAGE, f"format version {version} (this receiver reads {VERSION})", size)
    if kind not in KINDS:
        return Bad(GARBAGE, f"unknown packet kind {kind}", size)
    expected = _expected_size(kind, data)
    if expected is None or size < expected:
        return Bad(TRUNCATED, f"{size} bytes, shorter than its header says", size)
    if _CRC.unpack_from(data, size - _CRC.size)[0] != zlib.crc32(data[: size - _CRC.size]):
        return Bad(CORRUPT, "checksum mismatch", size)
    if size != expected:
        return Bad(CORRUPT, f"{size} bytes, its header says {expected}", size)
    header = Header(kind, session, seq, t_s)
    start = HEADER_BYTES
    if kind == KIND_META:
        index, count, length, doc_crc, _chunk = _META.unpack_from(data, start)
        chunk = data[start + _META.size : size - _CRC.size]
        if count == 0 or index >= count:
            return Bad(CORRUPT, f"metadata fragment {index} of {count}", size)
        return MetaFragment(header, index, count, length, doc_crc, bytes(chunk))
    if kind == KIND_ROWS:
        table, n_cols, first, n_rows = _ROWS.unpack_from(data, start)
        off = start + _ROWS.size
        values = np.frombuffer(data, dtype="<f8", count=n_rows * n_cols, offset=off)
        return Rows(header, table, first, values.reshape(n_rows, n_cols).astype(float))
    packets, n_tables = _END.unpack_from(data, start)
    rows = struct.unpack_from(f"<{n_tables}I", data, start + _END.size)
    return End(header, packets, tuple(int(r) for r in rows))


__all__ = [
    "CORRUPT",
    "GARBAGE",
    "KIND_END",
    "KIND_META",
    "KIND_ROWS",
    "MAGIC",
    "TRUNCATED",
    "VERSION",
    "Bad",
    "End",
    "Header",
    "MetaFragment",
    "Packet",
    "Rows",
    "decode",
    "encode_end",
    "encode_meta",
    "encode_rows",
    "meta_fragments",
    "rows_per_packet",
]
