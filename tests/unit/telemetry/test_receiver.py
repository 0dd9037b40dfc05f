"""The receiver counts every kind of fault exactly and rebuilds the tables (no sockets here)."""

from __future__ import annotations

import json
import socket
import zlib

import numpy as np
import pytest

from cevkf.pipeline.live.live_job import sender_tables
from cevkf.resources import data_path
from cevkf.shot.io import read_shot
from cevkf.telemetry.faults import FaultInjector
from cevkf.telemetry.packets import encode_meta, encode_rows, meta_fragments
from cevkf.telemetry.receiver import MetadataError, TelemetryReceiver, parse_document
from cevkf.telemetry.sender import Scheduled, schedule, telemetry_document
from cevkf.telemetry.udp import open_listener, parse_udp_url


@pytest.fixture(scope="module")
def plan() -> tuple[list[Scheduled], list, bytes]:  # type: ignore[type-arg]
    shot_dir = data_path("sample_shot")
    doc, tables = sender_tables(shot_dir, read_shot(shot_dir))
    document = telemetry_document(doc, tables)
    return list(schedule(tables, document, session=99)), tables, document


def _receiver() -> TelemetryReceiver:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # never read: handle() is fed
    rx = TelemetryReceiver(sock, window_s=5e-3, window_wall_s=1.0, clock=lambda: 0.0)
    sock.close()
    return rx


def test_a_clean_stream_rebuilds_every_table_exactly(plan) -> None:  # type: ignore[no-untyped-def]
    packets, tables, _ = plan
    rx = _receiver()
    for pk in packets:
        rx.handle(pk.data, 0.0)
    rx.finish()
    c = rx.counts
    assert c.lost == 0 and c.duplicate == c.reordered == c.garbage == 0
    assert c.in_order == len(packets) and rx.end is not None
    assert [t.name for t in rx.tables] == [t.name for t in tables]
    for t, buf in zip(tables, rx.buffers, strict=True):
        rows, values = buf.received()
        assert np.array_equal(values, t.values) and rows.tolist() == list(range(len(values)))
        assert buf.rows_missing == 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_fault_is_counted(plan, seed: int) -> None:  # type: ignore[no-untyped-def]
    packets, tables, _ = plan
    inj = FaultInjector(
        np.random.default_rng(seed),
        loss=0.05,
        truncate=0.01,
        corrupt=0.01,
        duplicate=0.02,
        reorder=0.03,
        garbage=0.02,
    )
    rx = _receiver()
    wire: list[bytes] = []
    for pk in packets:
        wire += [*inj.flush(), pk.data] if pk.end else inj.process(pk.data)
    for d in wire:
        rx.handle(d, 0.0)
    rx.finish()
    c, f = rx.counts, inj.counts
    assert (c.garbage, c.truncated, c.corrupt, c.duplicate, c.reordered) == (
        f.garbage,
        f.truncated,
        f.corrupted,
        f.duplicated,
        f.reordered,
    )
    assert c.lost == f.lost + f.truncated + f.corrupted
    assert c.datagrams == len(wire) and c.foreign == 0
    assert rx.shot_doc is not None  # the metadata got through (it is repeated)
    sent_rows = sum(t.values.shape[0] for t in tables)
    got_rows = sum(b.rows_received for b in rx.buffers)
    missing = sum(b.rows_missing for b in rx.buffers)
    assert got_rows + missing == sent_rows and 0 < missing < 0.15 * sent_rows
    for t, buf in zip(tables, rx.buffers, strict=True):  # what came is what was sent
        rows, values = buf.received()
        assert np.array_equal(values, t.values[rows])


def test_rows_before_the_metadata_are_kept(plan) -> None:  # type: ignore[no-untyped-def]
    packets, tables, _ = plan
    meta = [p for p in packets if p.data[5] == 1]
    rows = [p for p in packets if p.data[5] == 2]
    rx = _receiver()
    for pk in rows[:50] + meta + rows[50:]:
        rx.handle(pk.data, 0.0)
    rx.finish()
    assert sum(b.rows_received for b in rx.buffers) == sum(t.values.shape[0] for t in tables)


