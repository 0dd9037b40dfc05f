"""The receiver under random packet sequences (issue 23): nothing brings it down.

Hypothesis draws what happens to every packet of the sample shot's stream (kept,
lost, duplicated, held back, cut short, a bit flipped) and what is slipped in
between — garbage, packets of another session, and packets of the shot's own
session crafted from the documented format with valid checksums: rows with any
table index, row number and values (NaN, infinities, 1e308, times running
backwards), end packets with any counts, sequence numbers far ahead. Whatever
came:

* no exception; every datagram counted under exactly one heading;
* the memory held is bounded by the document, not by what packets claim;
* without crafted rows, every row received is the row sent, bit for bit, and a
  clean stream's every row is received however far forged numbers jump;
* the reception, written as ``cevkf live`` writes it (through the journal's
  recovery path), is a shot the reader accepts.
"""

from __future__ import annotations

import functools
import tempfile
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cevkf.pipeline.live.live_job import recovered_session, sender_tables
from cevkf.resources import data_path
from cevkf.shot.io import read_shot
from cevkf.telemetry.journal import JournalContents
from cevkf.telemetry.packets import encode_end, encode_meta, encode_rows
from cevkf.telemetry.receiver import TelemetryReceiver
from cevkf.telemetry.sender import schedule, telemetry_document
from cevkf.telemetry.seqset import MAX_RUNS, SeqSet

SESSION = 99
HEADINGS = ("garbage", "truncated", "corrupt", "foreign", "duplicate", "implausible",
            "dropped", "refused", "reordered", "in_order")  # fmt: skip


@functools.cache
def _plan() -> tuple[list[bytes], list[Any], bool]:
    shot_dir = data_path("sample_shot")
    doc, tables = sender_tables(shot_dir, read_shot(shot_dir))
    packets = [p.data for p in schedule(tables, telemetry_document(doc, tables), session=SESSION)]
    return packets, tables, True


VALUES = st.sampled_from([0.0, 1.0, -1.0, 0.2, 0.5, 1e308, -1e308, np.inf, -np.inf, np.nan,
                          1e5, -3.0])  # fmt: skip


@st.composite
def crafted(draw: st.DrawFn, n_cols: int) -> bytes:
    """One packet of the shot's own session, any fields (valid checksum)."""
    seq = draw(st.integers(0, 2**32 - 1))
    t_s = draw(st.sampled_from([0.0, 0.3, -5.0, 1e9, np.nan]))
    kind = draw(st.sampled_from(["rows", "rows", "end", "meta"]))
    if kind == "rows":
        table = draw(st.integers(0, 3))
        cols = n_cols if table == 0 and draw(st.booleans()) else draw(st.integers(1, 40))
        rows = draw(st.integers(1, 4))
        first = draw(st.sampled_from([0, 5, 500, 1149, 1150, 2000, 9_999_990, 2**32 - 3]))
        vals = np.array(draw(st.lists(VALUES, min_size=rows * cols, max_size=rows * cols)))
        return encode_rows(SESSION, seq, t_s, table, first, vals.reshape(rows, cols))
    if kind == "end":
        count = draw(st.integers(0, 2**32 - 1))
        declared = draw(st.lists(st.integers(0, 2**32 - 1), max_size=3))
        return encode_end(SESSION, seq, t_s, count, declared)
    doc = draw(st.binary(min_size=1, max_size=64))
    return encode_meta(SESSION, seq, t_s, 0, 1, doc, doc)


ACTIONS = st.sampled_from(["drop", "dup", "hold", "cut", "flip"])


@st.composite
def link(draw: st.DrawFn) -> tuple[list[bytes], bool]:
    """The datagrams a receiver gets, and whether packets of its session were crafted."""
    packets, tables, _ = _plan()
    n, n_cols = len(packets), len(tables[0].columns)
    faults = dict(draw(st.lists(st.tuples(st.integers(0, n - 1), ACTIONS), max_size=60)))
    slipped = draw(st.lists(st.tuples(st.integers(0, n - 1),
                                      st.sampled_from(["garbage", "foreign", "crafted", "jump"])),
                            max_size=12))  # fmt: skip
    extra: dict[int, list[bytes]] = {}
    forged_any = False
    for i, what in slipped:
        if what == "garbage":
            d = draw(st.binary(min_size=0, max_size=80))
        elif what == "foreign":
            d = encode_rows(7, i, 0.0, 0, i, np.zeros((1, n_cols)))
        elif what == "crafted":
            d = draw(crafted(n_cols))
            forged_any = True
        else:  # a new sequence number far ahead, rows the stream already has
            seq = n + draw(st.integers(1, 2**21))
            d = encode_rows(SESSION, seq, 0.0, 0, 0, tables[0].values[:1])
        extra.setdefault(i, []).append(d)
    out: list[bytes] = []
    held: list[tuple[int, bytes]] = []
    for i, pk in enumerate(packets):
        out += extra.get(i, [])
        act = faults.get(i, "keep")
        if act == "keep":
            out.append(pk)
        elif act == "dup":
            out += [pk, pk]
        elif act == "hold":
            held.append((i + draw(st.integers(1, 30)), pk))
        elif act == "cut":
            out.append(pk[: draw(st.integers(0, len(pk) - 1))])
        elif act == "flip":
            b = bytearray(pk)
            b[draw(st.integers(24, len(pk) - 5))] ^= 1 << draw(st.integers(0, 7))
            out.append(bytes(b))
        out += [d for t, d in held if t <= i]
        held = [(t, d) for t, d in held if t > i]
    out += [d for _, d in held]
    return out, forged_any


