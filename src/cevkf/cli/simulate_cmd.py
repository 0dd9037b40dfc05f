"""``cevkf simulate``: a realistic simulated shot with known truth, deterministic by seed."""

from __future__ import annotations

import argparse
from typing import Any

from cevkf.cli._args import (
    add_output,
    add_quiet,
    nonnegative_float,
    nonnegative_int,
    positive_float,
)
from cevkf.cli._args import subparser as _subparser
from cevkf.sim.names import PRESSURE_TRUTHS, SHOT_FORMATS


def register(sub: Any) -> None:
    """Add the ``simulate`` sub-command."""
    p = _subparser(
        sub,
        "simulate",
        help="simulate a shot (6-DOF flight, sensors, telemetry) into a shot directory",
        description="Fly the configured capsule from the gun, sample every sensor at its own "
        "telemetry instants and write a shot directory with truth.csv and truth_taps.csv "
        "(docs/simulator.md). The output is checked before the flight is integrated.",
    )
    add_output(
        p,
        what="shot directory",
        required=False,
        help_extra="; a directory is replaced only if it holds a shot (no default: required "
        "unless --print-config)",
    )
    p.add_argument(
        "--print-config",
        action="store_true",
        help="print the effective configuration (defaults + --config) as TOML and exit",
    )
    p.add_argument("--layout", default="9tap", help="5tap, 9tap or a layout CSV file")
    p.add_argument(
        "--seed",
        type=nonnegative_int,
        default=0,
        metavar="N",
        help="random seed (reproduces the shot bit for bit)",
    )
    p.add_argument(
        "--duration",
        type=positive_float,
        metavar="S",
        help="record length (s) (default: telemetry.duration_s of the config, 0.5)",
    )
    p.add_argument(
        "--start",
        type=nonnegative_float,
        metavar="S",
        help="record start after muzzle exit (s) (default: telemetry.record_start_s, 0.2)",
    )
    p.add_argument(
        "--rate",
        type=positive_float,
        metavar="HZ",
        help="telemetry frame rate (Hz) (default: telemetry.frame_rate_hz, 11500)",
    )
    p.add_argument(
        "--pressure-truth",
        choices=PRESSURE_TRUTHS,
        default="fads",
        help="true tap pressures from: table (the estimators' default database: no model "
        "error), newtonian (exact modified Newtonian), fads (epsilon-Newtonian, model error "
        "as in flight), shifted (Newtonian with the stagnation point 10 %% further than the "
        "flow direction), perturbed (the table plus a smooth departure of random form in the "
        "impact angle and Mach, drawn from the seed; its size --model-error-pct)",
    )
    p.add_argument(
        "--model-error-pct",
        type=float,
        metavar="PCT",
        default=None,
        help="size of the perturbed truth's departure: its largest |dCp| in %% of Cp_max "
        "(default: the configuration's pressure.model_error_pct_cp_max, 2)",
    )
    p.add_argument(
        "--config",
        metavar="FILE",
        help="TOML file overriding the documented defaults (default: none, the defaults)",
    )
    p.add_argument("--format", choices=SHOT_FORMATS, default="csv", help="table file format")
    p.add_argument(
        "--calibration-record",
        metavar="FILE",
        help="also (or, without -o, only) write the static calibration record of this seed's "
        "transducers: stepped pressures in a vessel to 827 kPa, a CSV for cevkf calibrate "
        "(docs/recorded.md) (default: none)",
    )
    add_quiet(p)
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    """Validate everything, then simulate and write."""
    import dataclasses
    import sys
    import time
    from pathlib import Path

    from cevkf.errors import UsageError

    if not args.output and not args.print_config and not args.calibration_record:
        raise UsageError(
            "argument -o/--output is required (or give --print-config or --calibration-record)"
        )
    from cevkf.layouts import load_layout
    from cevkf.outputs import check_output
    from cevkf.progress import progress
    from cevkf.shot.io import METADATA_FILE, write_shot
    from cevkf.sim.config import config_to_toml, load_config, validate_config
    from cevkf.sim.simulate import simulate_shot

    cfg = load_config(args.config)
    if args.print_config:
        sys.stdout.write(config_to_toml(cfg))
        return 0
    # Everything is checked before the flight is integrated.
    out_rules: dict[str, Any] = {
        "force": args.force,
        "inputs": [args.config, args.layout if Path(args.layout).exists() else None],
        "marker": METADATA_FILE,
        "what": "shot",
    }
    if args.output:
        check_output(args.output, **out_rules)
    if args.calibration_record:
        check_output(
            args.calibration_record, directory=False, force=args.force, inputs=out_rules["inputs"]
        )
    overrides: dict[str, Any] = {}
    for name, key in (
        ("duration", "duration_s"),
        ("start", "record_start_s"),
        ("rate", "frame_rate_hz"),
    ):
        value = getattr(args, name)
        if value is not None:
            overrides[key] = value
    cfg = dataclasses.replace(cfg, telemetry=dataclasses.replace(cfg.telemetry, **overrides))
    if args.model_error_pct is not None:
        cfg = dataclasses.replace(cfg, pressure=dataclasses.replace(
            cfg.pressure, model_error_pct_cp_max=args.model_error_pct))  # fmt: skip
    validate_config(cfg, Path(args.config) if args.config else None)
    layout = load_layout(args.layout)
    t0 = time.perf_counter()
    cfg_dir = Path(args.config).parent if args.config else None
    if args.calibration_record:
        from cevkf.outputs import output_file
        from cevkf.sim.calibration import simulate_calibration
        from cevkf.tables import write_csv_atomic

        rec = simulate_calibration(layout, cfg, args.seed)
        with output_file(
            args.calibration_record, force=args.force, inputs=out_rules["inputs"]
        ) as o:
            write_csv_atomic(rec.table, o.path)
        print(
            f"wrote {args.calibration_record}: static calibration record, {rec.table.shape[0]} "
            f"rows, {len(rec.scale)} transducers"
        )
        if not args.output:
            return 0
    with progress("simulating", quiet=args.quiet) as task:
        res = simulate_shot(
            layout,
            cfg,
            args.seed,
            pressure_truth=args.pressure_truth,
            config_dir=cfg_dir,
            progress=task,
        )
        task.update(description=f"writing {args.output} ({args.format})")
        write_shot(res.shot, args.output, fmt=args.format, overwrite=args.force)
    n = sum(c.t_s.shape[0] for c in res.shot.channels.values())
    print(
        f"wrote {args.output}: {len(res.shot.channels)} channels, {n} samples of a "
        f"{res.shot.meta.telemetry['duration_s']:g}-s record, in {time.perf_counter() - t0:.1f} s"
    )
    return 0
