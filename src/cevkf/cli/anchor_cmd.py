"""``cevkf anchor``: correct an aero database to wind-tunnel points (thesis eq. 5.4)."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from cevkf.aerodb import load_database, write_database
from cevkf.anchoring import anchor, read_wind_tunnel_points
from cevkf.core.cpseries import COEFF_NAMES


def register(sub: Any) -> None:
    """Add the ``anchor`` sub-command."""
    p = sub.add_parser(
        "anchor",
        help="anchor an aero database to wind-tunnel Cp points",
        description="Correct c1..c7 at the points' cone angles by least squares through the "
        "model's partial derivatives; above the last wind-tunnel Mach half the correction.",
    )
    p.add_argument("points", help="CSV: mach, cone_deg, alpha_t_deg, clock_deg, cp")
    p.add_argument("-o", "--output", required=True, help="anchored database CSV to write")
    p.add_argument("--database", default="default", help="database to anchor")
    p.add_argument(
        "--blend-mach",
        type=float,
        default=0.25,
        help="Mach width of the blend to the half correction above the last WT Mach",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Anchor and write, printing the corrections found."""
    db = load_database(args.database)
    print("cone_deg,mach," + ",".join(f"d{c}" for c in COEFF_NAMES) + ",rms_before,rms_after")
    for pts in read_wind_tunnel_points(args.points):
        db, rep = anchor(db, pts, blend_mach=args.blend_mach)
        for w, m in enumerate(rep.mach):
            vals = ",".join(f"{v:.6g}" for v in rep.correction[w])
            print(
                f"{np.degrees(pts.cone_rad):g},{m:g},{vals},{rep.rms_before[w]:.4g},"
                f"{rep.rms_after[w]:.4g}"
            )
    write_database(db, args.output)
    return 0
