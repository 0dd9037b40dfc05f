#!/usr/bin/env python3
"""Wall time of one Monte Carlo campaign on a LocalCluster of 1 and of 2 workers.

    python tools/bench_campaign.py [--runs 100] [--workers 1,2] [--keep DIR] [campaign options]

Runs ``cevkf montecarlo --runs N -o DIR/wK --workers K -q`` afresh for every K
(extra options, e.g. ``--duration 0.3 --rate 2000``, are passed through) and
prints, per K: the wall time of the whole command (interpreter, cluster start,
runs, table and figures), the time from the first submission to the last result,
runs per minute, and the speed-up against the first K. The campaigns are the same
(same seeds and settings), so their tables agree row for row except for timings
and worker ids; the script checks that. With ``--keep`` the campaign
directories stay in DIR (by default a temporary directory, removed).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

TIMING_COLUMNS = ["time_s", "simulate_s", "worker_pid"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    ap.add_argument("--keep", metavar="DIR", help="keep the campaigns in DIR")
    args, extra = ap.parse_known_args(argv)
    counts = [int(k) for k in args.workers.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.keep or tmp)
        base.mkdir(parents=True, exist_ok=True)
        rows = []
        tables = []
        for k in counts:
            out = base / f"w{k}"
            cmd = [sys.executable, "-m", "cevkf", "montecarlo", "--runs", str(args.runs),
                   "--workers", str(k), "-o", str(out), "--force", "-q", *extra]  # fmt: skip
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            wall = time.perf_counter() - t0
            timing = json.loads((out / "summary.json").read_text())["timing"]
            tables.append(pd.read_csv(out / "results.csv"))
            rows.append((k, wall, timing["wall_s"], timing["startup_s"]))
        print(f"campaign of {args.runs} runs, options: {' '.join(extra) or '(defaults)'}")
        print(f"{'workers':>8}{'command s':>11}{'runs s':>9}{'start s':>9}{'runs/min':>10}"
              f"{'speed-up':>10}")  # fmt: skip
        for k, wall, runs_s, start_s in rows:
            print(f"{k:>8}{wall:>11.1f}{runs_s:>9.1f}{start_s:>9.1f}"
                  f"{60 * args.runs / runs_s:>10.1f}{rows[0][2] / runs_s:>10.2f}")  # fmt: skip
        ref = tables[0].drop(columns=TIMING_COLUMNS)
        for k, t in zip(counts[1:], tables[1:], strict=True):
            same = ref.equals(t.drop(columns=TIMING_COLUMNS))
            print(f"table with {k} workers {'identical to' if same else 'DIFFERS from'} "
                  f"the one with {counts[0]} (timings aside)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
