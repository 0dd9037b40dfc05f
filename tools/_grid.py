"""The grid of simulated shots that ``check_grid.py`` and ``variant_matrix.py`` run on.

Imported as ``from _grid import ...``: a tool run as ``python tools/X.py`` has
``tools/`` first on ``sys.path``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
from typing import Any


def add_grid_arguments(ap: argparse.ArgumentParser, first_seed: int) -> None:
    """The grid's options: record lengths, frame rates, layouts, truths and seeds."""
    ap.add_argument("--durations", default="0.15,0.3")
    ap.add_argument("--rates", default="2300,11500")
    ap.add_argument("--layouts", default="5tap,9tap")
    ap.add_argument("--truths", default="table,fads,shifted")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=first_seed)


def grid_specs(args: argparse.Namespace, **extra: Any) -> list[dict[str, Any]]:
    """One spec per shot of the grid (``extra`` keys added to each)."""
    return [
        {"duration": d, "rate": r, "layout": lay, "truth": tr, "seed": s, **extra}
        for d, r, lay, tr, s in itertools.product(
            [float(v) for v in args.durations.split(",")],
            [float(v) for v in args.rates.split(",")],
            args.layouts.split(","),
            args.truths.split(","),
            range(args.first_seed, args.first_seed + args.seeds),
        )
    ]


def grid_shot(spec: dict[str, Any]) -> Any:
    """``cevkf simulate``'s default shot with the spec's length, rate, layout, truth, seed.

    ``faults`` true: 3 % of the frames lost in bursts of 50 on average, a bit flipped
    in 0.05 % of the words.
    """
    from cevkf.layouts import load_layout
    from cevkf.sim.config import SimConfig
    from cevkf.sim.simulate import simulate_shot

    cfg = SimConfig()
    tel = dataclasses.replace(cfg.telemetry, duration_s=spec["duration"],
                              frame_rate_hz=spec["rate"])  # fmt: skip
    if spec.get("faults"):
        tel = dataclasses.replace(tel, dropout_rate_per_s=0.03 * spec["rate"] / 50.0,
                                  dropout_mean_frames=50.0, bit_error_probability=5e-4)  # fmt: skip
    return simulate_shot(load_layout(spec["layout"]), dataclasses.replace(cfg, telemetry=tel),
                         spec["seed"], pressure_truth=spec["truth"]).shot  # fmt: skip