def test_another_session_is_ignored(plan) -> None:  # type: ignore[no-untyped-def]
    packets, _, document = plan
    rx = _receiver()
    for pk in packets[:40]:
        rx.handle(pk.data, 0.0)
    chunk = meta_fragments(document, 1400)[0]
    rx.handle(encode_meta(12345, 0, 0.0, 0, 9, document, chunk), 0.0)
    rx.handle(encode_rows(12345, 1, 0.0, 0, 0, np.zeros((1, 2))), 0.0)
    assert rx.counts.foreign == 2


def test_a_document_of_another_kind_is_refused() -> None:
    with pytest.raises(MetadataError, match="not valid JSON"):
        parse_document(b"\xff{")
    with pytest.raises(MetadataError, match="not a cevkf-telemetry"):
        parse_document(json.dumps({"format": "cevkf-shot"}).encode())
    with pytest.raises(MetadataError, match="version 7"):
        parse_document(json.dumps({"format": "cevkf-telemetry", "format_version": 7}).encode())
    bad = {"format": "cevkf-telemetry", "format_version": 1, "shot": {}, "tables": [{"name": 1}]}
    with pytest.raises(MetadataError, match=r"tables\[0\]"):
        parse_document(json.dumps(bad).encode())


@pytest.mark.parametrize(
    ("url", "listen", "expected"),
    [
        ("udp://127.0.0.1:5000", False, ("127.0.0.1", 5000)),
        ("udp://localhost:0", True, ("localhost", 0)),
        ("udp://[::1]:7", False, ("::1", 7)),
    ],
)
def test_udp_addresses(url: str, listen: bool, expected: tuple[str, int]) -> None:
    assert parse_udp_url(url, listen=listen) == expected


@pytest.mark.parametrize(
    "url",
    [
        "tcp://1.2.3.4:5",
        "udp://1.2.3.4",
        "udp://:5",
        "udp://h:x",
        "udp://h:70000",
        "udp://h:0",
        "udp://[::1]5",
    ],
)
def test_bad_udp_addresses(url: str) -> None:
    with pytest.raises(ValueError, match=r"udp://|port"):
        parse_udp_url(url)


def test_loopback_datagrams_arrive(plan) -> None:  # type: ignore[no-untyped-def]
    packets, _, _ = plan
    sock = open_listener("127.0.0.1", 0)
    try:
        port = sock.getsockname()[1]
        rx = TelemetryReceiver(sock)
        out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for pk in packets[:20]:
            out.sendto(pk.data, ("127.0.0.1", port))
        out.close()
        got = 0
        for _ in range(100):  # at most a second
            got += rx.poll(0.01)
            if got >= 20:
                break
        assert got == 20 and rx.counts.in_order == 20
    finally:
        sock.close()


def test_received_tables_keep_their_file_columns(plan) -> None:  # type: ignore[no-untyped-def]
    packets, tables, _ = plan
    rx = _receiver()
    for pk in packets:
        rx.handle(pk.data, 0.0)
    assert {t.name: t.columns for t in rx.tables} == {t.name: t.columns for t in tables}


@pytest.mark.parametrize(
    ("table", "match"),
    [
        (
            {"name": "frames", "columns": [f"c{i}" for i in range(60036)], "rows": 10},
            "declares 60036 columns",
        ),
        ({"name": "frames", "columns": ["t", "v"], "rows": 10**9}, "declares 1000000000 rows"),
        ({"name": "frames", "columns": ["t", "v"], "rows": -1}, "declares -1 rows"),
        ({"name": "frames", "columns": ["t", "v"], "rows": 2.5}, "rows must be an integer"),
    ],
)
def test_a_document_declaring_an_impossible_table_is_refused(table, match) -> None:  # type: ignore[no-untyped-def]
    # Before, 60 036 columns and 1e9 rows went on to a MemoryError (exit 1).
    doc = {"format": "cevkf-telemetry", "format_version": 1, "shot": {}, "tables": [table]}
    with pytest.raises(MetadataError, match=match):
        parse_document(json.dumps(doc).encode())


