"""The telemetry packet format: round trips, and every damaged datagram classified."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from cevkf.telemetry.packets import (
    CORRUPT,
    GARBAGE,
    HEADER_BYTES,
    TRUNCATED,
    Bad,
    End,
    MetaFragment,
    Rows,
    decode,
    encode_end,
    encode_meta,
    encode_rows,
    meta_fragments,
    rows_per_packet,
)


def _packets() -> list[bytes]:
    rng = np.random.default_rng(0)
    doc = b'{"format": "x"}' * 40
    chunks = meta_fragments(doc, 200)
    out = [encode_meta(7, i, 0.5, i, len(chunks), doc, c) for i, c in enumerate(chunks)]
    out.append(encode_rows(7, 10, 0.25, 1, 1000, rng.normal(size=(4, 36))))
    out.append(encode_end(7, 11, 1.05, 11, [11500, 69000, 20]))
    return out


def test_rows_round_trip_exactly() -> None:
    v = np.random.default_rng(1).normal(size=(5, 36)) * 1e5
    pk = decode(encode_rows(0xDEADBEEF, 42, 0.123456789, 2, 77, v))
    assert isinstance(pk, Rows)
    assert (pk.header.session, pk.header.seq, pk.header.t_s) == (0xDEADBEEF, 42, 0.123456789)
    assert pk.table == 2 and pk.first_row == 77
    assert np.array_equal(pk.values, v)


def test_metadata_fragments_rebuild_the_document() -> None:
    doc = bytes(range(256)) * 30
    chunks = meta_fragments(doc, 300)
    assert len(chunks) > 1 and all(len(encode_meta(1, 0, 0, 0, 1, doc, c)) <= 300 for c in chunks)
    got = [decode(encode_meta(1, i, 0.0, i, len(chunks), doc, c)) for i, c in enumerate(chunks)]
    assert all(isinstance(g, MetaFragment) for g in got)
    frags = [g for g in got if isinstance(g, MetaFragment)]
    joined = b"".join(f.data for f in sorted(frags, key=lambda f: f.index))
    assert joined == doc and frags[0].length == len(doc) and frags[0].doc_crc == zlib.crc32(doc)


def test_end_round_trip() -> None:
    pk = decode(encode_end(3, 9, 1.0, 9, [1, 2, 3]))
    assert isinstance(pk, End) and pk.packets == 9 and pk.rows == (1, 2, 3)


@pytest.mark.parametrize("max_datagram", [200, 1400, 9000])
def test_rows_per_packet_fits_the_datagram(max_datagram: int) -> None:
    for n_cols in (2, 7, 36):
        if 8 * n_cols + 40 > max_datagram:
            with pytest.raises(ValueError, match="needs datagrams of 328 bytes"):
                rows_per_packet(n_cols, max_datagram)
            continue
        n = rows_per_packet(n_cols, max_datagram)
        assert len(encode_rows(0, 0, 0.0, 0, 0, np.zeros((n, n_cols)))) <= max_datagram
        assert len(encode_rows(0, 0, 0.0, 0, 0, np.zeros((n + 1, n_cols)))) > max_datagram


def test_every_prefix_of_a_packet_is_truncated() -> None:
    for data in _packets():
        for cut in range(4, len(data)):
            bad = decode(data[:cut])
            assert isinstance(bad, Bad) and bad.why == TRUNCATED, (cut, len(data), bad)


def test_a_flipped_bit_after_the_header_is_corrupt() -> None:
    rng = np.random.default_rng(2)
    for data in _packets():
        for _ in range(50):
            b = bytearray(data)
            pos = int(rng.integers(HEADER_BYTES + 16, len(b))) if len(b) > 44 else len(b) - 1
            b[pos] ^= 1 << int(rng.integers(0, 8))
            bad = decode(bytes(b))
            assert isinstance(bad, Bad) and bad.why == CORRUPT


def test_garbage_and_foreign_formats() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        data = rng.integers(0, 256, int(rng.integers(0, 300)), dtype=np.uint8).tobytes()
        bad = decode(data)
        assert isinstance(bad, Bad) and bad.why == GARBAGE
    good = _packets()[-2]
    wrong_version = good[:4] + bytes([2]) + good[5:]
    wrong_kind = good[:5] + bytes([9]) + good[6:]
    for data in (wrong_version, wrong_kind, b"CVK", b""):
        bad = decode(data)
        assert isinstance(bad, Bad) and bad.why == GARBAGE


def test_a_longer_datagram_than_declared_is_corrupt() -> None:
    data = _packets()[-2]
    body = data[:-4] + b"\x00\x00"
    padded = body + zlib.crc32(body).to_bytes(4, "little")
    bad = decode(padded)
    assert isinstance(bad, Bad) and bad.why == CORRUPT
