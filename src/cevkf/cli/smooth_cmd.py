"""``cevkf smooth``: the streaming estimators (EKF/UKF and RTS smoother) on a recorded shot."""

from __future__ import annotations

import argparse
from typing import Any

from cevkf.cli._args import (
    add_estimation_inputs,
    add_model_error,
    add_output,
    add_process_model,
    add_quiet,
    estimation_inputs,
    nonnegative_float,
    positive_int,
)
from cevkf.cli._args import subparser as _subparser

RESULT_MARKER = "summary.json"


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
    p.add_argument(
        "--filter",
        choices=["ekf", "ukf"],
        default="ekf",
        help="extended or unscented Kalman filter (and its RTS smoother)",
    )
    add_process_model(p)
    p.add_argument(
        "--engine",
        choices=["compiled", "filterpy"],
        default="compiled",
        help="the compiled engine, or filterpy's filters on the same model (a slow reference)",
    )
    add_estimation_inputs(p)
    p.add_argument(
        "--iterations",
        type=positive_int,
        metavar="N",
        help="most linearisations of the iterated EKF smoother (default: 6 IMU-aided, 5 "
        "pressure-only; the UKF smoother is not iterated)",
    )
    p.add_argument(
        "--gate",
        type=nonnegative_float,
        default=25.0,
        metavar="NIS",
        help="reject a sample whose post-fit innovation squared exceeds NIS sigmas^2; 0 keeps "
        "every sample",
    )
    add_model_error(p, stagnation_shift=True)
    add_quiet(p)
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    """Check the output, read, filter and smooth, write the result set as a whole."""
    import sys
    import time
    from pathlib import Path

    import numpy as np

    from cevkf.outputs import check_output, output_directory
    from cevkf.pipeline.model_error import ModelErrorOptions
    from cevkf.pipeline.smooth_job import run_smooth, write_smooth_outputs
    from cevkf.progress import progress
    from cevkf.shot.io import read_shot

    inputs = estimation_inputs(args)
    out_rules = {
        "force": args.force,
        "inputs": inputs,
        "marker": RESULT_MARKER,
        "what": "smoother result set",
    }
    check_output(args.output, **out_rules)  # before any work
    t0 = time.perf_counter()
    shot = read_shot(args.shot)
    t_read = time.perf_counter() - t0
    with progress(f"smooth ({args.filter})", total=None, quiet=args.quiet):
        result = run_smooth(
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
            ),
        )
    for note in result.notes:
        print(f"cevkf smooth: warning: {note}", file=sys.stderr)
    with output_directory(args.output, **out_rules) as out:
        summary = write_smooth_outputs(
            result,
            shot,
            out.path,
            {
                "shot_dir": str(Path(args.shot)),
                "prior_file": args.prior,
                "read_time_s": t_read,
                "total_time_s": time.perf_counter() - t0,
            },
        )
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
        test = "" if not mc.dof else f", correction chi2 {mc.chi2:.1f} for {mc.dof} dof"
        print(f"pressure model: {mc.outcome}{test} (model.csv)")
    print(
        f"median smoothed sigma: Mach {med[0]:.4f}, alpha {np.degrees(med[1]):.3f} deg, beta "
        f"{np.degrees(med[2]):.3f} deg; outputs in {args.output}"
    )
    return 0
