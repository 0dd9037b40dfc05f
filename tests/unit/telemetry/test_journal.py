"""The journal of ``cevkf live``: what is written reads back, a torn end is survived, and a
reception recovered from it equals the reception itself (no sockets here)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import cevkf.telemetry.journal as journal_mod
from cevkf.pipeline.live.live_job import recovered_session, sender_tables
from cevkf.resources import data_path
from cevkf.shot.io import read_shot
from cevkf.telemetry.faults import FaultInjector
from cevkf.telemetry.journal import JournalError, JournalWriter, read_journal
from cevkf.telemetry.receiver import TelemetryReceiver
from cevkf.telemetry.sender import schedule, telemetry_document


@pytest.fixture(scope="module")
def wire() -> list[bytes]:
    """The sample shot's packets through a faulty link (garbage, loss, reordering...)."""
    shot_dir = data_path("sample_shot")
    doc, tables = sender_tables(shot_dir, read_shot(shot_dir))
    packets = list(schedule(tables, telemetry_document(doc, tables), session=7))
    inj = FaultInjector(np.random.default_rng(3), loss=0.05, truncate=0.01, corrupt=0.01,
                        duplicate=0.02, reorder=0.03, garbage=0.05)  # fmt: skip
    out: list[bytes] = []
    for pk in packets:
        out += [*inj.flush(), pk.data] if pk.end else inj.process(pk.data)
    return out


def _write(path: Path, datagrams: list[bytes]) -> JournalWriter:
    clock = [0.0]
    w = JournalWriter(path, "udp://127.0.0.1:9", clock=lambda: clock[0])
    for k, d in enumerate(datagrams):
        clock[0] = 1e-3 * k
        w.record(d, clock[0])
    w.close()
    return w


def test_what_is_journaled_reads_back_in_order(tmp_path: Path, wire: list[bytes]) -> None:
    w = _write(tmp_path / "j", wire)
    got = read_journal(tmp_path / "j")
    packets = [(d, 1e-3 * k) for k, d in enumerate(wire) if d[:4] == b"CVKF"]
    assert got.datagrams == packets and got.torn_bytes == 0
    assert w.records == len(packets) and w.not_packets == len(wire) - len(packets) > 0
    assert got.header["listen"] == "udp://127.0.0.1:9"


def test_the_journal_is_handed_to_the_system_as_it_goes(tmp_path: Path) -> None:
    """Before close: everything older than the flush interval is in the file already (a
    SIGKILL then loses at most the interval)."""
    clock = [0.0]
    w = JournalWriter(tmp_path / "j", "x", clock=lambda: clock[0])
    pk = b"CVKF" + bytes(40)
    for k in range(100):
        clock[0] = 0.01 * k
        w.record(pk, clock[0])
    w.tick()
    on_disk = read_journal(tmp_path / "j").datagrams
    assert [t for _, t in on_disk] == pytest.approx([0.01 * k for k in range(len(on_disk))])
    assert on_disk and 0.99 - on_disk[-1][1] <= journal_mod.FLUSH_INTERVAL_S
    w.close()
    assert len(read_journal(tmp_path / "j").datagrams) == 100


@pytest.mark.parametrize("cut", [1, 7, 12, 30])
def test_a_record_cut_short_at_the_end_is_left_out(
    tmp_path: Path, wire: list[bytes], cut: int
) -> None:
    _write(tmp_path / "j", wire[:50])
    raw = (tmp_path / "j").read_bytes()
    (tmp_path / "j").write_bytes(raw[:-cut])
    got = read_journal(tmp_path / "j")
    whole = [d for d in wire[:50] if d[:4] == b"CVKF"]
    assert [d for d, _ in got.datagrams] == whole[:-1]
    assert got.torn_bytes == 12 + len(whole[-1]) - cut


def test_the_journal_stops_at_its_limit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(journal_mod, "MAX_JOURNAL_BYTES", 1000)
    w = JournalWriter(tmp_path / "j", "x", clock=lambda: 0.0)
    for _ in range(50):
        w.record(b"CVKF" + bytes(96), 0.0)
    w.close()
    assert w.bytes <= 1000 and w.records == 1000 // 112 and w.full == 50 - w.records
    assert len(read_journal(tmp_path / "j").datagrams) == w.records


NOT_JOURNALS = [
    b"",
    b"not json\n",
    b'{"format": "cevkf-shot"}\n',
    b'{"format": "cevkf-live-journal", "format_version": 9}\n',
]


@pytest.mark.parametrize("text", NOT_JOURNALS)
def test_a_file_that_is_not_a_journal_is_refused(tmp_path: Path, text: bytes) -> None:
    (tmp_path / "j").write_bytes(text)
    with pytest.raises(JournalError, match=r"version 9|not a cevkf-live-journal"):
        read_journal(tmp_path / "j")


def test_a_reception_recovered_from_its_journal_is_the_reception(
    tmp_path: Path, wire: list[bytes]
) -> None:
    """The live receiver fed the link's datagrams, and the same datagrams journaled then
    recovered: the same counts (garbage aside: it is not journaled) and tables, bit for
    bit; the recovered shot written reads back."""
    live = TelemetryReceiver(None, window_s=5e-3, window_wall_s=0.02, clock=lambda: 0.0)
    for k, d in enumerate(wire):
        live.handle(d, 1e-3 * k)
    live.finish()
    _write(tmp_path / "j", wire)
    session = recovered_session(read_journal(tmp_path / "j"), str(tmp_path / "j"))
    rec = session.rx
    for name in ("truncated", "corrupt", "duplicate", "reordered", "in_order", "lost", "sent"):
        assert getattr(rec.counts, name) == getattr(live.counts, name), name
    assert rec.counts.garbage == 0 < live.counts.garbage
    for a, b in zip(live.buffers, rec.buffers, strict=True):
        assert np.array_equal(a.received()[1], b.received()[1])
    summary = session.write(tmp_path / "out", {})
    assert summary["stopped_by"] == "recovered from a journal"
    shot = read_shot(tmp_path / "out" / "shot")
    assert len(shot.channels) == len(read_shot(data_path("sample_shot")).channels)
