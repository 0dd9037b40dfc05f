"""``cevkf layout-study``: Cramer-Rao bounds of tap layouts along a flight envelope."""

from __future__ import annotations

import argparse
from typing import Any

from cevkf.cli._args import add_quiet
from cevkf.cli._args import subparser as _subparser

MAX_SWEEP_CONE_DEG = 24.0
MAX_SWEEP_POINTS = 200


def cone_sweep(spec: str) -> tuple[float, float, float]:
    """``START:STOP:STEP`` in degrees, ``0 <= START <= STOP <= 24``, ``STEP > 0``."""
    import math

    parts = spec.split(":")
    try:
        start, stop, step = (float(v) for v in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected START:STOP:STEP (three numbers, deg), got {spec!r}"
        ) from None
    if not all(math.isfinite(v) for v in (start, stop, step)):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {spec!r}")
    if step <= 0 or stop < start or start < 0 or stop > MAX_SWEEP_CONE_DEG:
        raise argparse.ArgumentTypeError(
            f"need 0 <= START <= STOP <= {MAX_SWEEP_CONE_DEG:g} and STEP > 0, got {spec!r}"
        )
    if (stop - start) / step + 1 > MAX_SWEEP_POINTS:
        raise argparse.ArgumentTypeError(
            f"{spec!r} asks for more than {MAX_SWEEP_POINTS} cone angles; use a larger STEP"
        )
    return start, stop, step


cone_sweep.__name__ = "START:STOP:STEP"


def register(sub: Any) -> None:
    """Add the ``layout-study`` sub-command."""
    p = _subparser(
        sub,
        "layout-study",
        help="compare tap layouts by the Cramer-Rao bound of Mach, alpha and beta",
        description="Bounds of (M, alpha, beta) along a flight envelope for each layout, with "
        "the calibration known and estimated jointly from the record; and a sweep of one "
        "ring's cone angle (thesis s.5.4). Every argument is checked before anything is "
        "computed or printed.",
    )
    p.add_argument(
        "--layout",
        action="append",
        metavar="L",
        help="5tap, 9tap or a layout CSV file; repeatable (default: 5tap and 9tap)",
    )
    p.add_argument(
        "--envelope",
        metavar="SHOT",
        help="a simulated shot whose truth is the envelope (default: the default simulated flight)",
    )
    p.add_argument(
        "--sweep-cone-deg",
        type=cone_sweep,
        default="8:24:2",
        metavar="START:STOP:STEP",
        help="cone angles of the swept ring (deg)",
    )
    p.add_argument("--sweep-layout", default="9tap", help="layout whose ring is swept")
    p.add_argument(
        "--sweep-ring",
        type=int,
        default=2,
        choices=[1, 2],
        help="ring to sweep: 1 inner, 2 outer (by cone angle)",
    )
    p.add_argument(
        "--figure",
        metavar="FILE",
        help="PNG of the sweep (default: none); refused if it exists unless --force",
    )
    p.add_argument("--force", action="store_true", help="replace an existing --figure file")
    add_quiet(p)
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    """Check every argument, then compute and print the tables."""
    from cevkf.errors import InputError
    from cevkf.layouts import load_layout
    from cevkf.outputs import check_output, output_file

    # --- every argument, before any output ------------------------------------------------
    if args.figure:
        check_output(args.figure, directory=False, force=args.force, inputs=[args.envelope])
    layouts = [load_layout(s) for s in (args.layout or ["5tap", "9tap"])]
    base = load_layout(args.sweep_layout)

    import numpy as np
    import pandas as pd

    from cevkf.pipeline.evaluation.layout_study import (
        default_envelope,
        envelope_from_shot,
        ring_layout,
        study,
    )
    from cevkf.progress import progress

    start, stop, step = args.sweep_cone_deg
    cones = np.arange(start, stop + 1e-9, step)
    swept = [ring_layout(base, c, args.sweep_ring, f"ring{args.sweep_ring}@{c:g}") for c in cones]
    if args.envelope:
        from cevkf.shot.io import read_shot

        shot = read_shot(args.envelope)
        if shot.truth is None:
            raise InputError("the shot has no truth.csv to use as an envelope", path=args.envelope)
        env = envelope_from_shot(shot)
    else:
        with progress("simulating the default envelope", quiet=args.quiet):
            env = default_envelope()
    # --- work and output ------------------------------------------------------------------
    cols = [
        "layout",
        "taps",
        "mach_sigma_known_median",
        "alpha_sigma_deg_known_median",
        "beta_sigma_deg_known_median",
        "mach_sigma_joint_median",
        "alpha_sigma_deg_joint_median",
        "beta_sigma_deg_joint_median",
        "alpha_sigma_deg_joint_max",
    ]
    with progress("layout bounds", total=len(layouts) + len(swept), quiet=args.quiet) as task:
        table = study(layouts, env, progress=task)
        sweep = study(swept, env, progress=task)
    sweep.insert(1, "cone_deg", cones)
    print(
        f"envelope: {env.source}, Mach {env.mach.max():.2f}-{env.mach.min():.2f}, "
        f"{env.record_instants} record instants"
    )
    opts = (
        "display.width",
        200,
        "display.max_columns",
        20,
        "display.float_format",
        "{:.4g}".format,
    )
    with pd.option_context(*opts):
        print(table[cols].to_string(index=False))
    print(f"\nsweep of ring {args.sweep_ring} of {base.name} (other taps fixed):")
    with pd.option_context(*opts):
        print(sweep[["cone_deg", *cols[2:]]].to_string(index=False))
    if args.figure:
        from pathlib import Path

        from cevkf.plots import plot_sweep

        with output_file(args.figure, force=args.force, inputs=[args.envelope]) as out:
            plot_sweep(sweep, out.path, fmt=Path(args.figure).suffix.lstrip(".") or "png")
        print(f"figure: {args.figure}")
    return 0
