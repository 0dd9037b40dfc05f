"""``cevkf simulate``: a realistic simulated shot with known truth, deterministic by seed."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

from cevkf.errors import InputError
from cevkf.layouts import load_layout
from cevkf.shot.io import write_shot
from cevkf.sim.config import config_to_toml, load_config
from cevkf.sim.simulate import PRESSURE_TRUTHS, simulate_shot


def register(sub: Any) -> None:
    """Add the ``simulate`` sub-command."""
    p = sub.add_parser(
        "simulate",
        help="simulate a shot (6-DOF flight, sensors, telemetry) into a shot directory",
        description="Fly the configured capsule from the gun, sample every sensor at its own "
        "telemetry instants and write a shot directory with truth.csv and truth_taps.csv.",
    )
    p.add_argument("-o", "--output", help="shot directory to write")
    p.add_argument(
        "--print-config",
        action="store_true",
        help="print the effective configuration (defaults + --config) as TOML and exit",
    )
    p.add_argument("--layout", default="9tap", help="5tap, 9tap or a layout CSV file")
    p.add_argument("--seed", type=int, default=0, help="random seed (reproduces the shot)")
    p.add_argument("--duration", type=float, help="record length (s); default from config")
    p.add_argument("--start", type=float, help="record start after muzzle exit (s)")
    p.add_argument("--rate", type=float, help="telemetry frame rate (Hz); default 11500")
    p.add_argument(
        "--pressure-truth",
        choices=PRESSURE_TRUTHS,
        default="fads",
        help="true tap pressures from: table (the estimators' database: no model "
        "error), newtonian (exact Newtonian: fit error only), fads (default: "
        "epsilon-Newtonian, model error as in flight)",
    )
    p.add_argument("--config", help="TOML file overriding the documented defaults")
    p.add_argument("--format", choices=["csv", "parquet"], default="csv")
    p.add_argument("--force", action="store_true", help="replace an existing shot directory")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Simulate and write."""
    cfg = load_config(args.config)
    if args.print_config:
        sys.stdout.write(config_to_toml(cfg))
        return 0
    if not args.output:
        raise InputError("argument -o/--output is required")
    tel = cfg.telemetry
    overrides: dict[str, Any] = {}
    for name, key in (
        ("duration", "duration_s"),
        ("start", "record_start_s"),
        ("rate", "frame_rate_hz"),
    ):
        value = getattr(args, name)
        if value is not None:
            if not value > 0 and not (name == "start" and value == 0):
                raise InputError(f"argument --{name}: must be positive, got {value}")
            overrides[key] = value
    cfg = dataclasses.replace(cfg, telemetry=dataclasses.replace(tel, **overrides))
    layout = load_layout(args.layout)
    t0 = time.perf_counter()

    def say(msg: str) -> None:
        if not args.quiet:
            print(f"[{time.perf_counter() - t0:6.2f} s] {msg}", file=sys.stderr)

    cfg_dir = Path(args.config).parent if args.config else None
    res = simulate_shot(
        layout, cfg, args.seed, pressure_truth=args.pressure_truth, config_dir=cfg_dir, progress=say
    )
    say(f"writing {args.output} ({args.format})")
    write_shot(res.shot, args.output, fmt=args.format, overwrite=args.force)
    say("done")
    n = sum(c.t_s.shape[0] for c in res.shot.channels.values())
    print(
        f"wrote {args.output}: {len(res.shot.channels)} channels, {n} samples, "
        f"{time.perf_counter() - t0:.1f} s"
    )
    return 0
