"""``cevkf smooth``: the streaming estimators (EKF/UKF and RTS smoother) on a recorded shot."""

from __future__ import annotations

import argparse
from typing import Any

from cevkf.cli._args import (
    add_estimation_inputs,
    add_filter,
    add_model_error,
    add_output,
    add_process_model,
    add_quiet,
    add_report_flag,
    nonnegative_float,
    positive_int,
    start_job,
    warn_notes,
)
from cevkf.cli._args import subparser as _subparser

RESULT_MARKER = "summary.json"
# The options recorded in summary.json's "settings" (what the report shows).
SMOOTH_SETTINGS = (
    "filter",
    "imu",
    "engine",
    "prior",
    "database",
    "iterations",
    "gate",
    "model_cal",
    "consider",
    "stagnation_shift",
)
# The filterpy release the reference engine is tested with (constraints/test.txt).
FILTERPY_VERSION = "2.0.0"
# Defaults of the options ``cevkf run`` does not offer (it smooths with these).
SMOOTH_DEFAULTS: dict[str, object] = {
    "engine": "compiled",
    "iterations": None,
    "gate": 25.0,
}


def register(sub: Any) -> None:
    """Add the ``smooth`` sub-command."""
    p = _subparser(
        sub,
        "smooth",
        help="EKF/UKF with every tap's scale and bias as states, and its RTS smoother",
        description="Sequential estimation sample by sample: Mach, alpha, beta (and their "
        "rates, or the IMU-aided kinematics with gyro and accelerometer errors) and every "
        "tap's scale and bias in one state, then a Rauch-Tung-Striebel smoother over the "
        "whole shot. Writes estimates.csv (smoothed, the columns of cevkf batch), "
        "filtered.csv (causal), taps.csv, imu.csv (IMU errors, IMU-aided only), "
        "model.csv (pressure-model parameters) and summary.json to OUT, as a whole "
        "(docs/streaming.md, docs/cli.md).",
    )
    p.add_argument("shot", help="shot directory (read only: nothing is written into it)")
    add_output(
        p,
        what="output directory",
        help_extra="; a directory is replaced only if it holds a previous summary.json",
    )
    add_filter(p, help_text="extended or unscented Kalman filter (and its RTS smoother)")
    add_process_model(p)
    p.add_argument(
        "--engine",
        choices=["compiled", "filterpy"],
        default=SMOOTH_DEFAULTS["engine"],
        help="the compiled engine, or filterpy's filters on the same model (a slow reference: "
        "one filter and smoother pass, --iterations 1; needs filterpy, pip install "
        f"filterpy=={FILTERPY_VERSION})",
    )
    add_estimation_inputs(p)
    p.add_argument(
        "--iterations",
        type=positive_int,
        metavar="N",
        help="most linearisations of the iterated EKF smoother (default: 6 IMU-aided, 5 "
        "pressure-only; the UKF smoother is not iterated; 1 with --engine filterpy)",
    )
    p.add_argument(
        "--gate",
        type=nonnegative_float,
        default=SMOOTH_DEFAULTS["gate"],
        metavar="NIS",
        help="reject a sample whose post-fit innovation squared exceeds NIS sigmas^2; 0 keeps "
        "every sample",
    )
    add_model_error(p, stagnation_shift=True)
    add_report_flag(p)
    add_quiet(p)
    p.set_defaults(func=run, parser=p)


def estimate(args: argparse.Namespace, shot: Any) -> Any:
    """Run the smoothing job the arguments ask for on a read shot (a ``SmoothRun``)."""
    from cevkf.pipeline.models.model_error import ModelErrorOptions
    from cevkf.pipeline.offline.smooth_job import run_smooth
    from cevkf.progress import progress

    with progress(f"smooth ({args.filter})", total=None, quiet=args.quiet):
        return run_smooth(
            shot,
            method=args.filter,
            imu=args.imu,
            engine=args.engine,
            prior_path=args.prior,
            database=args.database,
            iterations=args.iterations,
            gate_nis=args.gate,
            model_error=ModelErrorOptions(
                calibrate=args.model_cal,
                consider=args.consider,
                stagnation_shift=args.stagnation_shift,
                shapes=args.model_shapes,
            ),
        )


