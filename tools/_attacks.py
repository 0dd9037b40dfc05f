"""Crafted-packet attacks on ``cevkf live`` for ``tools/loopback_faults.py --scenarios``.

Every packet here is built from the documented format (docs/telemetry.md) by this
file itself, with ``struct`` and ``zlib``: nothing of ``cevkf.telemetry`` is used to
make them, so the receiver is attacked by an independent writer of the format.

A :class:`Proxy` sits between ``cevkf replay --send`` and ``cevkf live``: it takes
the sender's datagrams, learns the session and the metadata document from them
(as any receiver could), and hands every datagram to a scenario, which returns
what goes on to the receiver (changed, re-sealed, with packets of its own).
"""

from __future__ import annotations

import json
import socket
import struct
import threading
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

HEADER = struct.Struct("<4sBBHIId")  # magic, version, kind, flags, session, seq, t_s
META = struct.Struct("<HHIIH2x")  # index, count, document length, document CRC, chunk length
ROWS = struct.Struct("<HHIH2x")  # table, columns, first row, rows
END = struct.Struct("<IH")  # packets, tables (then u32 rows each)
KIND_META, KIND_ROWS, KIND_END = 1, 2, 3


def seal(body: bytes) -> bytes:
    """A datagram: the body and its CRC-32."""
    return body + struct.pack("<I", zlib.crc32(body))


def header(kind: int, session: int, seq: int, t_s: float) -> bytes:
    return HEADER.pack(b"CVKF", 1, kind, 0, session & 0xFFFFFFFF, seq & 0xFFFFFFFF, t_s)


def rows_packet(
    session: int, seq: int, t_s: float, table: int, first: int, values: np.ndarray
) -> bytes:
    v = np.ascontiguousarray(values, dtype="<f8")
    return seal(
        header(KIND_ROWS, session, seq, t_s)
        + ROWS.pack(table, v.shape[1], first, v.shape[0])
        + v.tobytes()
    )


def end_packet(session: int, seq: int, t_s: float, packets: int, rows: list[int]) -> bytes:
    payload = END.pack(packets & 0xFFFFFFFF, len(rows)) + struct.pack(f"<{len(rows)}I", *rows)
    return seal(header(KIND_END, session, seq, t_s) + payload)


def meta_packets(session: int, first_seq: int, document: bytes, room: int = 1300) -> list[bytes]:
    chunks = [document[i : i + room] for i in range(0, len(document), room)] or [b""]
    crc = zlib.crc32(document)
    return [
        seal(
            header(KIND_META, session, first_seq + i, 0.0)
            + META.pack(i, len(chunks), len(document), crc, len(c))
            + c
        )
        for i, c in enumerate(chunks)
    ]


@dataclass
class Seen:
    """What the proxy learnt from the sender's packets."""

    session: int | None = None
    document: dict[str, Any] | None = None
    frags: dict[int, bytes] = field(default_factory=dict)
    packets: int = 0

    def learn(self, data: bytes) -> None:
        if len(data) < HEADER.size + 4 or data[:4] != b"CVKF":
            return
        _m, _v, kind, _f, session, _seq, _t = HEADER.unpack_from(data)
        self.session = session if self.session is None else self.session
        self.packets += 1
        if kind == KIND_META and self.document is None:
            idx, count, _length, _crc, n = META.unpack_from(data, HEADER.size)
            self.frags[idx] = data[HEADER.size + META.size : HEADER.size + META.size + n]
            if len(self.frags) == count:
                self.document = json.loads(b"".join(self.frags[i] for i in range(count)))

    def time_columns(self, table: int) -> list[int]:
        """The columns of table ``table`` that hold sample times (the channels' time columns)."""
        assert self.document is not None
        t = self.document["tables"][table]
        names = {c["time_column"] for c in self.document["shot"]["channels"]}
        names |= (
            {"t_s"}
            if t["name"] == self.document["shot"].get("radar", {}).get("table", "radar")
            else set()
        )
        return [i for i, c in enumerate(t["columns"]) if c in names]


Scenario = Callable[[bytes, Seen, np.random.Generator], list[bytes]]


