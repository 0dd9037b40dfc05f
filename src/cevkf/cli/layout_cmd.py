"""``cevkf layout-study``: Cramer-Rao bounds of tap layouts along a flight envelope."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
import pandas as pd

from cevkf.errors import InputError
from cevkf.layouts import load_layout
from cevkf.pipeline.layout_study import (
    default_envelope,
    envelope_from_shot,
    ring_layout,
    study,
)
from cevkf.shot.io import read_shot


def register(sub: Any) -> None:
    """Add the ``layout-study`` sub-command."""
    p = sub.add_parser(
        "layout-study",
        help="compare tap layouts by the Cramer-Rao bound of Mach, alpha and beta",
        description="Bounds of (M, alpha, beta) along a flight envelope for each layout, with "
        "the calibration known and estimated jointly from the record; and a sweep of one "
        "ring's cone angle (thesis s.5.4).",
    )
    p.add_argument(
        "--layout",
        action="append",
        help="5tap, 9tap or a file (repeatable); default: 5tap and 9tap",
    )
    p.add_argument(
        "--envelope",
        help="a simulated shot whose truth is the envelope (default: the default simulated flight)",
    )
    p.add_argument(
        "--sweep-cone-deg",
        default="8:24:2",
        help="START:STOP:STEP of the swept ring's cone angle (deg)",
    )
    p.add_argument("--sweep-layout", default="9tap", help="layout whose ring is swept")
    p.add_argument(
        "--sweep-ring",
        type=int,
        default=2,
        choices=[1, 2],
        help="ring to sweep: 1 inner, 2 outer (by cone angle)",
    )
    p.add_argument("--figure", help="PNG of the sweep")
    p.set_defaults(func=run)


def _sweep(spec: str) -> np.ndarray:
    try:
        start, stop, step = (float(v) for v in spec.split(":"))
    except ValueError:
        raise InputError(
            f"argument --sweep-cone-deg: expected START:STOP:STEP, got {spec!r}"
        ) from None
    if step <= 0 or stop < start or start < 0 or stop > 24.0:
        raise InputError("argument --sweep-cone-deg: need 0 <= START <= STOP <= 24 and STEP > 0")
    return np.arange(start, stop + 1e-9, step)


def run(args: argparse.Namespace) -> int:
    """Compute and print the tables."""
    env = envelope_from_shot(read_shot(args.envelope)) if args.envelope else default_envelope()
    layouts = [load_layout(s) for s in (args.layout or ["5tap", "9tap"])]
    print(
        f"envelope: {env.source}, Mach {env.mach.max():.2f}-{env.mach.min():.2f}, "
        f"{env.record_instants} record instants"
    )
    fmt = {"float_format": "{:.4g}".format}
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
    table = study(layouts, env)
    with pd.option_context(
        "display.width", 200, "display.max_columns", 20, "display.float_format", fmt["float_format"]
    ):
        print(table[cols].to_string(index=False))
    base = load_layout(args.sweep_layout)
    cones = _sweep(args.sweep_cone_deg)
    swept = [ring_layout(base, c, args.sweep_ring, f"ring{args.sweep_ring}@{c:g}") for c in cones]
    sweep = study(swept, env)
    sweep.insert(1, "cone_deg", cones)
    print(f"\nsweep of ring {args.sweep_ring} of {base.name} (other taps fixed):")
    with pd.option_context(
        "display.width", 200, "display.max_columns", 20, "display.float_format", fmt["float_format"]
    ):
        print(sweep[["cone_deg", *cols[2:]]].to_string(index=False))
    if args.figure:
        from cevkf.plots import plot_sweep

        plot_sweep(sweep, args.figure)
        print(f"figure: {args.figure}")
    return 0
