"""``cevkf batch``: the thesis's batch estimators on a shot."""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from cevkf.errors import EXIT_NOT_CONVERGED, InputError
from cevkf.estimators.batch import BatchOptions, EstimationWarning
from cevkf.pipeline.batch_job import run_batch, write_outputs
from cevkf.shot.io import read_shot


def register(sub: Any) -> None:
    """Add the ``batch`` sub-command."""
    p = sub.add_parser(
        "batch",
        help="batch estimation of Mach, alpha, beta and tap scale/bias (thesis chapter 6)",
        description="Per-instant least squares for (M, alpha, beta), global scale factor and "
        "bias per tap by back-substitution, or minimum variance with a priori. Writes "
        "estimates.csv, taps.csv, residuals.csv and summary.json to OUT.",
    )
    p.add_argument("shot", help="shot directory")
    p.add_argument("-o", "--output", required=True, help="output directory")
    p.add_argument(
        "--method",
        choices=["ls", "minvar"],
        default="minvar",
        help="ls: weighted least squares, no a priori (eq. 6.9); minvar (default): "
        "minimum variance with a priori (eqs. 6.10-6.16)",
    )
    p.add_argument(
        "--no-scale-bias",
        action="store_true",
        help="keep every tap's scale and bias at its calibration (per-instant only)",
    )
    p.add_argument("--prior", help="prior file (JSON), see docs/batch.md")
    p.add_argument("--database", default="default", help="aero database CSV")
    p.add_argument("--max-iter", type=int, default=50)
    p.add_argument(
        "--tol", type=float, default=1e-4, help="convergence: every step below TOL times its sigma"
    )
    p.add_argument(
        "--outlier-sigma",
        type=float,
        default=6.0,
        help="reject residuals beyond this many sigma (0: keep all)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Read, estimate, write."""
    t0 = time.perf_counter()
    shot = read_shot(args.shot)
    t_read = time.perf_counter() - t0
    if args.max_iter < 1 or not args.tol > 0:
        raise InputError("argument --max-iter must be >= 1 and --tol > 0")
    opt = BatchOptions(max_iter=args.max_iter, tol=args.tol, outlier_sigma=args.outlier_sigma)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", EstimationWarning)
        try:
            result = run_batch(
                shot,
                method=args.method,
                scale_bias=not args.no_scale_bias,
                prior_path=args.prior,
                database=args.database,
                options=opt,
            )
        except np.linalg.LinAlgError as exc:
            print(f"cevkf batch: error: {exc}", file=sys.stderr)
            return EXIT_NOT_CONVERGED
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    summary = write_outputs(
        result,
        shot,
        args.output,
        {
            "shot_dir": str(Path(args.shot)),
            "read_time_s": t_read,
            "total_time_s": time.perf_counter() - t0,
            "prior_file": args.prior,
        },
    )
    sol = result.solution
    sig = sol.x_sigma
    print(
        f"{args.method}: {summary['instants_estimated']}/{summary['instants']} instants, "
        f"{sol.iterations} iterations, converged={sol.converged}, "
        f"chi2/dof={summary['chi2_per_dof']:.3f}, {sol.timing_s:.2f} s"
    )
    print(
        f"median sigma: Mach {np.nanmedian(sig[:, 0]):.4f}, alpha "
        f"{np.degrees(np.nanmedian(sig[:, 1])):.3f} deg, beta "
        f"{np.degrees(np.nanmedian(sig[:, 2])):.3f} deg; outputs in {args.output}"
    )
    return 0 if sol.converged else EXIT_NOT_CONVERGED
