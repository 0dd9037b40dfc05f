#!/usr/bin/env python3
"""Speed of the streaming estimators: whole commands, and per-sample cost against filterpy.

    python tools/bench_stream.py [--shot DIR] [--duration 1.0] [--repeat 3]
                                 [--filterpy-epochs 300] [--no-commands]

On a full-rate 9-tap shot with IMU (simulated into a temporary directory
unless ``--shot`` names one):

1. Wall time of the whole commands ``cevkf batch``, ``cevkf smooth --filter
   ekf`` and ``cevkf smooth --filter ukf`` (new processes, median of
   ``--repeat`` runs after one warm-up that fills the numba cache).
2. In one process, the cost per pressure sample of one forward pass of the
   compiled EKF and UKF over the whole shot, next to filterpy's EKF and UKF
   driven through the same model over its first ``--filterpy-epochs``
   epochs (filterpy needs minutes for the whole shot), and their ratio
   (medians of ``--repeat`` alternating runs).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

from _shots import simulate
from cevkf.aerodb import bind, default_database
from cevkf.estimators.batch import EstimationWarning
from cevkf.estimators.sequential import initial_prior, run_filter
from cevkf.pipeline.inputs.ambient import shot_atmosphere
from cevkf.pipeline.inputs.stream_build import build_stream
from cevkf.pipeline.models.filter_setup import filter_model
from cevkf.pipeline.models.priors import build_prior
from cevkf.shot.io import read_shot


def _command_times(shot_dir: Path, work: Path, repeat: int) -> list[tuple[str, float, float]]:
    commands = [
        ("cevkf batch", ["batch"]),
        ("cevkf smooth --filter ekf", ["smooth", "--filter", "ekf"]),
        ("cevkf smooth --filter ukf", ["smooth", "--filter", "ukf"]),
    ]
    rows = []
    for n_cmd, (label, args) in enumerate(commands):
        times = []
        for i in range(repeat + 1):  # the first run warms the numba cache
            out = work / f"out-{n_cmd}-{i}"
            cmd = [sys.executable, "-m", "cevkf", *args, str(shot_dir), "-o", str(out), "-q"]
            t0 = time.perf_counter()
            done = subprocess.run(cmd, capture_output=True, text=True)
            dt = time.perf_counter() - t0
            if done.returncode != 0:
                raise SystemExit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr}")
            if i:
                times.append(dt)
        rows.append((label, statistics.median(times), min(times)))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--shot", help="shot directory (default: simulate one)")
    ap.add_argument("--duration", type=float, default=1.0, help="simulated record length (s)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--filterpy-epochs", type=int, default=300)
    ap.add_argument("--no-commands", action="store_true", help="skip the whole-command timings")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", EstimationWarning)
    with tempfile.TemporaryDirectory(prefix="cevkf-bench-") as tmp:
        work = Path(tmp)
        shot_dir = (
            Path(args.shot)
            if args.shot
            else simulate(
                work, args.duration, "--seed", "1", "--start", "0.05", "--pressure-truth", "table"
            )
        )
        shot = read_shot(shot_dir)
        atm = shot_atmosphere(shot)
        sb = build_stream(shot, atm)
        prior, _ = build_prior(shot, sb.instants, atm, {})
        model = filter_model(bind(default_database(), shot.meta.layout), shot, sb)
        n_samples = int(sb.stream.n_samples)
        lo, hi = shot.time_span_s
        print(
            f"shot {shot.meta.shot_id}: {hi - lo:.3f} s, {sb.stream.n_epochs} epochs, "
            f"{n_samples} pressure samples, state dimension {model.state.n}"
        )
        if not args.no_commands:
            print(f"\n{'command':<28}{'median s':>10}{'best s':>10}")
            for label, med, best in _command_times(shot_dir, work, args.repeat):
                print(f"{label:<28}{med:>10.2f}{best:>10.2f}")
        start = initial_prior(model, sb.stream, prior)
        k = min(args.filterpy_epochs, sb.stream.n_epochs)
        part = sb.stream.slice_epochs(0, k)
        part_prior = dataclasses.replace(prior, x_mean=prior.x_mean[:k])
        print(
            f"\n{'engine':<22}{'epochs':>8}{'us/sample':>11}{'samples/s':>12}"
            f"{'x real time':>13}{'speed-up':>10}"
        )
        for method in ("ekf", "ukf"):
            run_filter(model, part, part_prior, method=method, start=start)  # compile / load
            t_c, t_f = [], []
            for _ in range(args.repeat):  # medians: these machines are noisy
                t0 = time.perf_counter()
                run_filter(model, sb.stream, prior, method=method, start=start)
                t_c.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                run_filter(model, part, part_prior, method=method, engine="filterpy", start=start)
                t_f.append(time.perf_counter() - t0)
            dt_c, dt_f = statistics.median(t_c), statistics.median(t_f)
            per_c = dt_c / n_samples
            per_f = dt_f / max(int(part.n_samples), 1)
            span = hi - lo
            print(
                f"{method + ' compiled':<22}{sb.stream.n_epochs:>8}{1e6 * per_c:>11.2f}"
                f"{1 / per_c:>12.0f}{span / dt_c:>13.2f}{per_f / per_c:>10.1f}"
            )
            print(
                f"{method + ' filterpy':<22}{k:>8}{1e6 * per_f:>11.2f}{1 / per_f:>12.0f}"
                f"{span * k / sb.stream.n_epochs / dt_f:>13.3f}{'1.0':>10}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