def test_the_stream_makes_room_for_declared_rows_up_to_a_bound(short_sim, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    # A sender declaring a huge record does not get its memory at once: the arrays start
    # at the bound (made small here) and grow as rows arrive.
    import cevkf.pipeline.live.live_stream as live_stream
    from cevkf.pipeline.inputs.ambient import shot_atmosphere

    monkeypatch.setattr(live_stream, "MAX_RESERVED_ROWS", 4096)
    shot = short_sim.shot
    rows = {c.table: 10**6 for c in shot.channels.values()}
    cs = live_stream.CausalStream(shot, shot_atmosphere(shot), expected_rows=rows)
    assert cs.ep_t.capacity <= 4096 + 16 and cs.s_t.capacity <= 9 * (4096 + 16)


def _clean_stream_ok(rx: TelemetryReceiver, tables) -> None:  # type: ignore[no-untyped-def]
    rx.finish()
    assert rx.session == 99 and rx.end is not None and rx.counts.lost == 0
    for t, buf in zip(tables, rx.buffers, strict=True):
        assert np.array_equal(buf.received()[1], t.values)


def test_a_foreign_packet_first_does_not_take_the_reception(plan) -> None:  # type: ignore[no-untyped-def]
    packets, tables, document = plan
    rx = _receiver()
    rx.handle(encode_rows(12345, 0, 0.0, 0, 0, np.zeros((1, 2))), 0.0)
    chunk = meta_fragments(document, 1400)[0]
    rx.handle(encode_meta(12345, 1, 0.0, 0, 9, document, chunk), 0.0)
    for pk in packets:
        rx.handle(pk.data, 0.0)
    assert rx.counts.foreign == 2
    _clean_stream_ok(rx, tables)


@pytest.mark.parametrize("session", [99, 777])
def test_an_unusable_document_first_is_refused_and_the_real_one_taken(plan, session: int) -> None:  # type: ignore[no-untyped-def]
    """A whole, intact telemetry document whose shot has no taps (the live command's own
    validator refuses it), of the shot's session or another: counted, named, and the real
    stream that follows is received in full."""
    from cevkf.pipeline.live.live_job import document_validator
    from cevkf.telemetry.sender import telemetry_document

    packets, tables, document = plan
    doc = json.loads(document)
    doc["shot"]["layout"] = {**doc["shot"]["layout"], "taps": []}
    bad = json.dumps(doc).encode()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx = TelemetryReceiver(sock, window_s=5e-3, window_wall_s=1.0, clock=lambda: 0.0,
                           validate=document_validator("udp://127.0.0.1:9"))  # fmt: skip
    sock.close()
    frags = meta_fragments(bad, 1400)
    for i, chunk in enumerate(frags):
        rx.handle(encode_meta(session, 10_000 + i, 0.0, i, len(frags), bad, chunk), 0.0)
    assert rx.session is None and rx.counts.rejected_documents == 1
    assert "layout" in rx.counts.rejections[0] and "udp:" not in rx.counts.rejections[0]
    for pk in packets:
        rx.handle(pk.data, 0.0)
    assert telemetry_document  # the real document is the plan's own
    _clean_stream_ok(rx, tables)


def test_forged_end_packets_do_not_decide_what_was_sent(plan) -> None:  # type: ignore[no-untyped-def]
    """An end with an absurd sequence number, one declaring fewer packets than received,
    and a plausible one sent early (then contradicted by the packets that follow)."""
    from cevkf.telemetry.packets import encode_end

    packets, tables, _ = plan
    rx = _receiver()
    n_rows = [t.values.shape[0] for t in tables]
    for k, pk in enumerate(packets):
        if k == 300:
            rx.handle(encode_end(99, 4_000_000_000, 0.0, 4_000_000_000, n_rows), 0.0)
            rx.handle(encode_end(99, 350, 0.0, 5, [0, 0, 0]), 0.0)
            rx.handle(encode_end(99, 400, 0.0, 400, n_rows), 0.0)
            assert rx.end is not None and rx.end.packets == 400
        rx.handle(pk.data, 0.0)
    assert rx.counts.implausible == 2
    assert rx.end is not None and rx.end.packets == len(packets) - 3  # the sender's own
    _clean_stream_ok(rx, tables)


def test_what_is_kept_before_a_document_and_behind_the_newest_is_bounded(  # type: ignore[no-untyped-def]
    plan, monkeypatch
) -> None:
    import cevkf.telemetry.receiver as receiver

    packets, _, document = plan
    rows = [p for p in packets if p.data[5] == 2]
    monkeypatch.setattr(receiver, "MAX_EARLY_BYTES", 20_000)
    rx = _receiver()
    for pk in rows[:200]:
        rx.handle(pk.data, 0.0)
    assert rx._pre_bytes <= 20_000 and rx.counts.dropped > 0
    assert rx.counts.dropped + len(rx._pre) == 200
    # Fragments of many documents at once: at most MAX_DOCUMENTS in progress.
    for k in range(50):
        rx.handle(encode_meta(99, 10_000 + k, 0.0, 0, 3, document + bytes([k]), b"x"), 0.0)
    assert len(rx._frags) <= receiver.MAX_DOCUMENTS
    # Far behind the newest sequence number: still told from a new packet (a duplicate),
    # and the numbers remembered are runs: one for a clean stream.
    monkeypatch.setattr(receiver, "MAX_EARLY_BYTES", 64 * 2**20)
    rx = _receiver()
    for pk in packets:
        rx.handle(pk.data, 0.0)
    rx.handle(packets[10].data, 0.0)
    assert rx.counts.duplicate == 1 and len(rx._seen) == 1
    rx.finish()
    assert rx.counts.lost == 0


def test_a_session_whose_sequence_numbers_wrap_loses_nothing(plan) -> None:  # type: ignore[no-untyped-def]
    """The sender's sequence numbers start just below 2**32 and wrap (u32 on the wire):
    nothing lost, nothing late, the end's count unwrapped the same way."""
    import struct

    packets, tables, _ = plan
    start = (1 << 32) - 700
    rx = _receiver()
    for pk in packets:
        head = bytearray(pk.data)
        seq = struct.unpack_from("<I", head, 12)[0]
        struct.pack_into("<I", head, 12, (seq + start) & 0xFFFFFFFF)
        if head[5] == 3:  # the end's packet count too
            n = struct.unpack_from("<I", head, 24)[0]
            struct.pack_into("<I", head, 24, (n + start) & 0xFFFFFFFF)
        # Re-seal: the checksum covers the header and payload.
        body = bytes(head[:-4])
        rx.handle(body + struct.pack("<I", zlib.crc32(body)), 0.0)
    assert rx.counts.implausible == rx.counts.corrupt == 0
    assert rx.counts.duplicate == 0 and rx.end is not None
    rx.finish()
    # The end counts every number from 0: those below the first one received never came.
    assert rx.counts.sent == start + len(packets) - 3 and rx.counts.lost == start
    for t, buf in zip(tables, rx.buffers, strict=True):
        assert np.array_equal(buf.received()[1], t.values)


def test_the_early_buffer_keeps_what_arrives_while_the_filter_compiles() -> None:
    """Datagrams sent to a listening socket while nobody reads it (the live command's
    warm-up) are kept in their order, beyond the bound counted as dropped."""
    import time

    from cevkf.telemetry.udp import EarlyBuffer

    sock = open_listener("127.0.0.1", 0)
    port = sock.getsockname()[1]
    early = EarlyBuffer(sock, max_bytes=50 * 1000)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for k in range(80):
            s.sendto(k.to_bytes(4, "little") + bytes(996), ("127.0.0.1", port))
        time.sleep(0.3)
    kept = early.stop()
    sock.close()
    assert [int.from_bytes(d[:4], "little") for d, _ in kept] == list(range(50))
    assert early.dropped == 30
    times = [t for _, t in kept]
    assert times == sorted(times)


def test_row_numbers_jumping_far_cannot_take_the_memory(plan) -> None:  # type: ignore[no-untyped-def]
    """Row packets of the locked session (valid checksums) whose row numbers jump just
    under the reorder buffer's jump limit, again and again: counted as implausible beyond
    the rows the sender declared, the memory held by what was declared, the real rows
    received in full."""
    from cevkf.telemetry.reorder import MAX_ROW_JUMP

    packets, tables, _ = plan
    rx = _receiver()
    for k, pk in enumerate(packets):
        rx.handle(pk.data, 0.0)
        if k == 200:
            n_cols = len(tables[0].columns)
            for j in range(1, 6):
                forged = encode_rows(99, 90_000 + j, 0.0, 0, j * (MAX_ROW_JUMP - 10),
                                     np.zeros((1, n_cols)))  # fmt: skip
                rx.handle(forged, 0.0)
    rx.finish()
    buf = rx.buffers[0]
    assert buf.rows_implausible == 5
    assert buf._values.shape[0] <= tables[0].values.shape[0] + 1024
    # (The forged packets' new sequence numbers make the sender's end count look short:
    # it is not believed, and nothing is counted lost.)
    for t, b in zip(tables, rx.buffers, strict=True):
        assert np.array_equal(b.received()[1], t.values)
