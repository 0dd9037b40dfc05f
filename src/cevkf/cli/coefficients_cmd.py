"""``cevkf coefficients``: aerodynamic coefficients and their derivatives (thesis §3.2, §7.4)."""

from __future__ import annotations

import argparse
from typing import Any

from cevkf.cli._args import (
    add_output,
    add_preprocessing,
    add_quiet,
    nonnegative_float,
    nonnegative_int,
    positive_int,
    preprocessing_options,
)
from cevkf.cli._args import subparser as _subparser

RESULT_MARKER = "summary.json"


def mach_edges(text: str) -> tuple[float, ...]:
    """``0.9,1.1,1.5`` (increasing, positive) or ``none`` (one band)."""
    import math

    if text.strip().lower() == "none":
        return ()
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected Mach edges like 0.9,1.1,1.5, got {text!r}"
        ) from None
    if not all(math.isfinite(v) and v > 0 for v in vals) or list(vals) != sorted(set(vals)):
        raise argparse.ArgumentTypeError(f"expected increasing positive Mach edges, got {text!r}")
    return vals


def register(sub: Any) -> None:
    """Add the ``coefficients`` sub-command."""
    p = _subparser(
        sub,
        "coefficients",
        help="CN, CA, CL, CD, Cl, Cm, Cn per instant and CN_alpha, Cm_alpha, CA0 per Mach band",
        description="Coefficients from the accelerometers, the gyros (and their derivatives), "
        "the inertia and the dynamic pressure, with the flight from the IMU/radar path or from "
        "a pressure-based estimate; static derivatives by least squares per Mach band with "
        "sigmas. Writes coefficients.csv, derivatives.csv and summary.json to OUT, as a whole "
        "(docs/recorded.md, docs/cli.md).",
    )
    p.add_argument("shot", help="shot directory (read only: nothing is written into it)")
    add_output(
        p,
        what="output directory",
        help_extra="; a directory is replaced only if it holds a previous summary.json",
    )
    p.add_argument(
        "--flight",
        default="imu",
        metavar="imu|FILE",
        help="the flight (Mach, alpha, beta): 'imu' runs the IMU/radar path (cevkf angles); a "
        "FILE is the estimates.csv of cevkf batch or cevkf smooth (the pressure path)",
    )
    p.add_argument(
        "--dynamic-pressure",
        choices=["radar", "mach"],
        default="radar",
        help="rho V^2 / 2 from the radar speed, or gamma p_inf M^2 / 2 from the flight's Mach",
    )
    p.add_argument(
        "--mach-bands",
        type=mach_edges,
        default=(0.9, 1.1, 1.5, 2.0),
        metavar="EDGES",
        help="Mach edges between the bands of the regressions, or 'none' for one band",
    )
    p.add_argument(
        "--psi0",
        choices=["torque", "force"],
        default="torque",
        help="the IMU/radar path's psi0 criterion (with --flight imu)",
    )
    p.add_argument(
        "--draws",
        type=positive_int,
        default=20,
        metavar="N",
        help="draws of the flight's uncertainty carried into the derivatives' sigmas",
    )
    p.add_argument("--seed", type=nonnegative_int, default=0, metavar="N", help="seed of the draws")
    p.add_argument(
        "--angles-running-mean-ms",
        type=nonnegative_float,
        default=5.0,
        metavar="MS",
        help="running-mean window of the IMU/radar path's angles (with --flight imu; shorter "
        "than cevkf angles' 10 ms, which shrinks alpha_t's coning by ~3 %% and biases "
        "CN_alpha up as much); --running-mean-ms is the window of the forces and moments",
    )
    add_preprocessing(p, running_mean_ms=2.0)
    add_quiet(p)
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    """Check the output, read, compute, write the result set as a whole."""
    import dataclasses
    import sys
    import time

    from cevkf.cli._args import shot_location
    from cevkf.outputs import check_output, output_directory
    from cevkf.pipeline.recorded.coefficients import (
        aero_coefficients,
        flight_from_angles,
        read_flight,
    )
    from cevkf.pipeline.recorded.coefficients_job import write_coefficients_outputs
    from cevkf.pipeline.recorded.imu_angles import AnglesOptions, imu_radar_angles
    from cevkf.progress import progress
    from cevkf.shot.io import read_shot

    flight_file = None if args.flight == "imu" else args.flight
    out_rules = {
        "force": args.force,
        "inputs": [args.shot, flight_file],
        "marker": RESULT_MARKER,
        "what": "coefficients result set",
    }
    check_output(args.output, **out_rules)  # before any work
    t0 = time.perf_counter()
    shot = read_shot(args.shot)
    pre_opt = preprocessing_options(args)
    notes: list[str] = []
    with progress("coefficients", total=None, quiet=args.quiet) as task:
        if flight_file is None:
            angles_pre = dataclasses.replace(
                pre_opt, running_mean_s=args.angles_running_mean_ms * 1e-3
            )
            res = imu_radar_angles(
                shot, AnglesOptions(psi0=args.psi0, seed=args.seed), angles_pre, progress=task
            )
            notes += res.notes
            flight = flight_from_angles(res)
        else:
            flight = read_flight(flight_file)
        coef = aero_coefficients(
            shot,
            flight,
            dynamic_pressure=args.dynamic_pressure,
            mach_edges=args.mach_bands,
            preprocess=pre_opt,
            draws=args.draws,
            seed=args.seed,
        )
    coef.notes[:0] = notes
    for note in coef.notes:
        print(f"cevkf coefficients: warning: {note}", file=sys.stderr)
    with output_directory(args.output, **out_rules) as out:
        write_coefficients_outputs(
            coef,
            shot,
            out.path,
            {**shot_location(args.shot), "total_time_s": time.perf_counter() - t0},
        )
    d = coef.derivatives
    print(f"flight: {flight.source}; dynamic pressure: {args.dynamic_pressure}")
    print(f"{'Mach band':>12} {'CN_alpha /rad':>17} {'Cm_alpha /rad':>17} {'CA0':>15}")
    for _, row in d.iterrows():
        print(
            f"{row['band']:>12} {row['cn_alpha_per_rad']:8.4f} +- "
            f"{row['cn_alpha_per_rad_sigma']:.4f}"
            f" {row['cm_alpha_per_rad']:8.4f} +- {row['cm_alpha_per_rad_sigma']:.4f}"
            f" {row['ca0']:7.4f} +- {row['ca0_sigma']:.4f}"
        )
    print(f"outputs in {args.output}")
    return 0
