#!/usr/bin/env python3
"""Two runs' outputs, file by file: the same to the bit, or where and by how much not.

    python tools/compare_outputs.py A B [--ignore-columns REGEX] [--ignore-keys REGEX]

``A`` and ``B`` are output directories (``cevkf batch/smooth/run -o``) or single
files (a ``cevkf replay`` estimate file, a report). For a refactoring that
must change nothing: CSV files are compared value by value (every column, the
same rows and order), JSON documents key by key, anything else byte by byte.
What a run measures of itself differs from run to run and is left out:
columns matching ``--ignore-columns`` (default: latencies and ages, ``*_ms``)
and keys matching ``--ignore-keys`` (default: timings, memory, paths, the
version, warm-up and wall-clock figures). Prints one line per file —
``identical``, or the number of values that differ and the largest absolute
and relative difference — and exits 1 when anything differs (0 when all is
identical).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

IGNORE_COLUMNS = r"(latency|age)_ms$"
IGNORE_KEYS = (
    r"(_s|_ms|_mb|_per_s|_real_time_multiple.*|real_time_multiple.*|utilisation|wall.*|"
    r"timing.*|timings|shot_dir_abs|cevkf_version|python|peak_rss_mb|latency_ms|age_ms|"
    r"startup|frames_by_step|step_changes|frame_step_.*|kept_up|max_lag_ms)$"
)


def compare_json(a: Any, b: Any, skip: re.Pattern[str], path: str = "") -> list[str]:
    """Paths at which two JSON documents differ (keys matching ``skip`` left out)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if skip.search(k):
                continue
            if k not in a or k not in b:
                out.append(f"{path}/{k}: only in {'B' if k not in a else 'A'}")
                continue
            out += compare_json(a[k], b[k], skip, f"{path}/{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} against {len(b)} items"]
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True))
                for d in compare_json(x, y, skip, f"{path}[{i}]")]  # fmt: skip
    same = a == b or (isinstance(a, float) and isinstance(b, float)
                      and math.isnan(a) and math.isnan(b))  # fmt: skip
    return [] if same else [f"{path}: {a!r} against {b!r}"]


def compare_csv(a: Path, b: Path, skip: re.Pattern[str]) -> str:
    """One line: identical, or how many values differ and by how much."""
    da, db = pd.read_csv(a), pd.read_csv(b)
    extra = [c for c in list(da.columns) + list(db.columns)
             if not (c in da.columns and c in db.columns) and not skip.search(c)]  # fmt: skip
    if extra:
        return f"columns in one only: {extra}"
    if da.shape[0] != db.shape[0]:
        return f"{da.shape[0]} against {db.shape[0]} rows"
    cols = [c for c in da.columns if c in db.columns and not skip.search(c)]
    n_diff, worst_abs, worst_rel, where = 0, 0.0, 0.0, ""
    for c in cols:
        x, y = da[c].to_numpy(), db[c].to_numpy()
        if x.dtype.kind in "fiu" and y.dtype.kind in "fiu":
            x, y = x.astype(float), y.astype(float)
            diff = ~((x == y) | (np.isnan(x) & np.isnan(y)))
            if diff.any():
                n_diff += int(diff.sum())
                d = np.abs(x[diff] - y[diff])
                r = d / np.maximum(np.abs(y[diff]), 1e-300)
                if float(d.max()) > worst_abs:
                    worst_abs, where = float(d.max()), c
                worst_rel = max(worst_rel, float(r.max()))
        else:
            diff = x != y
            n_diff += int(np.sum(diff))
    if n_diff == 0:
        return "identical"
    return f"{n_diff} values differ (largest {worst_abs:.3g} in {where}, relative {worst_rel:.3g})"


def compare_file(a: Path, b: Path, cols: re.Pattern[str], keys: re.Pattern[str]) -> str:
    if a.suffix == ".csv":
        return compare_csv(a, b, cols)
    if a.suffix == ".json":
        diffs = compare_json(json.loads(a.read_text()), json.loads(b.read_text()), keys)
        return "identical" if not diffs else f"{len(diffs)} differ: " + "; ".join(diffs[:3])
    if a.suffix == ".jsonl":
        la, lb = a.read_text().splitlines(), b.read_text().splitlines()
        if len(la) != len(lb):
            return f"{len(la)} against {len(lb)} lines"
        diffs = [d for x, y in zip(la, lb, strict=True)
                 for d in compare_json(json.loads(x), json.loads(y), cols)]  # fmt: skip
        return "identical" if not diffs else f"{len(diffs)} differ: " + "; ".join(diffs[:3])
    return "identical" if a.read_bytes() == b.read_bytes() else "bytes differ"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--ignore-columns", default=IGNORE_COLUMNS)
    ap.add_argument("--ignore-keys", default=IGNORE_KEYS)
    args = ap.parse_args(argv)
    cols, keys = re.compile(args.ignore_columns), re.compile(args.ignore_keys)
    if args.a.is_dir():
        names = sorted({p.name for p in args.a.iterdir()} | {p.name for p in args.b.iterdir()})
        pairs = [(args.a / n, args.b / n) for n in names]
    else:
        pairs = [(args.a, args.b)]
    same = True
    for a, b in pairs:
        if not a.exists() or not b.exists():
            line = f"only in {'B' if not a.exists() else 'A'}"
        elif a.is_dir():
            line = "a directory (not compared)"
        else:
            line = compare_file(a, b, cols, keys)
        same &= line in ("identical", "a directory (not compared)")
        print(f"{a.name:<28} {line}")
    print("all identical" if same else "DIFFERENT")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
