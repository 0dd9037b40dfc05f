"""``cevkf batch``: the thesis's batch estimators on a shot."""

from __future__ import annotations

import argparse
from typing import Any

from cevkf.cli._args import (
    add_estimation_inputs,
    add_model_error,
    add_output,
    add_quiet,
    add_report_flag,
    outlier_sigma,
    positive_float,
    positive_int,
    start_job,
    warn_notes,
)
from cevkf.cli._args import subparser as _subparser

RESULT_MARKER = "summary.json"
# The options recorded in summary.json's "settings" (what the report shows).
BATCH_SETTINGS = (
    "method",
    "no_scale_bias",
    "prior",
    "database",
    "max_iter",
    "tol",
    "outlier_sigma",
    "model_cal",
    "consider",
)
# Their defaults, shared with ``cevkf run`` (which runs batch with them).
BATCH_DEFAULTS = {"max_iter": 200, "tol": 1e-4, "outlier_sigma": 6.0, "no_scale_bias": False}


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
        "--max-iter",
        type=positive_int,
        default=BATCH_DEFAULTS["max_iter"],
        metavar="N",
        help="Gauss-Newton iterations",
    )
    p.add_argument(
        "--tol",
        type=positive_float,
        default=BATCH_DEFAULTS["tol"],
        metavar="T",
        help="convergence: every step below T times its sigma",
    )
    p.add_argument(
        "--outlier-sigma",
        type=outlier_sigma,
        default=BATCH_DEFAULTS["outlier_sigma"],
        metavar="K",
        help="reject residuals beyond K robust sigmas; 0 keeps every sample",
    )
    add_model_error(p, stagnation_shift=True)
    add_report_flag(p)
    add_quiet(p)
    p.set_defaults(func=run, parser=p)


def estimate(args: argparse.Namespace, shot: Any) -> Any:
    """Run the batch job the arguments ask for on a read shot (a ``BatchRun``)."""
    from cevkf.estimators.batch import BatchOptions
    from cevkf.pipeline.models.model_error import ModelErrorOptions
    from cevkf.pipeline.offline.batch_job import run_batch
    from cevkf.progress import progress

    opt = BatchOptions(max_iter=args.max_iter, tol=args.tol, outlier_sigma=args.outlier_sigma)
    with progress(f"batch {args.method}", total=args.max_iter, quiet=args.quiet) as task:
        return run_batch(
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
                shapes=args.model_shapes,
            ),
        )


def result_line(args: argparse.Namespace, result: Any) -> str:
    """The closing line: instants, iterations, convergence, chi-square."""
    sol = result.solution
    return (
        f"{args.method}: {int(sol.valid.sum())}/{result.data.n_instants} instants, "
        f"{sol.iterations} iterations, converged={sol.converged} ({sol.criterion}), "
        f"chi2/dof={sol.chi2 / max(sol.dof, 1):.3f}, {sol.timing_s:.2f} s"
    )


def not_converged_message(result: Any, output: str, args: argparse.Namespace | None = None) -> str:
    """What to say when the batch solve did not converge (nothing is written), with the
    changes that address the way it failed."""
    sol = result.solution
    advice = []
    if sol.criterion == "max_iter":
        now = f" (now {args.max_iter})" if args is not None else ""
        advice.append(f"more iterations, --max-iter{now}")
    else:
        advice.append(
            "a prior file with the transducers' calibration sigmas (--prior), which "
            "separates scale, bias and Mach where the data alone barely do"
        )
        if result.model_calibration is not None and result.model_calibration.names:
            advice.append("--no-model-cal (the FADS epsilon is then held at the table)")
    if getattr(args, "method", "minvar") == "ls":
        advice.append("--method minvar (the a priori information)")
    return (
        f"the estimator did not converge ({sol.criterion}); nothing was written and "
        f"{output} is as it was; what may help: " + "; ".join(advice)
    )


def refuse_not_converged(args: argparse.Namespace, result: Any, prefix: str) -> int:
    """Say on standard error that the solve did not converge (``prefix`` then the message)."""
    import sys

    from cevkf.errors import EXIT_NOT_CONVERGED

    print(result_line(args, result), file=sys.stderr)
    print(f"{prefix}{not_converged_message(result, args.output, args)}", file=sys.stderr)
    return EXIT_NOT_CONVERGED


def write(
    args: argparse.Namespace, result: Any, shot: Any, path: Any, timing: dict[str, float]
) -> None:
    """Write the result set into ``path`` (a staging directory)."""
    from cevkf import __version__
    from cevkf.cli._args import settings_of, shot_location
    from cevkf.pipeline.offline.batch_job import write_outputs

    write_outputs(
        result,
        shot,
        path,
        {
            **shot_location(args.shot),
            **timing,
            "prior_file": args.prior,
            "cevkf_version": __version__,
            "settings": settings_of(args, BATCH_SETTINGS),
        },
        warnings=result.notes,
    )


def print_result(args: argparse.Namespace, result: Any, output: str) -> None:
    """The closing summary lines on standard output."""
    import numpy as np

    sol = result.solution
    sig = sol.x_sigma[sol.valid]
    print(result_line(args, result))
    mc = result.model_calibration
    if mc is not None and mc.names:
        print(f"pressure model: {mc.headline()} (model.csv)")
    if sig.size:
        med = np.median(sig, axis=0)
        print(
            f"median sigma: Mach {med[0]:.4f}, alpha {np.degrees(med[1]):.3f} deg, beta "
            f"{np.degrees(med[2]):.3f} deg; outputs in {output}"
        )


def run(args: argparse.Namespace) -> int:
    """Check the output, read, estimate, write the result set as a whole."""
    from cevkf.outputs import output_directory

    job = start_job(args, RESULT_MARKER, "batch result set")
    shot = job.shot
    result = estimate(args, shot)
    warn_notes("cevkf batch", result.notes)
    if not result.solution.converged:
        return refuse_not_converged(args, result, "cevkf batch: error: ")
    with output_directory(args.output, **job.out_rules) as out:
        timing = job.timing()
        write(args, result, shot, out.path, timing)
        if args.report:
            from cevkf.cli.report_cmd import write_report

            write_report(out.path, out.path / "report.html", shot=shot, shown_as=args.output)
    print_result(args, result, args.output)
    if args.report:
        print(f"report: {args.output}/report.html")
    return 0
