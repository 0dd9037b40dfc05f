"""``cevkf pressure``: tap pressures at one flight condition, for people and scripts."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from cevkf.cli._args import DATABASE_HELP, angle_deg, finite_float, positive_float
from cevkf.cli._args import subparser as _subparser

if TYPE_CHECKING:
    import pandas as pd

# Beyond this total angle of attack the default table is extrapolated (fitted over 0-40 deg).
FIT_ALPHA_T_MAX_DEG = 40.0


def register(sub: Any) -> None:
    """Add the ``pressure`` sub-command."""
    p = _subparser(
        sub,
        "pressure",
        help="tap pressures at one Mach, angle of attack and sideslip",
        description="Print one row per tap: tap, cone_deg, clock_deg, cp, p_pa (CSV), "
        "or a JSON document with --json.",
    )
    p.add_argument(
        "--mach", type=positive_float, required=True, metavar="M", help="free-stream Mach number"
    )
    p.add_argument(
        "--alpha-deg", type=angle_deg(180.0), default=0.0, metavar="A", help="angle of attack (deg)"
    )
    p.add_argument(
        "--beta-deg", type=angle_deg(90.0), default=0.0, metavar="B", help="sideslip angle (deg)"
    )
    p.add_argument("--layout", default="9tap", help="5tap, 9tap or a layout CSV file")
    amb = p.add_mutually_exclusive_group()
    amb.add_argument(
        "--altitude-m",
        type=finite_float,
        metavar="H",
        help="altitude for the standard atmosphere (m) (default: 0, sea level)",
    )
    amb.add_argument(
        "--p-inf-pa",
        type=positive_float,
        metavar="P",
        help="ambient static pressure (Pa) (default: from --altitude-m)",
    )
    p.add_argument(
        "--sounding",
        metavar="FILE",
        help="sounding CSV (altitude_m, p_pa, t_k) used with "
        "--altitude-m instead of the standard atmosphere (default: none)",
    )
    p.add_argument(
        "--model",
        choices=["series", "newtonian", "fads"],
        default="series",
        help="series: the aero database (either form); newtonian, fads: exact (epsilon-)Newtonian",
    )
    p.add_argument(
        "--database",
        default="default",
        metavar="FILE",
        help=DATABASE_HELP,
    )
    p.add_argument(
        "--derivatives",
        action="store_true",
        help="add dp_dmach_pa, dp_dalpha_pa_per_deg, dp_dbeta_pa_per_deg",
    )
    p.add_argument("--json", action="store_true", help="JSON output instead of CSV")
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    """Evaluate and print."""
    import json
    import sys

    import numpy as np

    from cevkf.atmosphere import StandardAtmosphere, read_sounding
    from cevkf.errors import InputError, UsageError
    from cevkf.layouts import load_layout
    from cevkf.pressure import NewtonianPressureModel, PressureModel, fads_model, tap_pressures

    if args.sounding and args.p_inf_pa is not None:
        raise UsageError("argument --sounding: not allowed with --p-inf-pa")
    layout = load_layout(args.layout)
    model: PressureModel
    if args.model == "series":
        from cevkf.aerodb import bind, load_database

        db = load_database(args.database)
        model = bind(db, layout)
        lo, hi = float(db.mach[0]), float(db.mach[-1])
        if not lo <= args.mach <= hi:
            raise InputError(
                f"argument --mach: {args.mach:g} is outside the database's [{lo:g}, {hi:g}]"
            )
    elif args.model == "newtonian":
        model = NewtonianPressureModel(layout)
    else:
        model = fads_model(layout)
    if args.p_inf_pa is not None:
        p_inf, source = args.p_inf_pa, "given"
    else:
        h = 0.0 if args.altitude_m is None else args.altitude_m
        try:
            atm = read_sounding(args.sounding) if args.sounding else StandardAtmosphere()
            p_inf = float(atm.at(h).p_pa)
        except ValueError as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(f"argument --altitude-m: {exc}") from None
        source = f"{'sounding' if args.sounding else 'standard atmosphere'} at {h:g} m"
    alpha = np.radians(args.alpha_deg)
    beta = np.radians(args.beta_deg)
    res = tap_pressures(model, args.mach, alpha, beta, p_inf)
    frame = layout.to_frame()[["tap", "cone_deg", "clock_deg"]].copy()
    frame["cp"] = res.cp
    frame["p_pa"] = res.p_pa
    if args.derivatives:
        frame["dp_dmach_pa"] = res.dp_dmach_pa
        frame["dp_dalpha_pa_per_deg"] = np.radians(res.dp_dalpha_pa_per_rad)
        frame["dp_dbeta_pa_per_deg"] = np.radians(res.dp_dbeta_pa_per_rad)
    at_deg = float(np.degrees(np.arccos(np.clip(np.cos(alpha) * np.cos(beta), -1.0, 1.0))))
    negative = np.flatnonzero(~(res.p_pa > 0))
    if negative.size:
        taps = ", ".join(f"{layout.tap_ids[j]} ({float(res.p_pa[j]):.0f} Pa)" for j in negative[:4])
        raise InputError(
            f"the {args.model} model gives a non-positive absolute pressure at tap(s) {taps} at "
            f"total angle of attack {at_deg:.1f} deg"
            + (
                f", beyond the {FIT_ALPHA_T_MAX_DEG:g} deg the table was fitted over; use "
                "--model newtonian or fads there"
                if args.model == "series" and at_deg > FIT_ALPHA_T_MAX_DEG
                else ""
            )
        )
    if args.model == "series" and at_deg > FIT_ALPHA_T_MAX_DEG:
        print(
            f"cevkf pressure: warning: total angle of attack {at_deg:.1f} deg is beyond the "
            f"{FIT_ALPHA_T_MAX_DEG:g} deg the default table was fitted over (extrapolated)",
            file=sys.stderr,
        )
    if args.json:
        doc = {
            "mach": args.mach,
            "alpha_deg": args.alpha_deg,
            "beta_deg": args.beta_deg,
            "alpha_t_deg": at_deg,
            "p_inf_pa": p_inf,
            "p_inf_source": source,
            "model": args.model,
            "layout": layout.name,
            "taps": frame.to_dict(orient="records"),
        }
        json.dump(doc, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        _write_csv(frame)
    return 0


def _write_csv(frame: pd.DataFrame) -> None:
    import sys

    frame.to_csv(sys.stdout, index=False, float_format="%.10g")
