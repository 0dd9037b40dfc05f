"""``cevkf show``: a summary table and a figure of a shot's channels."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cevkf.shot.io import read_shot
from cevkf.shot.model import CHANNEL_KINDS, Shot


def register(sub: Any) -> None:
    """Add the ``show`` sub-command."""
    p = sub.add_parser(
        "show",
        help="summarise a shot and plot its channels",
        description="Print a per-channel summary (samples, rate, range, "
        "saturated samples) and write a PNG figure of the channels.",
    )
    p.add_argument("shot", help="shot directory")
    p.add_argument("-o", "--figure", help="figure file (default SHOT/overview.png)")
    p.add_argument("--no-figure", action="store_true", help="summary only")
    p.set_defaults(func=run)


def summary(shot: Shot) -> pd.DataFrame:
    """One row per channel, in file units."""
    rows = []
    for ch in shot.channels.values():
        factor = CHANNEL_KINDS[ch.kind][2]
        v = ch.values / factor
        dt = np.diff(ch.t_s)
        gaps = int(np.sum(dt > 1.5 * np.median(dt))) if dt.size else 0
        rows.append(
            {
                "channel": ch.name,
                "kind": ch.kind,
                "unit": CHANNEL_KINDS[ch.kind][1],
                "samples": ch.t_s.shape[0],
                "rate_hz": round(ch.rate_hz, 1),
                "t_first_s": ch.t_s[0],
                "t_last_s": ch.t_s[-1],
                "min": v.min(),
                "max": v.max(),
                "mean": v.mean(),
                "saturated": int(ch.saturated().sum()),
                "gaps": gaps,
            }
        )
    return pd.DataFrame(rows)


def run(args: argparse.Namespace) -> int:
    """Read, summarise, plot."""
    shot = read_shot(args.shot)
    m = shot.meta
    lo, hi = shot.time_span_s
    print(
        f"shot {m.shot_id} ({m.source}), layout {m.layout.name} ({m.layout.n_taps} taps), "
        f"{lo:.4f}-{hi:.4f} s"
    )
    if m.simulation:
        print(
            f"simulated: seed {m.simulation.get('seed')}, pressure truth "
            f"{m.simulation.get('pressure_truth')}"
        )
    with pd.option_context(
        "display.width", 160, "display.max_columns", 20, "display.float_format", "{:.6g}".format
    ):
        print(summary(shot).to_string(index=False))
    if shot.radar is not None:
        r = shot.radar
        speed = np.linalg.norm(r.velocity_m_s, axis=1)
        print(
            f"radar: {r.t_s.shape[0]} fixes at {1 / np.median(np.diff(r.t_s)):.1f} Hz, "
            f"speed {speed.max():.1f} -> {speed.min():.1f} m/s"
        )
    if shot.truth is not None:
        tr = shot.truth.table
        line = f"truth: Mach {tr['mach'].iloc[0]:.3f} -> {tr['mach'].iloc[-1]:.3f}"
        if "alpha_t_deg" in tr:
            line += f", alpha_t {tr['alpha_t_deg'].min():.1f}-{tr['alpha_t_deg'].max():.1f} deg"
        print(line)
    if shot.truth_taps is not None:
        tt = shot.truth_taps
        print(
            "true tap calibration: "
            + ", ".join(
                f"{t} s={s:.4f} b={b:.0f} Pa"
                for t, s, b in zip(tt.tap_ids, tt.scale, tt.bias_pa, strict=True)
            )
        )
    if not args.no_figure:
        from cevkf.plots import plot_shot

        fig = Path(args.figure) if args.figure else Path(args.shot) / "overview.png"
        plot_shot(shot, fig)
        print(f"figure: {fig}")
    return 0
