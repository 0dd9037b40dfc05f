#!/usr/bin/env python3
"""Generate the bundled aero databases from modified Newtonian theory and print their fit error.

    python tools/make_aero_database.py --form harmonic  # data/aero/newtonian_harmonic.csv
    python tools/make_aero_database.py                  # data/aero/newtonian_series.csv
    python tools/make_aero_database.py --free           # all seven terms free (kinked at aT = 0)
    python tools/make_aero_database.py --model fads -o /tmp/fads.csv

The error table gives max |Cp_fit - Cp_exact| / Cp_max(M) in percent over
alpha_t in [0, 40] deg and all clock angles, per Mach (rows) and cone angle
(columns); the last line gives the overall maximum and RMS.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from cevkf.aerodb import fit_series_table, write_database
from cevkf.core.newtonian import fads_epsilon, newtonian_cp_total, zero_epsilon
from cevkf.progress import progress

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("-o", "--output", type=Path, default=None, help="default: data/aero/...")
    ap.add_argument("--form", choices=["series", "harmonic"], default="series")
    ap.add_argument("--model", choices=["newtonian", "fads"], default="newtonian")
    ap.add_argument("--free", action="store_true", help="fit c2 and c6 too")
    ap.add_argument("--alpha-t-max-deg", type=float, default=40.0)
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    args = ap.parse_args(argv)
    if args.output is None:
        name = "newtonian_series.csv" if args.form == "series" else "newtonian_harmonic.csv"
        args.output = ROOT / "data" / "aero" / name

    eps = zero_epsilon if args.model == "newtonian" else fads_epsilon
    mach = np.round(np.arange(0.1, 4.0 + 1e-9, 0.05), 10)
    cone = np.radians(np.arange(0.0, 24.0 + 1e-9, 1.0))

    def exact(m, at, dd, lam):  # type: ignore[no-untyped-def]
        return newtonian_cp_total(m, at, dd, lam, epsilon=eps)

    with progress("fitting the table", quiet=args.quiet):
        db, report = _fit(args, exact, mach, cone)
    write_database(db, args.output)
    _print_report(args, mach, report)
    return 0


def _fit(args: argparse.Namespace, exact: Any, mach: Any, cone: Any) -> Any:
    return fit_series_table(
        exact,
        mach,
        cone,
        alpha_t_max_rad=np.radians(args.alpha_t_max_deg),
        regular=not args.free,
        form=args.form,
        metadata={
            "source": f"modified Newtonian ({args.model}) on the spherical heat shield, "
            "fitted by tools/make_aero_database.py",
            "model": args.model,
        },
    )


def _print_report(args: argparse.Namespace, mach: Any, report: Any) -> None:
    cols = [0, 4, 8, 12, 16, 19, 20, 24]
    rows = [0.1, 0.3, 0.5, 0.7, 0.9, 1.0, 1.2, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0]
    print(f"fit error, % of Cp_max (max over alpha_t <= {args.alpha_t_max_deg:g} deg, all clock)")
    print("Mach  " + "".join(f"{c:>7d}deg" for c in cols))
    for r in rows:
        i = int(np.argmin(np.abs(mach - r)))
        print(f"{mach[i]:4.2f}  " + "".join(f"{100 * report.max_error[i, c]:10.3f}" for c in cols))
    print(
        f"overall: max {100 * report.max_error.max():.3f} %  "
        f"rms {100 * np.sqrt(np.mean(report.rms_error**2)):.3f} % of Cp_max  "
        f"({_terms(args)})"
    )
    print(f"wrote {args.output}")


def _terms(args: argparse.Namespace) -> str:
    if args.form == "harmonic":
        return "harmonic form, h1..h10"
    return "seven-term series, " + ("all terms free" if args.free else "c2 = c6 = 0")


if __name__ == "__main__":
    sys.exit(main())