def _parse_rows(data: bytes) -> tuple[tuple[Any, ...], int, int, int, np.ndarray]:
    h = HEADER.unpack_from(data)
    table, cols, first, n = ROWS.unpack_from(data, HEADER.size)
    start = HEADER.size + ROWS.size
    vals = np.frombuffer(data[start : start + 8 * cols * n], dtype="<f8").reshape(n, cols)
    return h, table, first, n, vals.copy()


def _rebuild_rows(h: tuple[Any, ...], table: int, first: int, vals: np.ndarray) -> bytes:
    return rows_packet(h[4], h[5], h[6], table, first, vals)


def backwards(data: bytes, seen: Seen, rng: np.random.Generator) -> list[bytes]:
    """10 % of the row packets with their time columns 0.3 s earlier."""
    if data[5] != KIND_ROWS or seen.document is None or rng.random() >= 0.1:
        return [data]
    h, table, first, _n, vals = _parse_rows(data)
    vals[:, seen.time_columns(table)] -= 0.3
    return [_rebuild_rows(h, table, first, vals)]


def non_finite(data: bytes, seen: Seen, rng: np.random.Generator) -> list[bytes]:
    """NaN, +-inf or +-1e308 in place of 2 % of the sample values (times left alone)."""
    if data[5] != KIND_ROWS or seen.document is None:
        return [data]
    h, table, first, _n, vals = _parse_rows(data)
    values = [c for c in range(vals.shape[1]) if c not in seen.time_columns(table)]
    hit = rng.random((vals.shape[0], len(values))) < 0.02
    if not hit.any():
        return [data]
    bad = rng.choice([np.nan, np.inf, -np.inf, 1e308, -1e308], size=int(hit.sum()))
    sub = vals[:, values]
    sub[hit] = bad
    vals[:, values] = sub
    return [_rebuild_rows(h, table, first, vals)]


class _Once:
    """A scenario that slips packets in once, before the sender's ``at``-th packet.

    With ``first``, the sender's packets are held back until the document is known
    (its first few packets), then the crafted ones go first and the held ones follow:
    the attack reaches the receiver before anything of the real stream.
    """

    def __init__(
        self,
        at: int,
        make: Callable[[Seen], list[bytes]],
        needs_doc: bool = True,
        first: bool = False,
    ):
        self.at, self.make, self.needs_doc, self.first = at, make, needs_doc, first
        self.done = False
        self.held: list[bytes] = []

    def __call__(self, data: bytes, seen: Seen, rng: np.random.Generator) -> list[bytes]:
        del rng
        if self.done:
            return [data]
        if seen.packets < self.at or (self.needs_doc and seen.document is None):
            if self.first:
                self.held.append(data)
                return []
            return [data]
        self.done = True
        return [*self.make(seen), *self.held, data]


def _no_taps(seen: Seen) -> list[bytes]:
    assert seen.document is not None and seen.session is not None
    doc = json.loads(json.dumps(seen.document))
    doc["shot"]["layout"] = {**doc["shot"]["layout"], "taps": []}
    return meta_packets(seen.session, 5_000_000, json.dumps(doc).encode())


def _foreign(seen: Seen) -> list[bytes]:
    assert seen.session is not None
    return [rows_packet(seen.session ^ 0x5A5A5A5A, 0, 0.0, 0, 0, np.zeros((1, 3)))]


def _huge_document(seen: Seen) -> list[bytes]:
    assert seen.session is not None
    doc = {
        "format": "cevkf-telemetry",
        "format_version": 1,
        "shot": {"format": "cevkf-shot", "format_version": 1},
        "tables": [
            {"name": "telemetry", "columns": [f"c{i}" for i in range(60_036)], "rows": 10**9}
        ],
    }
    return meta_packets(seen.session ^ 0x1111, 0, json.dumps(doc).encode())


def _row_jumps(seen: Seen) -> list[bytes]:
    assert seen.session is not None and seen.document is not None
    n_cols = len(seen.document["tables"][0]["columns"])
    # New sequence numbers ahead of the stream's, row numbers just under the jump limit.
    seqs = (seen.packets + 10_000 + k for k in (1, 2))
    firsts = (k * (10_000_000 - 10) for k in (1, 2))
    return [
        rows_packet(seen.session, q, 0.1, 0, r, np.zeros((1, n_cols)))
        for q, r in zip(seqs, firsts, strict=True)
    ]


