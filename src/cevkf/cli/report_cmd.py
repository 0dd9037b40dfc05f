"""``cevkf report``: one self-contained HTML page of a run or result set."""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path
from typing import Any

from cevkf.cli._args import add_output, add_quiet
from cevkf.cli._args import subparser as _subparser

REPORT_NAME = "report.html"


def register(sub: Any) -> None:
    """Add the ``report`` sub-command."""
    p = _subparser(
        sub,
        "report",
        help="self-contained HTML report of a run (cevkf run) or a batch/smooth result set",
        description="Reads a run directory of cevkf run (batch/ and smooth/) or one result set "
        "of cevkf batch or cevkf smooth, and the shot it came from when it can be found (for "
        "truth and the nose-tap/radar Mach), and writes one HTML page with every figure "
        "embedded: Mach, alpha, beta with +-3 sigma bands, errors against truth, NIS and NEES "
        "with chi-square bounds, scale and bias per tap, pressure residuals and their "
        "spectra, nose-tap Mach against radar Mach, settings and warnings (docs/report.md).",
    )
    p.add_argument("results", metavar="OUT", help="run directory or result set (read only)")
    add_output(
        p,
        what="HTML file",
        required=False,
        help_extra=" (default: OUT/report.html)",
        metavar="FILE",
    )
    p.add_argument(
        "--shot",
        metavar="SHOT",
        help="the shot the results came from (default: the shot recorded in run.json or "
        "summary.json, shot_dir_abs or shot_dir, if it is there; without a shot there is no "
        "truth and no nose-tap/radar figure)",
    )
    add_quiet(p)
    p.set_defaults(func=run, parser=p)


def locate_shot(inputs: Any, explicit: str | None) -> tuple[Any, list[str]]:
    """Read the shot of the results: ``explicit``, else the one recorded; notes if absent.

    Raises
    ------
    InputError
        The shot given (or found) is not the one the results came from, or is malformed
        when given explicitly.
    """
    import json

    from cevkf.errors import InputError
    from cevkf.shot.io import read_shot

    if explicit is not None:
        shot = read_shot(explicit)
        where = Path(explicit)
    else:
        # Absolute paths first (run.json's, each summary's shot_dir_abs), then shot_dir as
        # given to the command (relative to where it ran: found only from there).
        recorded = [r.summary.get(k) for k in ("shot_dir_abs", "shot_dir") for r in inputs.results]
        run_doc = inputs.path / "run.json"  # cevkf run records the shot's absolute path
        if run_doc.is_file():
            with contextlib.suppress(json.JSONDecodeError, AttributeError):
                recorded.insert(0, json.loads(run_doc.read_text()).get("shot_dir"))
        candidates = list(dict.fromkeys(Path(str(c)) for c in recorded if c))
        found = [c for c in candidates if (c / "shot.json").is_file()]
        if not found:
            shown = ", ".join(str(c) for c in candidates) or "none recorded"
            return None, [
                f"shot not found ({shown}): no truth and no nose-tap/radar figure; give --shot"
            ]
        where = found[0]
        try:
            shot = read_shot(where)
        except InputError as exc:
            return None, [f"shot {where} not readable ({exc}): no truth, no nose-tap figure"]
    if shot.meta.shot_id != inputs.shot_id:
        raise InputError(
            f"shot {shot.meta.shot_id!r}, but the results are of shot {inputs.shot_id!r}",
            path=where / "shot.json",
            field="shot_id",
        )
    return shot, []


def write_report(
    results: str | Path,
    target: str | Path,
    *,
    shot: Any = None,
    explicit_shot: str | None = None,
    shown_as: str | Path | None = None,
) -> list[str]:
    """Read the results in ``results``, build the page, write it to ``target`` atomically.

    ``shot`` (already read) spares locating it; ``shown_as`` is the results' path as the
    page names it (the final directory when ``results`` is a staging directory). Returns
    the notes about what is missing.
    """
    import dataclasses

    from cevkf.report.build import build_report
    from cevkf.report.results import read_report_inputs
    from cevkf.report.shotdata import shot_tables
    from cevkf.tables import atomic_path

    inputs = read_report_inputs(results)
    if shown_as is not None:
        inputs = dataclasses.replace(inputs, path=Path(shown_as))
    notes: list[str] = []
    if shot is None:
        shot, notes = locate_shot(inputs, explicit_shot)
    page = build_report(inputs, None if shot is None else shot_tables(shot), notes=notes)
    with atomic_path(target) as tmp:
        tmp.write_text(page, encoding="utf-8")
    return notes


def run(args: argparse.Namespace) -> int:
    """Check the target, read, build, write."""
    import sys

    from cevkf.errors import UsageError
    from cevkf.outputs import check_output, output_file
    from cevkf.progress import progress

    target = args.output or str(Path(args.results) / REPORT_NAME)
    if Path(target).suffix.lower() not in (".html", ".htm"):
        # Never a result file of the set the page is made from (summary.json, ...).
        raise UsageError(f"-o {target}: the report is an HTML file (name it .html)")
    rules = {"directory": False, "force": args.force, "inputs": [args.shot], "what": "report"}
    check_output(target, **rules)  # before any work
    with (
        output_file(target, force=args.force, inputs=[args.shot]) as out,
        progress("report", total=None, quiet=args.quiet),
    ):
        notes = write_report(args.results, out.path, explicit_shot=args.shot)
    for note in notes:
        print(f"cevkf report: warning: {note}", file=sys.stderr)
    print(f"report: {target}")
    return 0
