#!/usr/bin/env python3
"""NEES and NIS of the streaming estimators over Monte Carlo shots, against their chi-square bounds.

    python tools/stream_consistency.py [--runs 50] [--duration 0.3] [--layout 9tap]
                                       [--truth table] [--method ekf] [--no-imu] [--jobs 2]
                                       [--no-static-error] [--no-consider] [--record-start S]
                                       [--rate HZ]

Each run simulates a default shot with its own seed (sensor noise, transducer
calibration and static error, IMU errors, the launch tip-off), then runs the
smoothing job on it (``cevkf smooth``: in-flight calibration of the FADS
epsilon, consider covariance; ``--no-consider`` as on the command line).
Following Bar-Shalom, Li and Kirubarajan (2001,
s.5.4), at every epoch the NEES ``e^T P^-1 e`` of (M, alpha, beta) is averaged
over the N runs; for a consistent estimator N times that average is
chi-square with 3N degrees of freedom, so it lies within
``[chi2_3N(0.025), chi2_3N(0.975)] / N`` at 95 % of the epochs. The same for
the NIS (each epoch's innovation chi-square over its degrees of freedom) and
for the calibration NEES (one value per run, chi-square with 2n dof).
Prints, for the filter and the smoother: the time-averaged NEES, the
fraction of epochs inside the 95 % band, and the bounds.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from cevkf.estimators.batch import EstimationWarning
from cevkf.layouts import load_layout
from cevkf.pipeline.evaluation.scoring import score_filter, score_smoother
from cevkf.pipeline.models.model_error import ModelErrorOptions
from cevkf.pipeline.offline.smooth_job import run_smooth
from cevkf.pipeline.quality.metrics import pooled_chi2
from cevkf.sim.config import SimConfig
from cevkf.sim.names import PRESSURE_TRUTHS
from cevkf.sim.simulate import simulate_shot


def one_run(job: tuple[int, argparse.Namespace]) -> dict[str, np.ndarray | float]:
    """One simulated shot through the smoothing job, scored against its truth."""
    seed, args = job
    warnings.simplefilter("ignore", EstimationWarning)
    cfg = SimConfig()  # the launch's tip-off is drawn from the seed (docs/simulator.md)
    tel = dataclasses.replace(cfg.telemetry, duration_s=args.duration,
                              record_start_s=cfg.telemetry.record_start_s
                              if args.record_start is None else args.record_start,
                              frame_rate_hz=cfg.telemetry.frame_rate_hz
                              if args.rate is None else args.rate)  # fmt: skip
    pc = dataclasses.replace(cfg.pressure, static_error=not args.no_static_error)
    layout = load_layout(args.layout)
    shot = simulate_shot(layout, dataclasses.replace(cfg, telemetry=tel, pressure=pc), seed,
                         pressure_truth=args.truth).shot  # fmt: skip
    mopt = ModelErrorOptions(consider=not args.no_consider)
    run = run_smooth(shot, method=args.method, imu=not args.no_imu, model_error=mopt)
    fs, ss = score_filter(run, shot), score_smoother(run, shot)
    assert fs.nis is not None and fs.nis_dof is not None
    return {
        "nees_filter": fs.flight.nees,
        "nees_smoother": ss.flight.nees,
        "nis": fs.nis,
        "nis_dof": fs.nis_dof,
        "cal_filter": fs.calibration_nees,
        "cal_smoother": ss.calibration_nees,
        "n_cal": fs.calibration_dof,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--duration", type=float, default=0.3, help="record length (s)")
    ap.add_argument("--record-start", type=float, default=None, help="default: the simulator's")
    ap.add_argument("--rate", type=float, default=None,
                    help="telemetry frame rate (Hz); default: the simulator's")  # fmt: skip
    ap.add_argument("--layout", default="9tap")
    ap.add_argument("--truth", default="table", choices=list(PRESSURE_TRUTHS))
    ap.add_argument(
        "--no-static-error",
        action="store_true",
        help="simulate without the transducers' static error curve",
    )
    ap.add_argument("--no-consider", action="store_true",
                    help="the smoothing job's --no-consider (no consider covariance)")  # fmt: skip
    ap.add_argument("--method", default="ekf", choices=["ekf", "ukf"])
    ap.add_argument("--no-imu", action="store_true", help="pressure-only process model")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    args = ap.parse_args(argv)
    jobs = [(args.first_seed + i, args) for i in range(args.runs)]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        runs = list(pool.map(one_run, jobs))
    n = len(runs)
    kk = min(r["nees_filter"].shape[0] for r in runs)  # type: ignore[union-attr]
    print(
        f"{n} runs, {args.layout}, truth {args.truth}, {args.method}, "
        f"{'pressure-only' if args.no_imu else 'IMU-aided'}, {args.duration:g} s records, "
        f"{kk} epochs"
    )
    print(f"{'quantity':<28}{'mean':>8}{'expected':>10}{'95% band':>20}{'epochs in band':>16}")
    for label in ("filter", "smoother"):
        # N times the run average of the NEES is chi-square with 3N dof (Bar-Shalom s.5.4).
        pool = pooled_chi2([r[f"nees_{label}"][:kk] for r in runs], 3)  # type: ignore[index]
        lo3, hi3 = 3 * float(pool.lo[0]), 3 * float(pool.hi[0])
        print(
            f"{'NEES (M, a, b), ' + label:<28}{3 * pool.mean_ratio:>8.3f}{3:>10}"
            f"{f'[{lo3:.3f}, {hi3:.3f}]':>20}{pool.inside:>16.3f}"
        )
    # NIS per epoch, normalised by its dof: sum over runs is chi-square(sum of dof).
    nis = pooled_chi2([r["nis"][:kk] for r in runs],  # type: ignore[index]
                      [r["nis_dof"][:kk] for r in runs])  # type: ignore[index]  # fmt: skip
    print(
        f"{'NIS / dof, filter':<28}{nis.mean_ratio:>8.3f}{1:>10}"
        f"{f'[{np.median(nis.lo):.3f}, {np.median(nis.hi):.3f}]':>20}{nis.inside:>16.3f}"
    )
    n_cal = int(runs[0]["n_cal"])  # type: ignore[arg-type]
    for label in ("filter", "smoother"):
        cal = np.array([r[f"cal_{label}"] for r in runs], dtype=float)
        pool = pooled_chi2(cal[:, None], n_cal)
        clo, chi = n_cal * float(pool.lo[0]), n_cal * float(pool.hi[0])
        print(
            f"{'calibration NEES, ' + label:<28}{n_cal * pool.mean_ratio:>8.2f}{n_cal:>10}"
            f"{f'[{clo:.2f}, {chi:.2f}]':>20}{'(runs ' + str(n) + ')':>16}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