def _forged_ends(seen: Seen) -> list[bytes]:
    assert seen.session is not None and seen.document is not None
    rows = [int(t.get("rows") or 0) for t in seen.document["tables"]]
    return [
        end_packet(seen.session, 4_000_000_000, 0.0, 4_000_000_000, rows),
        end_packet(seen.session, seen.packets + 5, 0.0, seen.packets + 5, rows),
    ]


class _Orphans:
    """Row packets of a session that never sends metadata: 2 000 before the shot (paced,
    as a sender would send them), then three beside every packet of the shot."""

    def __init__(self, before: int = 2000, beside: int = 3):
        self.before, self.beside, self.k = before, beside, 0

    def _one(self, rng: np.random.Generator) -> bytes:
        self.k += 1
        vals = rng.standard_normal((15, 10))
        return rows_packet(0xDEAD, self.k, 1e-3 * self.k, 0, 15 * self.k, vals)

    def __call__(self, data: bytes, seen: Seen, rng: np.random.Generator) -> list[bytes]:
        import time

        del seen
        if self.k == 0:
            out = []
            for j in range(self.before):
                out.append(self._one(rng))
                if j % 100 == 99:
                    time.sleep(2e-3)
            return [*out, data]
        return [*(self._one(rng) for _ in range(self.beside)), data]


class _Wrap:
    """Every sequence number (and the end's count) shifted to wrap past 2**32."""

    def __init__(self, start: int = (1 << 32) - 700):
        self.start = start

    def __call__(self, data: bytes, seen: Seen, rng: np.random.Generator) -> list[bytes]:
        del seen, rng
        if len(data) < HEADER.size + 4 or data[:4] != b"CVKF":
            return [data]
        b = bytearray(data[:-4])
        seq = struct.unpack_from("<I", b, 12)[0]
        struct.pack_into("<I", b, 12, (seq + self.start) & 0xFFFFFFFF)
        if b[5] == KIND_END:
            n = struct.unpack_from("<I", b, HEADER.size)[0]
            struct.pack_into("<I", b, HEADER.size, (n + self.start) & 0xFFFFFFFF)
        return [seal(bytes(b))]


def scenarios() -> dict[str, tuple[Callable[[], Scenario], str, str]]:
    """name -> (a fresh scenario, what it does, the reception heading that counts it)."""
    return {
        "backwards": (lambda: backwards, "10 % of row packets 0.3 s earlier", "rows_left_out"),
        "non-finite": (
            lambda: non_finite,
            "NaN/inf/1e308 in 2 % of samples",
            "samples_not_finite",
        ),
        "row-jump": (
            lambda: _Once(40, _row_jumps),
            "two rows just under the jump limit",
            "rows_implausible",
        ),
        "orphans": (
            lambda: _Orphans(),
            "2 000 row packets of a session without metadata first, 3 beside every packet",
            "dropped+foreign",
        ),
        "bad-document": (
            lambda: _Once(1, _no_taps, first=True),
            "a whole document without taps, same session",
            "rejected_documents",
        ),
        "foreign-first": (
            lambda: _Once(1, _foreign, needs_doc=False),
            "a valid packet of another session first",
            "foreign",
        ),
        "huge-document": (
            lambda: _Once(1, _huge_document, needs_doc=False),
            "a document of 60 036 columns and 1e9 rows first",
            "rejected_documents",
        ),
        "forged-end": (
            lambda: _Once(40, _forged_ends),
            "end packets forged mid-stream",
            "implausible",
        ),
        "seq-wrap": (
            lambda: _Wrap(),
            "sequence numbers from 2**32 - 700, wrapping (those below never sent: lost)",
            "packets_lost = 0",
        ),
    }


class Proxy:
    """Forward datagrams from a port of its own to ``target``, through ``scenario``."""

    def __init__(self, target: tuple[str, int], scenario: Scenario, seed: int = 4):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.out.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 8 * 2**20)
        self.target = target
        self.scenario = scenario
        self.seen = Seen()
        self.rng = np.random.default_rng(seed)
        self.forwarded = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                continue
            self.seen.learn(data)
            for d in self.scenario(data, self.seen, self.rng):
                self._send(d)

    def _send(self, d: bytes) -> None:
        import time

        for _ in range(100):
            try:
                self.out.sendto(d, self.target)
                self.forwarded += 1
                return
            except BlockingIOError:  # pragma: no cover - a full send buffer
                time.sleep(1e-3)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.sock.close()
        self.out.close()
