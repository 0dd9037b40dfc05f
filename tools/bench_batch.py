#!/usr/bin/env python3
"""Benchmark: batch estimation of a full-rate 2-second 9-tap shot (~23 000 instants).

    python tools/bench_batch.py [--duration 2.0] [--method minvar] [--layout 9tap]

Simulates the shot into a temporary directory, then runs ``cevkf batch`` on it
in a child process and reports the solver's iterations, convergence and time
(as ``summary.json`` has it: the first solve in a fresh process, which also
loads numba's compiled kernels), the wall time of the whole command, and the
child's peak resident memory (``ru_maxrss``; it includes the interpreter,
numpy, pandas and numba, about 200 MB before any data).

Then, in this process, the same solve ``--repeat`` times after a warm-up run,
split into its two phases (from the solver's progress reports): the
per-instant fits that make the start, and the Gauss-Newton iterations with
the final covariances. The best of the repeats is printed: timings vary with
whatever else the machine runs, so say whether it was idle.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

from cevkf.estimators.batch import EstimationWarning
from cevkf.layouts import load_layout
from cevkf.pipeline.offline.batch_job import run_batch
from cevkf.progress import progress
from cevkf.shot.io import write_shot
from cevkf.sim.config import SimConfig
from cevkf.sim.simulate import simulate_shot


class PhaseClock:
    """A progress task that notes when the solver enters each phase."""

    def __init__(self) -> None:
        self.marks: list[tuple[float, str]] = []

    def update(
        self,
        *,
        advance: float = 0.0,
        completed: float | None = None,
        total: float | None = None,
        description: str | None = None,
    ) -> None:
        """Record the time of every description change."""
        if description is not None:
            self.marks.append((time.perf_counter(), description))

    def phase_start(self, prefix: str) -> float:
        """Time of the first report whose description starts with ``prefix``."""
        return next(t for t, d in self.marks if d.startswith(prefix))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--method", choices=["ls", "minvar"], default="minvar")
    ap.add_argument("--layout", default="9tap")
    ap.add_argument("--format", choices=["csv", "parquet"], default="parquet")
    ap.add_argument("--repeat", type=int, default=3, help="in-process solves to time (best)")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    args = ap.parse_args(argv)
    cfg = SimConfig()
    cfg = dataclasses.replace(
        cfg, telemetry=dataclasses.replace(cfg.telemetry, duration_s=args.duration)
    )
    with tempfile.TemporaryDirectory() as tmp:
        shot_dir = Path(tmp) / "shot"
        out_dir = Path(tmp) / "out"
        with progress("simulating the shot", quiet=args.quiet) as task:
            shot = simulate_shot(load_layout(args.layout), cfg, 0, progress=task).shot
            write_shot(shot, shot_dir, fmt=args.format)
        t0 = time.perf_counter()
        with progress("cevkf batch (child process)", quiet=args.quiet):
            proc = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "cevkf",
                    "batch",
                    str(shot_dir),
                    "-o",
                    str(out_dir),
                    "--method",
                    args.method,
                ],
                capture_output=True,
                text=True,
                check=False,
            )
        wall = time.perf_counter() - t0
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
        if proc.returncode not in (0, 4):
            print(proc.stderr, file=sys.stderr)
            return proc.returncode
        summary = json.loads((out_dir / "summary.json").read_text())
    warnings.simplefilter("ignore", EstimationWarning)
    with progress("in-process solves", quiet=args.quiet):
        run_batch(shot, method=args.method)  # warm-up: loads the compiled kernels
        best: tuple[float, float, float] | None = None
        for _ in range(max(args.repeat, 1)):
            clock = PhaseClock()
            sol = run_batch(shot, method=args.method, progress=clock).solution
            t_fits = clock.phase_start("Gauss-Newton") - clock.phase_start("per-instant fits")
            if best is None or sol.timing_s < best[0]:
                best = (sol.timing_s, t_fits, sol.timing_s - t_fits)
    assert best is not None
    print(f"{args.duration:g} s {args.layout} shot at 11.5 kHz, method {args.method}")
    rows = [
        ("instants", f"{summary['instants']}"),
        ("iterations", f"{summary['iterations']}"),
        ("converged", f"{summary['converged']} ({summary['convergence_criterion']})"),
        ("chi2 / dof", f"{summary['chi2_per_dof']:.4f}"),
        ("solve time (s)", f"{summary['solve_time_s']:.2f}"),
        ("read shot (s)", f"{summary['read_time_s']:.2f}"),
        ("whole command incl. imports (s)", f"{wall:.2f}"),
        ("peak resident memory of the command (MB)", f"{peak_mb:.0f}"),
        (f"in-process solve, best of {max(args.repeat, 1)} (s)", f"{best[0]:.2f}"),
        ("  per-instant fits (s)", f"{best[1]:.2f}"),
        ("  Gauss-Newton and covariances (s)", f"{best[2]:.2f}"),
        ("  per Gauss-Newton iteration (ms)", f"{1e3 * best[2] / max(sol.iterations, 1):.0f}"),
    ]
    for name, value in rows:
        print(f"{name:<44}{value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
