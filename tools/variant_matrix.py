#!/usr/bin/env python3
"""Every estimator variant on a grid of simulated shots: accuracy and honesty, pooled.

    python tools/variant_matrix.py [--durations 0.15,0.3] [--rates 2300,11500]
                                   [--layouts 5tap,9tap] [--truths table,fads,shifted]
                                   [--seeds 3] [--variants all|NAME,...] [--workers 2]
                                   [--ukf-max-epochs 1000] [--faults] [--csv FILE]

For every shot of the grid (``cevkf simulate``'s defaults with the given record
length, frame rate, layout, pressure truth and seed) runs, through the job
functions the command line runs (``run_batch``, ``run_smooth``):

- ``batch-ls``, ``batch-minvar``: the thesis's batch method;
- ``{ekf,ukf}-{imu,ncr}[-nocal]-{smoother,filter}``: the smoothing job's RTS smoother
  and its forward pass, IMU-aided or pressure-only, with the model calibration on
  (the default) or off (``--no-model-cal``: the table as it is, its uncertainty
  considered).

Prints one row per (variant, truth) pooled over the grid: RMS error of Mach,
alpha, beta; the fraction of instants whose truth is within 3 sigma (pooled, and
the worst shot's); the mean NEES of (M, alpha, beta) with its two-sided 99 %
band for the pooled instants; the ratio of the pooled alpha and beta RMS to
batch minimum variance's on the same shots, and the worst shot's own ratio
(``worst``: the larger of alpha's and beta's); and the shots that failed (an
error or exit-4-like result). Flags: ``COV`` pooled coverage below 0.95 or a
shot below 0.80, ``NEES`` the mean NEES outside its band, ``ACC`` a smoother
whose pooled RMS is larger than batch minvar's.

The UKF cells skip shots with more than ``--ukf-max-epochs`` epochs (the UKF
costs O(n^3) a sample); say which in the closing note.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
import time
import traceback
import warnings
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

import numpy as np

from _grid import add_grid_arguments, grid_shot, grid_specs

BATCH = ("batch-ls", "batch-minvar")


def smooth_variants() -> list[str]:
    out = []
    for method, proc, cal in itertools.product(("ekf", "ukf"), ("imu", "ncr"), ("", "-nocal")):
        out.append(f"{method}-{proc}{cal}")
    return out


def run_shot(spec: dict[str, Any], variants: list[str], ukf_max_epochs: int) -> list[dict]:
    """Every asked variant on one simulated shot: one row per (variant, estimator)."""
    from cevkf.estimators.batch import EstimationWarning
    from cevkf.pipeline.evaluation.scoring import score_batch, score_filter, score_smoother
    from cevkf.pipeline.models.model_error import ModelErrorOptions
    from cevkf.pipeline.offline.batch_job import run_batch
    from cevkf.pipeline.offline.smooth_job import run_smooth

    warnings.simplefilter("ignore", EstimationWarning)
    warnings.simplefilter("ignore", RuntimeWarning)
    shot = grid_shot(spec)
    n_epochs = round(spec["duration"] * spec["rate"])
    rows: list[dict] = []

    def add(variant: str, est: str, score: Any, seconds: float, note: str = "") -> None:
        fl = score.flight
        rows.append(
            {
                **spec,
                "variant": variant,
                "estimator": est,
                "n": int(fl.nees.shape[0]),
                "ms": (fl.rms**2).tolist(),
                "within3": fl.within_3sigma.tolist(),
                "nees_sum": float(np.sum(fl.nees)),
                "seconds": seconds,
                "note": note,
            }
        )

    def fail(variant: str, est: str, exc: BaseException) -> None:
        rows.append({**spec, "variant": variant, "estimator": est, "error": repr(exc)[:300]})

    for v in variants:
        t0 = time.perf_counter()
        if v in BATCH:
            try:
                run = run_batch(shot, method=v.split("-")[1])
                if not run.solution.converged:
                    raise RuntimeError("batch did not converge")
                add(v, "batch", score_batch(run, shot), time.perf_counter() - t0)
            except Exception as exc:  # a failed variant is a result
                fail(v, "batch", exc)
            continue
        method, proc = v.split("-")[:2]
        cal = not v.endswith("-nocal")
        if method == "ukf" and n_epochs > ukf_max_epochs:
            continue
        try:
            mopt = ModelErrorOptions(calibrate=cal)  # as --no-model-cal: consider stays on
            srun = run_smooth(shot, method=method, imu=proc == "imu", model_error=mopt)
            dt = time.perf_counter() - t0
            note = "; ".join(srun.notes)
            add(f"{v}-smoother", "smoother", score_smoother(srun, shot), dt, note)
            add(f"{v}-filter", "filter", score_filter(srun, shot), dt, note)
        except Exception as exc:
            fail(f"{v}-smoother", "smoother", exc)
            if "--debug" in sys.argv:
                traceback.print_exc()
    return rows


def nees_band(n_instants: int, level: float = 0.99) -> tuple[float, float]:
    """Two-sided band of the mean of ``n_instants`` chi-square(3) NEES values.

    The instants of one shot are strongly correlated (a smoother's error is
    smooth): the band is taken for one independent value per 20 instants, which
    is generous rather than tight.
    """
    from scipy.stats import chi2

    m = max(1, n_instants // 20)
    a = (1 - level) / 2
    return float(chi2.ppf(a, 3 * m) / m), float(chi2.ppf(1 - a, 3 * m) / m)


def table(rows: list[dict]) -> str:
    ok = [r for r in rows if "error" not in r]
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in ok:
        groups[(r["variant"], r["truth"])].append(r)
    failures: dict[tuple[str, str], int] = defaultdict(int)
    for r in rows:
        if "error" in r:
            failures[(r["variant"], r["truth"])] += 1
    # Batch minvar per shot, for the accuracy ratio.
    ref = {
        (r["duration"], r["rate"], r["layout"], r["truth"], r["seed"]): r
        for r in ok
        if r["variant"] == "batch-minvar"
    }
    head = (
        f"{'variant':<26}{'truth':<8}{'shots':>5}  {'M rms':>8} {'a rms':>7} {'b rms':>7}"
        f"  {'M 3s':>5} {'a 3s':>5} {'b 3s':>5} {'worst':>5}  {'NEES':>6} {'band':>11}"
        f"  {'a/bmv':>6} {'b/bmv':>6} {'worst':>6} {'fail':>4}  flags"
    )
    lines = [head, "-" * len(head)]
    keys = sorted(set(groups) | set(failures))
    for key in keys:
        g = groups.get(key, [])
        if not g:
            lines.append(f"{key[0]:<26}{key[1]:<8}{0:>5}  (every shot failed: {failures[key]})")
            continue
        n = np.array([r["n"] for r in g], dtype=float)
        ms = np.array([r["ms"] for r in g])
        w3 = np.array([r["within3"] for r in g])
        rms = np.sqrt((ms * n[:, None]).sum(0) / n.sum())
        cov = (w3 * n[:, None]).sum(0) / n.sum()
        worst = float(w3.min())
        nees = sum(r["nees_sum"] for r in g) / n.sum()
        lo, hi = nees_band(int(n.sum()))
        # Accuracy against batch minimum variance on the same shots: the ratio of the
        # pooled RMS (what the ACC flag tests), and the worst shot's own ratio (a ratio
        # of two errors each dominated by its shot's static error: heavy-tailed).
        ratios, mine, theirs = [], [], []
        for r in g:
            b = ref.get((r["duration"], r["rate"], r["layout"], r["truth"], r["seed"]))
            if b is not None:
                ratios.append(np.sqrt(np.array(r["ms"]) / np.array(b["ms"])))
                mine.append(np.array(r["ms"]) * r["n"])
                theirs.append(np.array(b["ms"]) * r["n"])
        rat = np.sqrt(np.sum(mine, axis=0) / np.sum(theirs, axis=0)) if ratios else [math.nan] * 3
        worst_rat = np.max(ratios, axis=0) if ratios else [math.nan] * 3
        flags = []
        if cov.min() < 0.95 or worst < 0.80:
            flags.append("COV")
        if not lo <= nees <= hi:
            flags.append("NEES")
        if key[0].endswith("smoother") and ratios and max(rat[1], rat[2]) > 1.0:
            flags.append("ACC")
        if failures.get(key):
            flags.append("FAIL")
        lines.append(
            f"{key[0]:<26}{key[1]:<8}{len(g):>5}  {rms[0]:>8.5f} {np.degrees(rms[1]):>7.4f} "
            f"{np.degrees(rms[2]):>7.4f}  {cov[0]:>5.3f} {cov[1]:>5.3f} {cov[2]:>5.3f} "
            f"{worst:>5.2f}  {nees:>6.2f} {lo:>5.2f}-{hi:<5.2f}  {rat[1]:>6.2f} {rat[2]:>6.2f} "
            f"{max(worst_rat[1], worst_rat[2]):>6.2f} "
            f"{failures.get(key, 0):>4}  {' '.join(flags)}"
        )
    errs = [r for r in rows if "error" in r]
    if errs:
        lines.append("")
        lines.append("failures:")
        for r in errs:
            lines.append(
                f"  {r['variant']} {r['truth']} {r['layout']} {r['duration']} s {r['rate']} Hz "
                f"seed {r['seed']}: {r['error']}"
            )
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_grid_arguments(ap, first_seed=0)
    ap.add_argument("--variants", default="all")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--ukf-max-epochs", type=int, default=1000)
    ap.add_argument("--csv", help="also write every row here")
    ap.add_argument(
        "--faults",
        action="store_true",
        help="telemetry faults: 3 %% of the frames lost in bursts, bit flips in 0.05 %% of words",
    )
    ap.add_argument("--debug", action="store_true")
    args = ap.parse_args()
    variants = [*BATCH, *smooth_variants()] if args.variants == "all" else args.variants.split(",")
    if "batch-minvar" not in variants:
        variants = ["batch-minvar", *variants]  # the reference of the accuracy ratio
    specs = grid_specs(args, faults=args.faults)
    t0 = time.perf_counter()
    rows: list[dict] = []
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futs = [pool.submit(run_shot, s, variants, args.ukf_max_epochs) for s in specs]
        for i, f in enumerate(as_completed(futs)):
            rows += f.result()
            print(f"  {i + 1}/{len(futs)} shots", file=sys.stderr, flush=True)
    print(
        f"{len(specs)} shots ({args.durations} s x {args.rates} Hz x {args.layouts} x "
        f"{args.truths} x {args.seeds} seeds), {time.perf_counter() - t0:.0f} s"
    )
    print(table(rows))
    if args.csv:
        import pandas as pd

        pd.DataFrame(rows).to_csv(args.csv, index=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
