"""``cevkf anchor``: correct an aero database to wind-tunnel points (thesis eq. 5.4)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from cevkf.cli._args import DATABASE_HELP, add_output, positive_float
from cevkf.cli._args import subparser as _subparser


def register(sub: Any) -> None:
    """Add the ``anchor`` sub-command."""
    p = _subparser(
        sub,
        "anchor",
        help="anchor an aero database to wind-tunnel Cp points",
        description="Correct c1..c7 at the points' cone angles by least squares through the "
        "model's partial derivatives; above the last wind-tunnel Mach half the correction. "
        "Prints the corrections (CSV) once the anchored database has been written.",
    )
    p.add_argument(
        "points",
        help="CSV: mach, cone_deg, alpha_t_deg, clock_deg (relative to the wind), cp; or the "
        "thesis's clock_thesis_deg [, psi_thesis_deg] instead of clock_deg "
        "(docs/conventions.md)",
    )
    add_output(p, what="anchored database CSV file")
    p.add_argument(
        "--database",
        default="default",
        metavar="FILE",
        help=DATABASE_HELP,
    )
    p.add_argument(
        "--blend-mach",
        type=positive_float,
        default=0.25,
        metavar="DM",
        help="Mach width of the blend to the half correction above the last WT Mach",
    )
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    """Check the output, anchor, write, then print the corrections found."""
    from cevkf.aerodb import is_builtin
    from cevkf.outputs import check_output, output_file

    inputs = [args.points, None if is_builtin(args.database) else args.database]
    check_output(args.output, directory=False, force=args.force, inputs=inputs)

    import numpy as np

    from cevkf.aerodb import load_database, write_database
    from cevkf.anchoring import anchor, read_wind_tunnel_points
    from cevkf.core.cpseries import FORMS

    db = load_database(args.database)
    names = FORMS[db.form]
    head = ",".join(f"d{c}" for c in names)
    lines = [f"cone_deg,mach,{head},rms_before,rms_after,uncorrected"]
    for pts in read_wind_tunnel_points(args.points):
        db, rep = anchor(db, pts, blend_mach=args.blend_mach)
        for w, m in enumerate(rep.mach):
            vals = ",".join(f"{v:.6g}" for v in rep.correction[w])
            left = " ".join(names[q] for q in rep.uncorrected[w]) if rep.uncorrected else ""
            lines.append(
                f"{float(np.degrees(pts.cone_rad)):g},{float(m):g},{vals},"
                f"{rep.rms_before[w]:.4g},{rep.rms_after[w]:.4g},{left}"
            )
    with output_file(args.output, force=args.force, inputs=inputs) as out:
        write_database(db, out.path)
    print("\n".join(lines))
    unc = db.uncertainty
    print(
        f"cevkf anchor: uncertainty model: FADS epsilon sigma {unc.epsilon_sigma:.4g}"
        + (" (the table's discrepancy from the wind tunnel)"
           if "uncertainty_epsilon_sigma_anchoring" in db.metadata else " (the table's own)")
        + f", model-error shape sigma {unc.shape_sigma:.4g}"
        + (" (the same discrepancy in units of Cp_max)"
           if "uncertainty_shape_sigma_anchoring" in db.metadata else " (the table's own)"),
        file=sys.stderr,
    )  # fmt: skip
    return 0