def _received(wire: list[bytes]) -> TelemetryReceiver:
    rx = TelemetryReceiver(None, window_s=5e-3, window_wall_s=0.02, clock=lambda: 0.0)
    for k, d in enumerate(wire):
        rx.handle(d, 1e-4 * k)
    rx.finish()
    return rx


@pytest.mark.property
@settings(max_examples=40, deadline=timedelta(seconds=20),
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])  # fmt: skip
@given(link())
def test_no_packet_sequence_brings_the_receiver_down(drawn: tuple[list[bytes], bool]) -> None:
    wire, forged = drawn
    _, tables, _ = _plan()
    rx = _received(wire)
    c = rx.counts
    assert c.datagrams == len(wire)
    assert sum(getattr(c, h) for h in HEADINGS) + len(rx._pre) == c.datagrams
    assert rx.shot_doc is not None  # the document is repeated: some copy came whole
    for t, buf in zip(tables, rx.buffers, strict=True):
        assert buf._values.shape[0] <= t.values.shape[0] + 1024
        rows, values = buf.received()
        if not forged:
            assert np.array_equal(values, t.values[rows])
    assert len(rx._seen) <= MAX_RUNS
    # Written as the live command writes it, the reception is a shot the reader takes.
    journal = JournalContents({}, [(d, 1e-4 * k) for k, d in enumerate(wire)], 0)
    session = recovered_session(journal, "udp://127.0.0.1:9")
    with tempfile.TemporaryDirectory() as tmp:
        session.write(Path(tmp) / "out", {})
        shot = read_shot(Path(tmp) / "out" / "shot")
    assert shot.channels


@pytest.mark.property
@settings(max_examples=10, deadline=timedelta(seconds=20))
@given(st.lists(st.integers(1, 2**21), max_size=6))
def test_a_clean_stream_is_received_whole_whatever_numbers_are_forged(jumps: list[int]) -> None:
    packets, tables, _ = _plan()
    wire = list(packets)
    for k, j in enumerate(jumps):
        forged = encode_rows(SESSION, len(packets) + j, 0.0, 0, 0, tables[0].values[:1])
        wire.insert(100 + 50 * k, forged)
    rx = _received(wire)
    for t, buf in zip(tables, rx.buffers, strict=True):
        assert np.array_equal(buf.received()[1], t.values)
    # (Nothing is a duplicate; the sender's end, contradicted by a number beyond its
    # count, is not believed: the forged numbers' gap is counted lost, as it must be.)
    assert rx.counts.duplicate == 0


@pytest.mark.property
@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 300), max_size=400))
def test_the_sequence_set_is_a_set(numbers: list[int]) -> None:
    s, ref = SeqSet(), set()
    for x in numbers:
        assert s.add(x) == (x not in ref)
        ref.add(x)
    assert all((x in s) == (x in ref) for x in range(-2, 305))
    for x in (0, 17, 150, 301):
        assert s.count_at_least(x) == sum(1 for q in ref if q >= x)
    runs = sum(1 for q in ref if q - 1 not in ref)
    assert len(s) == runs


def test_the_sequence_set_joins_runs_at_its_bound(monkeypatch: pytest.MonkeyPatch) -> None:
    import cevkf.telemetry.seqset as seqset

    monkeypatch.setattr(seqset, "MAX_RUNS", 4)
    s = SeqSet()
    for x in range(0, 20, 2):  # ten runs of one
        s.add(x)
    assert len(s) == 4 and s.joined == 6  # the gaps 1, 3, ..., 11 taken as seen
    assert 13 not in s and 12 in s and 11 in s
