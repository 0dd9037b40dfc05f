"""An on-disk journal of the datagrams a receiver took off its socket, for recovery.

``cevkf live`` keeps what it received in memory and writes its result directory
when the reception ends. Against an end it cannot catch (SIGKILL, the kernel's
out-of-memory killer, a power cut of the process) every datagram that looks like
a telemetry packet (its first four bytes the magic ``CVKF``) is appended to a
journal as it arrives, and the journal is handed to the operating system at least
every :data:`FLUSH_INTERVAL_S` (so a killed process loses at most that much);
``cevkf live --recover JOURNAL -o OUT`` feeds the journal to a receiver again and
writes the shot it holds.

Format (version 1): one line of UTF-8 JSON (``format``, ``format_version``,
``listen``, ``started_utc``), then records, each ``<dI`` (arrival time on the
receiver's clock, s; datagram length, bytes) followed by the datagram. A record
cut short at the end (the process killed while writing it) is ignored and
counted. Datagrams without the magic (garbage) are counted, not journaled, so a
flood of them cannot fill the disk; beyond :data:`MAX_JOURNAL_BYTES` the journal
stops and says so.
"""

from __future__ import annotations

import datetime as _dt
import json
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from cevkf.telemetry.packets import MAGIC

FORMAT = "cevkf-live-journal"
FORMAT_VERSION = 1
FLUSH_INTERVAL_S = 0.05
MAX_JOURNAL_BYTES = 2 * 2**30  # two hours of a full-rate 9-tap shot with IMU (~0.3 MB/s)
_RECORD = struct.Struct("<dI")


class JournalError(ValueError):
    """The file is not a journal of this format (the message says what is wrong)."""


class JournalWriter:
    """Append datagrams to a journal file; flushed every :data:`FLUSH_INTERVAL_S`.

    Parameters
    ----------
    path : Path
        A new file (an existing one is replaced: the caller decides whether it may be).
    listen : str
        The address received on, for the header.
    clock : callable
        The receiver's clock (s): the arrival times recorded are on it.
    """

    def __init__(
        self, path: Path, listen: str, clock: Callable[[], float] = time.perf_counter
    ) -> None:
        self.path = Path(path)
        self.clock = clock
        self._fh: IO[bytes] | None = self.path.open("wb")
        header = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "listen": listen,
            "started_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        }
        self._fh.write(json.dumps(header).encode() + b"\n")
        self._fh.flush()
        self._pending: list[bytes] = []
        self._last_flush = clock()
        self._lock = threading.Lock()  # the early buffer's thread, then the main loop
        self.records = 0
        self.bytes = 0
        self.not_packets = 0
        self.full = 0

    def record(self, data: bytes, arrival_s: float) -> None:
        """Journal one datagram (a packet by its magic; anything else only counted)."""
        with self._lock:
            if data[:4] != MAGIC:
                self.not_packets += 1
                return
            size = _RECORD.size + len(data)
            if self.bytes + size > MAX_JOURNAL_BYTES:
                self.full += 1
                return
            self._pending.append(_RECORD.pack(arrival_s, len(data)) + data)
            self.records += 1
            self.bytes += size
            if arrival_s - self._last_flush >= FLUSH_INTERVAL_S:
                self._flush_locked(arrival_s)

    def tick(self) -> None:
        """Hand what is pending to the system if the interval has passed (call it often)."""
        with self._lock:
            now = self.clock()
            if self._pending and now - self._last_flush >= FLUSH_INTERVAL_S:
                self._flush_locked(now)

    def _flush_locked(self, now: float) -> None:
        if self._fh is not None and self._pending:
            self._fh.write(b"".join(self._pending))
            self._fh.flush()
            self._pending.clear()
        self._last_flush = now

    def close(self) -> None:
        """Write what is pending and close the file."""
        with self._lock:
            self._flush_locked(self.clock())
            if self._fh is not None:
                self._fh.close()
                self._fh = None

    def summary(self) -> dict[str, Any]:
        """What was journaled, for the result's summary."""
        return {
            "path": str(self.path),
            "datagrams": self.records,
            "bytes": self.bytes,
            "not_packets": self.not_packets,
            "beyond_limit": self.full,
        }


@dataclass
class JournalContents:
    """A journal read back: its header and datagrams in their order of arrival."""

    header: dict[str, Any]
    datagrams: list[tuple[bytes, float]]
    torn_bytes: int  # a record cut short at the end (ignored)


def read_journal(path: Path) -> JournalContents:
    """Read a journal; a record cut short at its end is left out and its size reported.

    Raises
    ------
    JournalError
        Not a journal of this format (the message names what is wrong).
    """
    raw = Path(path).read_bytes()
    line, sep, body = raw.partition(b"\n")
    try:
        header = json.loads(line.decode("utf-8")) if sep else None
    except (UnicodeDecodeError, json.JSONDecodeError):
        header = None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise JournalError(f"not a {FORMAT} file (its first line is not the journal's header)")
    if header.get("format_version") != FORMAT_VERSION:
        raise JournalError(
            f"journal format version {header.get('format_version')!r}: "
            f"this cevkf reads version {FORMAT_VERSION}"
        )
    datagrams, torn = _split(body)
    return JournalContents(header, datagrams, torn)


def _split(body: bytes) -> tuple[list[tuple[bytes, float]], int]:
    """The whole records of ``body`` and the bytes of a record cut short after them."""
    out: list[tuple[bytes, float]] = []
    pos = 0
    while pos + _RECORD.size <= len(body):
        t, n = _RECORD.unpack_from(body, pos)
        end = pos + _RECORD.size + n
        if end > len(body):
            break
        out.append((body[pos + _RECORD.size : end], float(t)))
        pos = end
    return out, len(body) - pos


__all__ = [
    "FLUSH_INTERVAL_S",
    "MAX_JOURNAL_BYTES",
    "JournalContents",
    "JournalError",
    "JournalWriter",
    "read_journal",
]
