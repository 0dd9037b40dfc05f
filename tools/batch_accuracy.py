#!/usr/bin/env python3
"""Accuracy of the batch estimators on simulated shots (in the spirit of thesis tables 6.2-6.4).

    python tools/batch_accuracy.py [--seeds 3] [--duration 0.5] [--rate 11500]

For the 9- and 5-tap layouts, with true tap pressures from the estimators' own
table (``table``: no model error) and from the FADS epsilon-Newtonian model
(``fads``, the default truth: model error as in flight), and the simulator's
default sensor errors, runs

- ``ls-fixed``: per-instant least squares with the calibration held at its prior,
- ``ls``: least squares with global scale and bias (eq. 6.9, no a priori),
- ``minvar``: minimum variance with a priori (eqs. 6.10-6.16),

and prints, over all instants of all seeds: RMS error of Mach (relative), alpha
and beta against truth; RMS scale and bias errors against the true calibration;
the fraction of instants (and of taps) whose truth lies within +-3 sigma;
iterations and whether every run converged.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings

import numpy as np

from cevkf.errors import NotConvergedError
from cevkf.estimators.batch import BatchOptions, EstimationWarning
from cevkf.layouts import load_layout
from cevkf.pipeline.offline.batch_job import run_batch
from cevkf.progress import Task, progress
from cevkf.sim.config import SimConfig
from cevkf.sim.simulate import simulate_shot

METHODS = (("ls-fixed", "ls", False), ("ls", "ls", True), ("minvar", "minvar", True))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=0.5)
    ap.add_argument("--rate", type=float, default=11500.0)
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    args = ap.parse_args(argv)
    cfg = SimConfig()
    cfg = dataclasses.replace(
        cfg,
        telemetry=dataclasses.replace(
            cfg.telemetry, duration_s=args.duration, frame_rate_hz=args.rate
        ),
    )
    warnings.simplefilter("ignore", EstimationWarning)
    head = (
        f"{'layout':<6}{'truth':<7}{'method':<10}{'M rel %':>8}{'a deg':>7}{'b deg':>7}"
        f"{'s err':>8}{'b err Pa':>9}{'M 3s':>6}{'a 3s':>6}{'b 3s':>6}{'s 3s':>6}"
        f"{'b 3s':>6}{'iter':>6}{'conv':>6}"
    )
    print(
        f"{args.seeds} seeds x {args.duration:g} s at {args.rate:g} Hz per case; "
        "3s = fraction within +-3 sigma"
    )
    print(head)
    n_work = 2 * 2 * args.seeds * (1 + len(METHODS))
    with progress("batch accuracy", total=n_work, quiet=args.quiet) as task:
        _cases(args, cfg, task)
    return 0


def _cases(args: argparse.Namespace, cfg: SimConfig, task: Task) -> None:
    for layout_name in ("9tap", "5tap"):
        layout = load_layout(layout_name)
        for truth in ("table", "fads"):
            shots = []
            for seed in range(args.seeds):
                task.update(description=f"simulating {layout_name} {truth} seed {seed}")
                shots.append(simulate_shot(layout, cfg, seed, pressure_truth=truth).shot)
                task.update(advance=1)
            for label, method, sb in METHODS:
                ex, z, es, eb, zs, zb, its, conv = [], [], [], [], [], [], [], True
                for shot in shots:
                    task.update(description=f"{label} on {layout_name} {truth}")
                    task.update(advance=1)
                    try:
                        run = run_batch(
                            shot, method=method, scale_bias=sb, options=BatchOptions(max_iter=60)
                        )
                    except NotConvergedError:  # singular normal equations (ls, short record)
                        conv = False
                        continue
                    sol, data = run.solution, run.data
                    tr = shot.truth
                    assert tr is not None and shot.truth_taps is not None
                    xt = np.column_stack(
                        [
                            np.interp(data.t_s, tr.t_s, v)
                            for v in (tr.mach, tr.alpha_rad, tr.beta_rad)
                        ]
                    )
                    ok = sol.valid
                    e = (sol.x - xt)[ok]
                    e[:, 0] /= xt[ok, 0]
                    ex.append(e)
                    z.append(np.abs(sol.x - xt)[ok] / sol.x_sigma[ok])
                    n = layout.n_taps
                    es.append(sol.scale - shot.truth_taps.scale)
                    eb.append(sol.bias_pa - shot.truth_taps.bias_pa)
                    gs = sol.g_sigma
                    if sb:
                        zs.append(np.abs(es[-1]) / gs[:n])
                        zb.append(np.abs(eb[-1]) / gs[n:])
                    its.append(sol.iterations)
                    conv &= sol.converged
                if not ex:
                    print(f"{layout_name:<6}{truth:<7}{label:<10}  singular normal equations")
                    continue
                e_all = np.concatenate(ex)
                z_all = np.concatenate(z)
                rms = np.sqrt(np.mean(e_all**2, axis=0))
                within = np.mean(z_all < 3.0, axis=0)
                s_rms = np.sqrt(np.mean(np.concatenate(es) ** 2))
                b_rms = np.sqrt(np.mean(np.concatenate(eb) ** 2))
                zs_f = f"{np.mean(np.concatenate(zs) < 3):6.2f}" if zs else f"{'-':>6}"
                zb_f = f"{np.mean(np.concatenate(zb) < 3):6.2f}" if zb else f"{'-':>6}"
                print(
                    f"{layout_name:<6}{truth:<7}{label:<10}{100 * rms[0]:8.3f}"
                    f"{np.degrees(rms[1]):7.2f}{np.degrees(rms[2]):7.2f}{s_rms:8.4f}"
                    f"{b_rms:9.0f}{within[0]:6.2f}{within[1]:6.2f}{within[2]:6.2f}"
                    f"{zs_f}{zb_f}{np.mean(its):6.0f}{'yes' if conv else 'NO':>6}"
                )


if __name__ == "__main__":
    sys.exit(main())
