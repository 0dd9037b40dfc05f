"""The fault injector does what it says, reproducibly, and counts it."""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.telemetry.faults import FaultInjector


def _run(inj: FaultInjector, n: int = 2000) -> list[bytes]:
    out: list[bytes] = []
    for i in range(n):
        out += inj.process(b"CVKF" + i.to_bytes(4, "little") + bytes(60))
    return out + inj.flush()


def test_no_faults_sends_everything_in_order() -> None:
    out = _run(FaultInjector(np.random.default_rng(0)), 100)
    assert [int.from_bytes(d[4:8], "little") for d in out] == list(range(100))


def test_faults_are_counted_and_reproducible() -> None:
    kw = {
        "loss": 0.05,
        "truncate": 0.02,
        "corrupt": 0.02,
        "duplicate": 0.03,
        "reorder": 0.04,
        "garbage": 0.03,
    }
    a = FaultInjector(np.random.default_rng(5), **kw)
    b = FaultInjector(np.random.default_rng(5), **kw)
    out_a, out_b = _run(a), _run(b)
    assert out_a == out_b and a.counts == b.counts
    c = a.counts
    for name, p in (("lost", 0.05), ("duplicated", 0.03), ("reordered", 0.04)):
        assert abs(getattr(c, name) / 2000 - p) < 0.02, (name, c)
    intact = [d for d in out_a if len(d) == 68 and d[:4] == b"CVKF" and d[8:] == bytes(60)]
    seqs = [int.from_bytes(d[4:8], "little") for d in intact]
    # Every packet not lost, truncated or corrupted arrives intact, duplicates twice.
    assert len(set(seqs)) == 2000 - c.lost - c.truncated - c.corrupted
    assert len(seqs) - len(set(seqs)) == c.duplicated
    # A reordered packet comes after a newer one.
    newest, late = -1, 0
    seen: set[int] = set()
    for s in seqs:
        if s in seen:
            continue
        seen.add(s)
        late += s < newest
        newest = max(newest, s)
    assert late == c.reordered
    assert sum(1 for d in out_a if d[:4] != b"CVKF") == c.garbage
    assert c.sent == len(out_a)


def test_impossible_probabilities_are_refused() -> None:
    with pytest.raises(ValueError):
        FaultInjector(np.random.default_rng(0), loss=0.6, duplicate=0.6)
    with pytest.raises(ValueError):
        FaultInjector(np.random.default_rng(0), garbage=-0.1)
