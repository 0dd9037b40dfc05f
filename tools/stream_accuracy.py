#!/usr/bin/env python3
"""Accuracy of batch, filter and smoother, pressure-only and IMU-aided, on simulated shots.

    python tools/stream_accuracy.py [--seeds 3] [--duration 1.0] [--record-start 0.05]
                                    [--layouts 9tap,5tap] [--truths table,fads] [--ukf]

For every layout and pressure truth (``table``: the estimators' own table, no
model error; ``fads``: the simulator's default, with model error) and every
seed, simulates a full-rate shot with the default sensors and runs, with the
same a priori and pressure model:

- ``batch``: minimum variance with a priori (thesis ch. 6);
- ``ncr filter`` / ``ncr smoother``: pressure-only EKF (nearly-constant rate)
  and its iterated RTS smoother;
- ``imu filter`` / ``imu smoother``: IMU-aided EKF and RTS smoother
  (and the UKF pair with ``--ukf``).

Prints per row the RMS error of Mach, alpha, beta over all epochs of all
seeds, the fraction within +-3 sigma, the mean NEES of (M, alpha, beta)
(3 when consistent), the mean calibration NEES (2n when consistent), the
time per shot, and the smoothers' improvement factors over batch.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
import warnings
from collections import defaultdict

import numpy as np

from cevkf.aerodb import bind, default_database
from cevkf.estimators.batch import EstimationWarning, solve_batch
from cevkf.estimators.sequential import flight_estimate, smooth
from cevkf.layouts import load_layout
from cevkf.pipeline.inputs.ambient import shot_atmosphere
from cevkf.pipeline.inputs.stream_build import build_stream
from cevkf.pipeline.models.filter_setup import filter_model
from cevkf.pipeline.models.priors import build_prior
from cevkf.pipeline.offline.smooth_job import DEFAULT_ITERATIONS
from cevkf.pipeline.quality.metrics import calibration_nees, score_flight, truth_flight
from cevkf.sim.config import SimConfig
from cevkf.sim.simulate import simulate_shot


def run_one(layout_name: str, truth: str, seed: int, args: argparse.Namespace) -> dict[str, dict]:
    """All estimators on one simulated shot: {estimator: scores}."""
    cfg = SimConfig()
    tel = dataclasses.replace(
        cfg.telemetry, duration_s=args.duration, record_start_s=args.record_start
    )
    layout = load_layout(layout_name)
    shot = simulate_shot(layout, dataclasses.replace(cfg, telemetry=tel), seed,
                         pressure_truth=truth).shot  # fmt: skip
    atm = shot_atmosphere(shot)
    sb = build_stream(shot, atm)
    prior, _ = build_prior(shot, sb.instants, atm, {})
    pressure = bind(default_database(), layout)
    t_true = truth_flight(shot, sb.stream.epoch_t_s)
    tt = shot.truth_taps
    assert tt is not None
    out: dict[str, dict] = {}
    t0 = time.perf_counter()
    sol = solve_batch(pressure, sb.instants, method="minvar", prior=prior)
    sc = score_flight(sol.x, sol.x_cov, t_true)
    out["batch"] = {
        "score": sc,
        "cal_nees": calibration_nees(sol.g, sol.g_cov, tt.scale, tt.bias_pa),
        "time": time.perf_counter() - t0,
    }
    variants = [("ncr", False, "ekf"), ("imu", True, "ekf")]
    if args.ukf:
        variants.append(("imu", True, "ukf"))
    for label, imu, method in variants:
        model = filter_model(pressure, shot, sb, imu=imu)
        iters = DEFAULT_ITERATIONS[model.state.kind] if method == "ekf" else 1
        t0 = time.perf_counter()
        filt, sm = smooth(model, sb.stream, prior, method=method, iterations=iters)
        dt = time.perf_counter() - t0
        cal = model.state.cal
        name = f"{label} {method}"
        fe = flight_estimate(model.state, sb.stream, filt.x, filt.lead_covariances())
        # The causal filter starts uninformed: score it after its first 1 %.
        out[f"{name} filter"] = {
            "score": score_flight(fe.x, fe.cov, t_true, skip=sb.stream.n_epochs // 100),
            "cal_nees": calibration_nees(
                filt.x[-1, cal:], filt.calibration_covariance(-1), tt.scale, tt.bias_pa
            ),
            "time": filt.timing_s,
        }
        se = flight_estimate(model.state, sb.stream, sm.x, sm.p_lead)
        out[f"{name} smoother"] = {
            "score": score_flight(se.x, se.cov, t_true),
            "cal_nees": calibration_nees(
                sm.x[0, cal:], sm.p_first[cal:, cal:], tt.scale, tt.bias_pa
            ),
            "time": dt,
        }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=1.0, help="record length (s)")
    ap.add_argument("--record-start", type=float, default=0.05, help="s after muzzle exit")
    ap.add_argument("--layouts", default="9tap,5tap")
    ap.add_argument("--truths", default="table,fads")
    ap.add_argument("--ukf", action="store_true", help="also run the UKF and its smoother")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", EstimationWarning)
    print(
        f"{args.seeds} seeds, {args.duration:g} s records from {args.record_start:g} s after "
        "muzzle exit, full rate, default sensors"
    )
    head = (
        f"{'layout':<6} {'truth':<6} {'estimator':<18}{'M rms':>8}{'a deg':>8}{'b deg':>8}"
        f"{'M 3s':>7}{'a 3s':>7}{'b 3s':>7}{'NEES':>7}{'cal NEES':>10}{'s/shot':>8}"
    )
    for layout_name in args.layouts.split(","):
        for truth in args.truths.split(","):
            rows: dict[str, list[dict]] = defaultdict(list)
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                for k, v in run_one(layout_name, truth, seed, args).items():
                    rows[k].append(v)
            n = load_layout(layout_name).n_taps
            print()
            print(head)
            rms = {}
            for name, runs in rows.items():
                sq = np.mean([r["score"].rms ** 2 for r in runs], axis=0)
                r = np.sqrt(sq)
                cov = np.mean([r_["score"].within_3sigma for r_ in runs], axis=0)
                nees = np.mean([r_["score"].mean_nees for r_ in runs])
                cal = np.mean([r_["cal_nees"] for r_ in runs])
                t = np.mean([r_["time"] for r_ in runs])
                rms[name] = r
                print(
                    f"{layout_name:<6} {truth:<6} {name:<18}{r[0]:>8.4f}{np.degrees(r[1]):>8.4f}"
                    f"{np.degrees(r[2]):>8.4f}{cov[0]:>7.3f}{cov[1]:>7.3f}{cov[2]:>7.3f}"
                    f"{nees:>7.2f}{cal:>10.1f}{t:>8.2f}"
                )
            print(f"  (consistent: NEES 3, calibration NEES {2 * n})")
            for name in rms:
                if name.endswith("smoother"):
                    f = rms["batch"] / rms[name]
                    print(f"  {name}: alpha {f[1]:.1f}x, beta {f[2]:.1f}x better than batch")
    return 0


if __name__ == "__main__":
    sys.exit(main())
