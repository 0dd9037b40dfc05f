#!/usr/bin/env python3
"""``cevkf check`` on a grid of simulated shots: which checks pass, pooled per check.

    python tools/check_grid.py [--durations 0.15,0.3] [--rates 2300,11500]
                               [--layouts 5tap,9tap] [--truths table,fads,shifted]
                               [--seeds 3] [--epochs 1000] [--workers 2] [--csv FILE]

For every shot of the grid (``cevkf simulate``'s defaults with the given record
length, frame rate, layout, pressure truth and seed) runs the checks ``cevkf check``
runs (:func:`cevkf.pipeline.offline.checks.run_checks` on the default smoothing job, EKF)
and prints, per check, how many shots it passed and the worst measured value
against its limit. The deterministic checks -- (a) smoother = batch on the reset
model, (b) EKF = UKF on the linear model, (c) the smoother's covariance below the
filter's, (e) smoother = trajectory MAP -- should pass on every shot; the
statistical ones (NIS, NEES) fail at their nominal rate at most: their rate is
printed beside the 1 % a two-sided 99 % band allows.
"""

from __future__ import annotations

import argparse
import sys
import time
import traceback
import warnings
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from _grid import add_grid_arguments, grid_shot, grid_specs


def run_shot(spec: dict[str, Any], epochs: int) -> list[dict[str, Any]]:
    """The checks on one simulated shot: one row per check."""
    from cevkf.pipeline.offline.checks import run_checks
    from cevkf.pipeline.offline.smooth_job import run_smooth

    warnings.simplefilter("ignore")
    shot = grid_shot(spec)
    t0 = time.perf_counter()
    try:
        rows = run_checks(run_smooth(shot), shot, epochs=epochs)
    except Exception as exc:  # a crash is a result of the grid, reported with its shot
        err = {"check": "error", "passed": False, "measured": float("nan"), "limit": None}
        return [{**spec, **err, "value": repr(exc)[:200], "trace": traceback.format_exc()}]
    dt = time.perf_counter() - t0
    return [{**spec, "check": r.name, "passed": bool(r.passed), "measured": r.measured,
             "limit": r.limit, "value": r.value, "criterion": r.criterion, "seconds": dt}
            for r in rows]  # fmt: skip


def _name(spec: dict[str, Any]) -> str:
    return (
        f"{spec['duration']:g}s/{spec['rate']:g}Hz/{spec['layout']}/{spec['truth']}/s{spec['seed']}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    add_grid_arguments(ap, first_seed=1)
    ap.add_argument("--epochs", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--csv", default=None, help="also write every row here")
    args = ap.parse_args(argv)
    specs = grid_specs(args)
    rows: list[dict[str, Any]] = []
    with ProcessPoolExecutor(args.workers) as pool:
        futures = [pool.submit(run_shot, s, args.epochs) for s in specs]
        for f in as_completed(futures):
            rows.extend(f.result())
    by: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by[r["check"]].append(r)
    print(
        f"{len(specs)} shots: durations {args.durations} s, rates {args.rates} Hz, "
        f"layouts {args.layouts}, truths {args.truths}, {args.seeds} seeds; EKF smoothing job"
    )
    head = f"{'check':<44}{'passed':>10}{'worst measured':>17}{'limit':>12}  worst shot"
    print(head)
    print("-" * (len(head) + 24))
    for name, rs in by.items():
        ok = sum(r["passed"] for r in rs)
        finite = [r for r in rs if r["limit"] is not None and r["measured"] == r["measured"]]
        # The worst is the largest for an upper bound ("<="), the smallest for a lower one.
        lower = any(">=" in str(r.get("criterion", "")) for r in finite)
        pick = min if lower else max
        worst = pick(finite, key=lambda r: r["measured"], default=None)
        failed = [r for r in rs if not r["passed"]]
        shot = _name(failed[0]) if failed else (_name(worst) if worst else "")
        wm = f"{worst['measured']:.3g}" if worst else "-"
        wl = f"{worst['limit']:.3g}" if worst else "-"
        print(f"{name:<44}{ok:>5}/{len(rs):<4}{wm:>17}{wl:>12}  {shot}")
    for r in rows:
        if r["check"] == "error":
            print(f"\nerror on {_name(r)}:\n{r['trace']}", file=sys.stderr)
    if args.csv:
        import pandas as pd

        pd.DataFrame([{k: v for k, v in r.items() if k != "trace"} for r in rows]).to_csv(
            args.csv, index=False
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
