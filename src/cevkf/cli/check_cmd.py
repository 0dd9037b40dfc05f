"""``cevkf check``: the streaming estimators' consistency checks on one shot."""

from __future__ import annotations

import argparse
from typing import Any

from cevkf.cli._args import (
    add_estimation_inputs,
    add_filter,
    add_process_model,
    add_quiet,
    positive_int,
)
from cevkf.cli._args import subparser as _subparser


def register(sub: Any) -> None:
    """Add the ``check`` sub-command."""
    p = _subparser(
        sub,
        "check",
        help="consistency checks of filter, smoother and batch on one shot (pass/fail table)",
        description="Runs on the shot what theory says must hold (docs/streaming.md): (a) "
        "with infinite flight process noise and the batch priors the iterated smoother "
        "equals batch minimum variance; (b) EKF and UKF agree on the model made linear; "
        "(c) the smoothed covariance never exceeds the filtered one; (d) NIS inside its "
        "chi-square bounds and, for simulated shots, NEES of the flight parameters and the "
        "calibration; (e) the EKF's iterated smoother equals the maximum a posteriori solution "
        "of the problem it solves, found directly over all epochs at once. Prints a table; exit "
        "code 0 only if every check passes, 5 otherwise.",
    )
    p.add_argument("shot", help="shot directory (read only)")
    add_filter(p, help_text="filter whose smoother is checked")
    add_process_model(p)
    add_estimation_inputs(p)
    p.add_argument(
        "--epochs",
        type=positive_int,
        default=1000,
        metavar="K",
        help="epochs from the start of the record used by checks (a), (b) and (e)",
    )
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    add_quiet(p)
    p.set_defaults(func=run, parser=p)


def json_number(value: float | None) -> float | None:
    """A check's figure as a JSON number: a plain float, or null (none, or not finite)."""
    import math

    if value is None:
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def run(args: argparse.Namespace) -> int:
    """Read, smooth, check, print."""
    import json
    import sys

    from cevkf.errors import EXIT_CHECK_FAILED
    from cevkf.pipeline.offline.checks import run_checks
    from cevkf.pipeline.offline.smooth_job import run_smooth
    from cevkf.progress import progress
    from cevkf.shot.io import read_shot

    shot = read_shot(args.shot)
    with progress(f"check ({args.filter})", total=None, quiet=args.quiet):
        result = run_smooth(
            shot, method=args.filter, imu=args.imu, prior_path=args.prior, database=args.database
        )
        rows = run_checks(result, shot, epochs=args.epochs)
    for note in result.notes:
        print(f"cevkf check: warning: {note}", file=sys.stderr)
    ok = all(r.passed for r in rows)
    if args.json:
        doc = {
            "shot": shot.meta.shot_id,
            "passed": ok,
            "checks": [
                {
                    "check": r.name,
                    "value": r.value,
                    "criterion": r.criterion,
                    "passed": bool(r.passed),
                    "measured": json_number(r.measured),
                    "limit": json_number(r.limit),
                }
                for r in rows
            ],
        }
        print(json.dumps(doc, indent=2, allow_nan=False))
    else:
        w = max(len(r.name) for r in rows) + 2
        wv = max(len(r.value) for r in rows) + 2
        wc = max(len(r.criterion) for r in rows) + 2
        print(f"{'check':<{w}}{'value':<{wv}}{'criterion':<{wc}}result")
        for r in rows:
            print(
                f"{r.name:<{w}}{r.value:<{wv}}{r.criterion:<{wc}}{'pass' if r.passed else 'FAIL'}"
            )
        print(f"{sum(r.passed for r in rows)}/{len(rows)} checks passed")
    return 0 if ok else EXIT_CHECK_FAILED