def write(
    args: argparse.Namespace, result: Any, shot: Any, path: Any, timing: dict[str, float]
) -> dict[str, Any]:
    """Write the result set into ``path`` (a staging directory); returns the summary."""
    from cevkf import __version__
    from cevkf.cli._args import settings_of, shot_location
    from cevkf.pipeline.offline.smooth_job import write_smooth_outputs

    summary: dict[str, Any] = write_smooth_outputs(
        result,
        shot,
        path,
        {
            **shot_location(args.shot),
            "prior_file": args.prior,
            **timing,
            "cevkf_version": __version__,
            "settings": settings_of(args, SMOOTH_SETTINGS),
        },
    )
    return summary


def print_result(
    args: argparse.Namespace, result: Any, summary: dict[str, Any], output: str
) -> None:
    """The closing summary lines on standard output."""
    import numpy as np

    est = result.smoothed_flight
    med = np.median(est.sigma, axis=0)
    nis = summary["nis"]
    print(
        f"{args.filter} ({summary['process_model']}, {summary['engine']}): "
        f"{summary['epochs']} epochs, {summary['samples_used']}/{summary['samples']} samples "
        f"used, {summary['samples_rejected_by_nis_gate']} rejected, NIS/dof "
        f"{nis['nis_per_dof']:.3f}, smoother iterations {summary['smoother_iterations']}"
    )
    mc = result.model_calibration
    if mc is not None and mc.names:
        print(f"pressure model: {mc.headline()} (model.csv)")
    print(
        f"median smoothed sigma: Mach {med[0]:.4f}, alpha {np.degrees(med[1]):.3f} deg, beta "
        f"{np.degrees(med[2]):.3f} deg; outputs in {output}"
    )


def check_engine(args: argparse.Namespace) -> None:
    """``--engine filterpy``: filterpy importable, one pass (sets ``args.iterations`` to 1).

    The filterpy engine runs filterpy's filters once and the RTS smoother over them; the
    iterated smoothers re-linearise about a trajectory, which filterpy's filters do not.
    Omitted, ``--iterations`` becomes 1 (said on standard error); any other value is a
    usage error, as is a missing filterpy.
    """
    import sys

    from cevkf.errors import UsageError

    if args.engine != "filterpy":
        return
    try:
        import filterpy.kalman  # noqa: F401
    except ImportError as exc:
        raise UsageError(
            f"--engine filterpy needs filterpy, which cannot be imported ({exc}): install it "
            f"with pip install filterpy=={FILTERPY_VERSION} (it is in cevkf's test extra, "
            "pip install 'cevkf[test]'), or use --engine compiled"
        ) from None
    if args.iterations is None:
        args.iterations = 1
        print(
            "cevkf smooth: note: --engine filterpy runs one filter and smoother pass "
            "(--iterations 1): the iterated smoothers re-linearise about a trajectory, which "
            "filterpy's filters do not",
            file=sys.stderr,
        )
    elif args.iterations != 1:
        raise UsageError(
            f"--engine filterpy supports --iterations 1 only, got {args.iterations}: it runs "
            "one filter and smoother pass (the iterated smoothers re-linearise about a "
            "trajectory, which filterpy's filters do not); leave --iterations out or use "
            "--engine compiled"
        )


def run(args: argparse.Namespace) -> int:
    """Check the output, read, filter and smooth, write the result set as a whole."""
    from cevkf.outputs import output_directory

    check_engine(args)  # before any work
    job = start_job(args, RESULT_MARKER, "smoother result set")
    shot = job.shot
    result = estimate(args, shot)
    warn_notes("cevkf smooth", result.notes)
    with output_directory(args.output, **job.out_rules) as out:
        timing = job.timing()
        summary = write(args, result, shot, out.path, timing)
        if args.report:
            from cevkf.cli.report_cmd import write_report

            write_report(out.path, out.path / "report.html", shot=shot, shown_as=args.output)
    print_result(args, result, summary, args.output)
    if args.report:
        print(f"report: {args.output}/report.html")
    return 0
