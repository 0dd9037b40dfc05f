"""``cevkf run``: the whole job on one shot — batch, smoother, report — in one directory."""

from __future__ import annotations

import argparse
from typing import Any

from cevkf.cli._args import (
    add_estimation_inputs,
    add_filter,
    add_model_error,
    add_output,
    add_process_model,
    add_quiet,
    start_job,
    warn_notes,
)
from cevkf.cli._args import subparser as _subparser

RUN_MARKER = "run.json"


def register(sub: Any) -> None:
    """Add the ``run`` sub-command."""
    p = _subparser(
        sub,
        "run",
        help="the whole job on a shot: batch estimation, filter and smoother, HTML report",
        description="Runs cevkf batch into OUT/batch and cevkf smooth into OUT/smooth (each "
        "with its defaults for the options not offered here), writes OUT/report.html (as "
        "cevkf report OUT) and OUT/run.json, and prints the report's path. OUT is written as "
        "a whole: it is replaced only by a complete run (docs/report.md, docs/cli.md).",
    )
    p.add_argument("shot", help="shot directory (read only: nothing is written into it)")
    add_output(
        p,
        what="run directory",
        help_extra="; a directory is replaced only if it holds a previous run.json",
    )
    p.add_argument(
        "--method",
        choices=["ls", "minvar"],
        default="minvar",
        help="batch method: ls (eq. 6.9) or minimum variance with a priori (eqs. 6.10-6.16)",
    )
    add_filter(p, help_text="the smoother's filter")
    add_process_model(p)
    add_estimation_inputs(p)
    add_model_error(p, stagnation_shift=True)
    add_quiet(p)
    p.set_defaults(func=run, parser=p)


def _job_args(args: argparse.Namespace, defaults: dict[str, Any]) -> argparse.Namespace:
    merged = {**defaults, **vars(args)}
    return argparse.Namespace(**merged)


def run(args: argparse.Namespace) -> int:
    """Check the output, read, estimate twice, write results and report as a whole."""
    import json
    import time
    from pathlib import Path

    from cevkf import __version__
    from cevkf.cli import batch_cmd, smooth_cmd
    from cevkf.cli.report_cmd import REPORT_NAME, write_report
    from cevkf.outputs import output_directory
    from cevkf.tables import atomic_path

    job = start_job(args, RUN_MARKER, "run directory")
    shot, t0, t_read = job.shot, job.t0, job.read_s
    b_args = _job_args(args, batch_cmd.BATCH_DEFAULTS)
    s_args = _job_args(args, smooth_cmd.SMOOTH_DEFAULTS)
    batch = batch_cmd.estimate(b_args, shot)
    t_batch = time.perf_counter() - t0
    warn_notes("cevkf run", batch.notes)
    if not batch.solution.converged:
        return batch_cmd.refuse_not_converged(b_args, batch, "cevkf run: error: batch: ")
    smooth = smooth_cmd.estimate(s_args, shot)
    t_smooth = time.perf_counter() - t0 - t_batch
    # The smoother's own notes (its IMU inputs, its iterations, its model parameters) as
    # `cevkf smooth` prints them; those the batch job already printed once.
    warn_notes("cevkf run", [n for n in smooth.notes if n not in batch.notes])
    with output_directory(args.output, **job.out_rules) as out:
        batch_cmd.write(b_args, batch, shot, out.path / "batch",
                        {"read_time_s": t_read, "total_time_s": t_batch})  # fmt: skip
        summary = smooth_cmd.write(s_args, smooth, shot, out.path / "smooth",
                                   {"read_time_s": 0.0, "total_time_s": t_smooth})  # fmt: skip
        write_report(out.path, out.path / REPORT_NAME, shot=shot, shown_as=args.output)
        doc = {
            "shot": shot.meta.shot_id,
            "shot_dir": str(Path(args.shot).resolve()),
            "batch": "batch",
            "smooth": "smooth",
            "report": REPORT_NAME,
            "cevkf_version": __version__,
            "total_time_s": time.perf_counter() - t0,
        }
        with atomic_path(out.path / RUN_MARKER) as tmp:
            tmp.write_text(json.dumps(doc, indent=2) + "\n")
    batch_cmd.print_result(b_args, batch, str(Path(args.output) / "batch"))
    smooth_cmd.print_result(s_args, smooth, summary, str(Path(args.output) / "smooth"))
    print(f"report: {Path(args.output) / REPORT_NAME}")
    return 0
