"""``cevkf angles``: flight angles from the magnetometers, gyros and radar (thesis §3.1)."""

from __future__ import annotations

import argparse
from typing import Any

from cevkf.cli._args import (
    add_output,
    add_preprocessing,
    add_quiet,
    nonnegative_int,
    positive_int,
    preprocessing_options,
)
from cevkf.cli._args import subparser as _subparser

RESULT_MARKER = "summary.json"


def register(sub: Any) -> None:
    """Add the ``angles`` sub-command."""
    p = _subparser(
        sub,
        "angles",
        help="alpha, beta and alpha_t from the IMU and radar, independent of the pressures",
        description="The thesis's IMU/radar path: theta and phi from the magnetometers, psi "
        "integrated from the gyros from a psi0 that brings alpha_t into phase with the "
        "aerodynamic moment, the radar velocity rotated into body axes. Writes angles.csv "
        "(with Monte Carlo sigmas) and summary.json (psi0, preprocessing record) to OUT, as "
        "a whole (docs/recorded.md, docs/cli.md).",
    )
    p.add_argument("shot", help="shot directory (read only: nothing is written into it)")
    add_output(
        p,
        what="output directory",
        help_extra="; a directory is replaced only if it holds a previous summary.json",
    )
    p.add_argument(
        "--psi0",
        choices=["torque", "force"],
        default="torque",
        help="what alpha_t is brought into phase with: the transverse aerodynamic moment "
        "from the gyros (the thesis) or the lateral specific force",
    )
    p.add_argument(
        "--draws",
        type=positive_int,
        default=100,
        metavar="N",
        help="Monte Carlo draws for the sigmas",
    )
    p.add_argument("--seed", type=nonnegative_int, default=0, metavar="N", help="seed of the draws")
    add_preprocessing(p, running_mean_ms=10.0)
    add_quiet(p)
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    """Check the output, read, preprocess, estimate, write the result set as a whole."""
    import sys
    import time

    import numpy as np

    from cevkf.cli._args import shot_location
    from cevkf.outputs import check_output, output_directory
    from cevkf.pipeline.recorded.angles_job import write_angles_outputs
    from cevkf.pipeline.recorded.imu_angles import AnglesOptions, imu_radar_angles
    from cevkf.progress import progress
    from cevkf.shot.io import read_shot

    out_rules = {
        "force": args.force,
        "inputs": [args.shot],
        "marker": RESULT_MARKER,
        "what": "angles result set",
    }
    check_output(args.output, **out_rules)  # before any work
    t0 = time.perf_counter()
    shot = read_shot(args.shot)
    with progress("angles (IMU/radar)", total=None, quiet=args.quiet) as task:
        res = imu_radar_angles(
            shot,
            AnglesOptions(psi0=args.psi0, draws=args.draws, seed=args.seed),
            preprocessing_options(args),
            progress=task,
        )
    for note in res.notes:
        print(f"cevkf angles: warning: {note}", file=sys.stderr)
    with output_directory(args.output, **out_rules) as out:
        write_angles_outputs(
            res,
            shot,
            out.path,
            {**shot_location(args.shot), "total_time_s": time.perf_counter() - t0},
        )
    med = np.degrees(np.median(res.sigma[:, 1:3], axis=0))
    print(
        f"psi0 {np.degrees(res.psi0_rad):.2f} +- {np.degrees(res.psi0_sigma_rad):.2f} deg "
        f"({args.psi0}); {res.t_s.shape[0]} instants; median sigma alpha {med[0]:.3f} deg, "
        f"beta {med[1]:.3f} deg; outputs in {args.output}"
    )
    return 0
