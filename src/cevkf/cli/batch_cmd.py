"""``cevkf batch``: the thesis's batch estimators on a shot."""

from __future__ import annotations

import argparse
from typing import Any

from cevkf.cli._args import (
    add_estimation_inputs,
    add_model_error,
    add_output,
    add_quiet,
    estimation_inputs,
    outlier_sigma,
    positive_float,
    positive_int,
)
from cevkf.cli._args import subparser as _subparser

RESULT_MARKER = "summary.json"


def register(sub: Any) -> None:
    """Add the ``batch`` sub-command."""
    p = _subparser(
        sub,
        "batch",
        help="batch estimation of Mach, alpha, beta and tap scale/bias (thesis chapter 6)",
        description="Per-instant least squares for (M, alpha, beta), global scale factor and "
        "bias per tap by back-substitution, or minimum variance with a priori. Writes "
        "estimates.csv, taps.csv, residuals.csv, model.csv and summary.json to OUT, as a "
        "whole: OUT "
        "is replaced only by a complete, converged result set (docs/batch.md, docs/cli.md).",
    )
    p.add_argument("shot", help="shot directory (read only: nothing is written into it)")
    add_output(
        p,
        what="output directory",
        help_extra="; a directory is replaced only if it holds a previous summary.json",
    )
    p.add_argument(
        "--method",
        choices=["ls", "minvar"],
        default="minvar",
        help="ls: weighted least squares, no a priori (eq. 6.9); minvar: minimum variance "
        "with a priori (eqs. 6.10-6.16)",
    )
    p.add_argument(
        "--no-scale-bias",
        action="store_true",
        help="keep every tap's scale and bias at its calibration prior (per-instant fits; "
        "the prior's uncertainty is carried into the sigmas)",
    )
    add_estimation_inputs(p)
    p.add_argument(
        "--max-iter", type=positive_int, default=50, metavar="N", help="Gauss-Newton iterations"
    )
    p.add_argument(
        "--tol",
        type=positive_float,
        default=1e-4,
        metavar="T",
        help="convergence: every step below T times its sigma",
    )
    p.add_argument(
        "--outlier-sigma",
        type=outlier_sigma,
        default=6.0,
        metavar="K",
        help="reject residuals beyond K robust sigmas; 0 keeps every sample",
    )
    add_model_error(p, stagnation_shift=True)
    add_quiet(p)
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    """Check the output, read, estimate, write the result set as a whole."""
    import sys
    import time
    from pathlib import Path

    import numpy as np

    from cevkf.errors import EXIT_NOT_CONVERGED
    from cevkf.estimators.batch import BatchOptions
    from cevkf.outputs import check_output, output_directory
    from cevkf.pipeline.batch_job import run_batch, write_outputs
    from cevkf.pipeline.model_error import ModelErrorOptions
    from cevkf.progress import progress
    from cevkf.shot.io import read_shot

    inputs = estimation_inputs(args)
    out_rules = {
        "force": args.force,
        "inputs": inputs,
        "marker": RESULT_MARKER,
        "what": "batch result set",
    }
    check_output(args.output, **out_rules)  # before any work
    t0 = time.perf_counter()
    shot = read_shot(args.shot)
    t_read = time.perf_counter() - t0
    opt = BatchOptions(max_iter=args.max_iter, tol=args.tol, outlier_sigma=args.outlier_sigma)
    with progress(f"batch {args.method}", total=args.max_iter, quiet=args.quiet) as task:
        result = run_batch(
            shot,
            method=args.method,
            scale_bias=not args.no_scale_bias,
            prior_path=args.prior,
            database=args.database,
            options=opt,
            progress=task,
            model_error=ModelErrorOptions(
                calibrate=args.model_cal,
                consider=args.consider,
                stagnation_shift=args.stagnation_shift,
            ),
        )
    notes = result.notes
    for note in notes:
        print(f"cevkf batch: warning: {note}", file=sys.stderr)
    sol = result.solution
    line = (
        f"{args.method}: {int(sol.valid.sum())}/{result.data.n_instants} instants, "
        f"{sol.iterations} iterations, converged={sol.converged} ({sol.criterion}), "
        f"chi2/dof={sol.chi2 / max(sol.dof, 1):.3f}, {sol.timing_s:.2f} s"
    )
    if not sol.converged:
        print(line, file=sys.stderr)
        print(
            f"cevkf batch: error: the estimator did not converge ({sol.criterion}); nothing "
            f"was written and {args.output} is as it was (more --max-iter, a prior file, or "
            "--method minvar may help)",
            file=sys.stderr,
        )
        return EXIT_NOT_CONVERGED
    with output_directory(args.output, **out_rules) as out:
        write_outputs(
            result,
            shot,
            out.path,
            {
                "shot_dir": str(Path(args.shot)),
                "read_time_s": t_read,
                "total_time_s": time.perf_counter() - t0,
                "prior_file": args.prior,
            },
            warnings=notes,
        )
    sig = sol.x_sigma[sol.valid]
    print(line)
    mc = result.model_calibration
    if mc is not None and mc.names:
        test = "" if not mc.dof else f", correction chi2 {mc.chi2:.1f} for {mc.dof} dof"
        print(f"pressure model: {mc.outcome}{test} (model.csv)")
    if sig.size:
        med = np.median(sig, axis=0)
        print(
            f"median sigma: Mach {med[0]:.4f}, alpha {np.degrees(med[1]):.3f} deg, beta "
            f"{np.degrees(med[2]):.3f} deg; outputs in {args.output}"
        )
    return 0
