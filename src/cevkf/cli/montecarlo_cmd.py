"""``cevkf montecarlo``: a restartable Monte Carlo campaign of simulated shots on dask."""

from __future__ import annotations

import argparse
from typing import Any

from cevkf.cli._args import (
    add_filter,
    add_model_error,
    add_quiet,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
)
from cevkf.cli._args import subparser as _subparser
from cevkf.sim.names import KNOWN_FORM_TRUTHS, PRESSURE_TRUTHS

ESTIMATORS = ("batch", "filter", "smoother")  # cevkf.campaign.plan.ESTIMATORS
VARIABLES = ("mach", "tip_off_angle_deg", "tip_off_rate_deg_s", "roll_rate_deg_s", "altitude_m",
             "delta_t_k")  # fmt: skip


def _names(allowed: tuple[str, ...], what: str) -> Any:
    def parse(text: str) -> tuple[str, ...]:
        items = tuple(dict.fromkeys(x.strip() for x in text.split(",") if x.strip()))
        bad = [x for x in items if x not in allowed]
        if not items or bad:
            raise argparse.ArgumentTypeError(
                f"expected a comma-separated list of {what} ({', '.join(allowed)}), got {text!r}"
            )
        return items

    parse.__name__ = what
    return parse


def _range(text: str) -> tuple[str, float, float]:
    import math

    name, sep, rng = text.partition("=")
    lo_s, sep2, hi_s = rng.partition(":")
    if not sep or not sep2 or name not in VARIABLES:
        raise argparse.ArgumentTypeError(
            f"expected NAME=LO:HI with NAME one of {', '.join(VARIABLES)}, got {text!r}"
        )
    try:
        lo, hi = float(lo_s), float(hi_s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers LO:HI, got {rng!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise argparse.ArgumentTypeError(f"expected finite LO <= HI, got {rng!r}")
    return name, lo, hi


def register(sub: Any) -> None:
    """Add the ``montecarlo`` sub-command."""
    p = _subparser(
        sub,
        "montecarlo",
        help="Monte Carlo campaign: simulated shots through the estimators on dask, restartable",
        description="Simulates --runs shots with randomised launch conditions (muzzle Mach, "
        "tip-off, spin, altitude, atmosphere), the simulator's sensor errors and the pressure "
        "truths in turn, runs batch minimum variance, the filter and the smoother on each and "
        "scores them against the truth, on dask.distributed (a LocalCluster, or the scheduler "
        "at --scheduler). Each finished run is stored at once in OUT/runs/; the same command "
        "run again resumes the campaign (redoes no finished run), a larger --runs extends it. "
        "When every run has finished: OUT/results.csv (one row per run and estimator), "
        "summary.csv, summary.json and report.html (docs/montecarlo.md).",
    )
    p.add_argument("--runs", type=positive_int, required=True, metavar="N", help="number of shots")
    p.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="OUT",
        help="campaign directory: created, or resumed if it holds this campaign (the same "
        "settings); refused if it holds anything else",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="start over: delete the campaign in OUT (only a campaign directory) and its runs",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="address of a running dask scheduler (tcp://host:8786) whose workers have cevkf "
        "installed (default: a LocalCluster on this machine)",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=2,
        metavar="N",
        help="worker processes of the LocalCluster (one thread each; ignored with --scheduler)",
    )
    p.add_argument(
        "--seed",
        type=nonnegative_int,
        default=1,
        metavar="N",
        help="seed of run 0; run i is the shot of seed N+i (reproducible alone)",
    )
    p.add_argument("--layout", default="9tap", help="5tap, 9tap or a layout CSV file")
    p.add_argument(
        "--truths",
        type=_names(PRESSURE_TRUTHS, "pressure truths"),
        default=KNOWN_FORM_TRUTHS,
        metavar="LIST",
        help="pressure truths taken in turn by the runs (default: table,newtonian,fads,shifted; "
        "also perturbed, of random form)",
    )
    p.add_argument(
        "--duration", type=positive_float, default=0.3, metavar="S", help="record length (s)"
    )
    p.add_argument(
        "--rate", type=positive_float, default=2000.0, metavar="HZ",
        help="telemetry frame rate (Hz; the simulator's full rate is 11500)",
    )  # fmt: skip
    p.add_argument(
        "--start",
        type=nonnegative_float,
        metavar="S",
        help="record start after muzzle exit (s) (default: telemetry.record_start_s, 0.2)",
    )
    p.add_argument(
        "--config",
        metavar="FILE",
        help="simulator TOML configuration the runs start from (default: none, the defaults)",
    )
    p.add_argument(
        "--no-randomise",
        action="store_true",
        help="fly the configuration's launch in every run (the simulator's tip-off draw still "
        "varies with the seed); by default the quantities of --vary are drawn per run",
    )
    p.add_argument(
        "--vary",
        type=_range,
        action="append",
        default=[],
        metavar="NAME=LO:HI",
        help="draw NAME uniformly in [LO, HI] per run, replacing its default range; NAME: "
        + ", ".join(VARIABLES)
        + " (default ranges: mach 2.4:3.0, tip_off_angle_deg 2:8, tip_off_rate_deg_s "
        "300:1000, roll_rate_deg_s 800:1600, altitude_m 0:1000, delta_t_k -15:15)",
    )
    p.add_argument(
        "--estimators",
        type=_names(ESTIMATORS, "estimators"),
        default=ESTIMATORS,
        metavar="LIST",
        help="estimators scored (default: batch,filter,smoother)",
    )
    add_filter(p, help_text="the filter and its RTS smoother")
    add_model_error(p, stagnation_shift=False)
    p.add_argument(
        "--model-error-pct",
        type=_model_error_pct,
        metavar="PCT",
        help="size of the perturbed truth's random departure, %% of Cp_max (0 to 50; default: "
        "the configuration's pressure.model_error_pct_cp_max, 2)",
    )
    add_quiet(p)
    p.set_defaults(func=run, parser=p)


def _model_error_pct(text: str) -> float:
    """``--model-error-pct``: a size in [0, 50] % of Cp_max (the configuration's bounds)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 <= v <= 50.0:
        raise argparse.ArgumentTypeError(f"{text}: must be in 0..50 (% of Cp_max)")
    return v


def run(args: argparse.Namespace) -> int:
    """Validate, open (or resume) the campaign, run what is missing, write the products."""
    import dataclasses
    import sys
    import time
    from pathlib import Path

    from cevkf.errors import EXIT_INTERNAL, UsageError

    if args.no_randomise and args.vary:
        raise UsageError("--vary and --no-randomise contradict each other")
    from cevkf.campaign.plan import (
        DEFAULT_RANGES,
        CampaignSettings,
        check_settings,
        config_document,
    )
    from cevkf.errors import InputError
    from cevkf.layouts import load_layout
    from cevkf.outputs import check_output
    from cevkf.sim.config import load_config

    layout_file = args.layout if Path(args.layout).exists() else None
    inputs = [args.config, layout_file]
    # Before any work: not an input, not inside one, writable; an existing non-empty
    # directory is checked against its manifest by open_campaign.
    check_output(args.output, force=True, inputs=inputs)
    cfg = load_config(args.config)
    if args.model_error_pct is not None:
        cfg = dataclasses.replace(cfg, pressure=dataclasses.replace(
            cfg.pressure, model_error_pct_cp_max=args.model_error_pct))  # fmt: skip
    load_layout(args.layout)  # a bad layout is reported now (exit 3), not by every worker
    ranges = {} if args.no_randomise else dict(DEFAULT_RANGES)
    for name, lo, hi in args.vary:
        ranges[name] = (lo, hi)
    start = cfg.telemetry.record_start_s if args.start is None else args.start
    settings = CampaignSettings(
        first_seed=args.seed,
        layout=args.layout,
        truths=tuple(args.truths),
        duration_s=args.duration,
        rate_hz=args.rate,
        record_start_s=start,
        ranges=ranges,
        estimators=tuple(args.estimators),
        method=args.filter,
        model_cal=args.model_cal,
        consider=args.consider,
        model_shapes=args.model_shapes,
        base_config=config_document(cfg),
    )
    try:
        check_settings(settings)
    except InputError:
        raise
    except ValueError as exc:
        raise UsageError(str(exc)) from None

    from cevkf.campaign.driver import run_campaign
    from cevkf.campaign.report import load_records, write_products
    from cevkf.campaign.store import open_campaign
    from cevkf.progress import progress

    campaign = open_campaign(args.output, settings, args.runs, force=args.force)
    t0 = time.perf_counter()
    try:
        with progress("montecarlo", total=args.runs, quiet=args.quiet) as task:
            outcome = run_campaign(
                campaign, scheduler=args.scheduler, workers=args.workers, progress=task
            )
    except KeyboardInterrupt:
        n = len(campaign.finished())
        print(
            f"cevkf montecarlo: interrupted; {n} of {args.runs} runs are stored in "
            f"{args.output}/runs; the same command resumes the campaign",
            file=sys.stderr,
        )
        return 130
    wall = time.perf_counter() - t0
    print(
        f"{args.output}: {outcome.already_finished} runs already finished, {outcome.executed} "
        f"run now on {outcome.workers or '-'} workers in {outcome.wall_s:.1f} s (cluster start "
        f"{outcome.startup_s:.1f} s), {len(outcome.failed)} failed"
    )
    for index, msg in outcome.failed:
        print(f"cevkf montecarlo: run {index} failed: {msg}", file=sys.stderr)
    if outcome.failed or len(campaign.finished() & set(range(args.runs))) < args.runs:
        print(
            "cevkf montecarlo: error: the campaign is incomplete (results not written); the "
            "same command runs the missing runs again",
            file=sys.stderr,
        )
        return EXIT_INTERNAL
    records = load_records(campaign)
    timing = dataclasses.asdict(outcome) | {"session_wall_s": wall}
    _, summary = write_products(campaign, records, timing)
    show = summary[["truth", "estimator", "runs", "rms_alpha_deg", "rms_beta_deg",
                    "cover3_alpha", "cover3_beta", "nees_mean", "nees_band"]]  # fmt: skip
    print(show.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    print(f"wrote {args.output}/results.csv, summary.csv, summary.json, report.html")
    return 0
