#!/usr/bin/env python3
"""NEES and NIS of the streaming estimators over Monte Carlo shots, against their chi-square bounds.

    python tools/stream_consistency.py [--runs 50] [--duration 0.3] [--layout 9tap]
                                       [--truth table] [--method ekf] [--no-imu] [--jobs 2]

Each run simulates a shot with its own seed (sensor noise, transducer
calibration, IMU errors) and launch conditions drawn around the defaults
(total angle of attack, wind clock angle, roll and pitch rates, Mach), then
filters and smooths it. Following Bar-Shalom, Li and Kirubarajan (2001,
s.5.4), at every epoch the NEES ``e^T P^-1 e`` of (M, alpha, beta) is averaged
over the N runs; for a consistent estimator N times that average is
chi-square with 3N degrees of freedom, so it lies within
``[chi2_3N(0.025), chi2_3N(0.975)] / N`` at 95 % of the epochs. The same for
the NIS (each epoch's innovation chi-square over its degrees of freedom) and
for the calibration NEES (one value per run, chi-square with 2n dof).
Prints, for the filter and the smoother: the time-averaged NEES, the
fraction of epochs inside the 95 % band, and the bounds.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from scipy import stats

from cevkf.aerodb import bind, default_database
from cevkf.estimators.batch import EstimationWarning
from cevkf.estimators.sequential import flight_estimate, smooth
from cevkf.layouts import load_layout
from cevkf.pipeline.ambient import shot_atmosphere
from cevkf.pipeline.batch_job import build_prior
from cevkf.pipeline.metrics import calibration_nees, score_flight, truth_flight
from cevkf.pipeline.smooth_job import DEFAULT_ITERATIONS, filter_model
from cevkf.pipeline.stream_build import build_stream
from cevkf.sim.config import SimConfig
from cevkf.sim.simulate import simulate_shot


def launch_for(seed: int) -> SimConfig:
    """The default configuration with launch conditions drawn from the run's own seed."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1000,)))
    cfg = SimConfig()
    la = cfg.launch
    launch = dataclasses.replace(
        la,
        mach=float(la.mach + rng.uniform(-0.2, 0.2)),
        # Around the trim (the CG offset trims the wind at clock 90 deg): far from it the
        # model tumbles, past the BRIEF s.7 ranges and the gyros' range.
        alpha_t_deg=float(rng.uniform(12.0, 22.0)),
        wind_clock_deg=float(rng.uniform(70.0, 110.0)),
        roll_rate_deg_s=float(rng.uniform(1000.0, 1400.0)),
        pitch_rate_deg_s=float(rng.uniform(0.0, 600.0)),
        yaw_rate_deg_s=float(rng.uniform(-500.0, 0.0)),
    )
    return dataclasses.replace(cfg, launch=launch)


def one_run(job: tuple[int, argparse.Namespace]) -> dict[str, np.ndarray | float]:
    seed, args = job
    warnings.simplefilter("ignore", EstimationWarning)
    cfg = launch_for(seed)
    tel = dataclasses.replace(cfg.telemetry, duration_s=args.duration,
                              record_start_s=args.record_start)  # fmt: skip
    layout = load_layout(args.layout)
    shot = simulate_shot(layout, dataclasses.replace(cfg, telemetry=tel), seed,
                         pressure_truth=args.truth).shot  # fmt: skip
    atm = shot_atmosphere(shot)
    sb = build_stream(shot, atm)
    prior, _ = build_prior(shot, sb.instants, atm, {})
    model = filter_model(bind(default_database(), layout), shot, sb, imu=not args.no_imu)
    iters = DEFAULT_ITERATIONS[model.state.kind] if args.method == "ekf" else 1
    filt, sm = smooth(model, sb.stream, prior, method=args.method, iterations=iters)
    truth = truth_flight(shot, sb.stream.epoch_t_s)
    fe = flight_estimate(model.state, sb.stream, filt.x, filt.lead_covariances())
    se = flight_estimate(model.state, sb.stream, sm.x, sm.p_lead)
    cal = model.state.cal
    tt = shot.truth_taps
    assert tt is not None
    m = filt.epoch_m.astype(float)
    return {
        "nees_filter": score_flight(fe.x, fe.cov, truth).nees,
        "nees_smoother": score_flight(se.x, se.cov, truth).nees,
        "nis": filt.epoch_nis,
        "nis_dof": m,
        "cal_filter": calibration_nees(
            filt.x[-1, cal:], filt.calibration_covariance(-1), tt.scale, tt.bias_pa
        ),
        "cal_smoother": calibration_nees(
            sm.x[0, cal:], sm.p_first[cal:, cal:], tt.scale, tt.bias_pa
        ),
        "n_cal": 2 * layout.n_taps,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--duration", type=float, default=0.3, help="record length (s)")
    ap.add_argument("--record-start", type=float, default=0.05)
    ap.add_argument("--layout", default="9tap")
    ap.add_argument("--truth", default="table", choices=["table", "newtonian", "fads"])
    ap.add_argument("--method", default="ekf", choices=["ekf", "ukf"])
    ap.add_argument("--no-imu", action="store_true", help="pressure-only process model")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    args = ap.parse_args(argv)
    jobs = [(args.first_seed + i, args) for i in range(args.runs)]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        runs = list(pool.map(one_run, jobs))
    n = len(runs)
    kk = min(r["nees_filter"].shape[0] for r in runs)  # type: ignore[union-attr]
    lo3 = stats.chi2.ppf(0.025, 3 * n) / n
    hi3 = stats.chi2.ppf(0.975, 3 * n) / n
    print(
        f"{n} runs, {args.layout}, truth {args.truth}, {args.method}, "
        f"{'pressure-only' if args.no_imu else 'IMU-aided'}, {args.duration:g} s records, "
        f"{kk} epochs"
    )
    print(f"{'quantity':<28}{'mean':>8}{'expected':>10}{'95% band':>20}{'epochs in band':>16}")
    for label in ("filter", "smoother"):
        avg = np.mean([r[f"nees_{label}"][:kk] for r in runs], axis=0)  # type: ignore[index]
        inside = float(np.mean((avg >= lo3) & (avg <= hi3)))
        print(
            f"{'NEES (M, a, b), ' + label:<28}{float(np.mean(avg)):>8.3f}{3:>10}"
            f"{f'[{lo3:.3f}, {hi3:.3f}]':>20}{inside:>16.3f}"
        )
    # NIS per epoch, normalised by its dof: sum over runs is chi-square(sum of dof).
    nis = np.array([r["nis"][:kk] for r in runs])  # type: ignore[index]
    dof = np.array([r["nis_dof"][:kk] for r in runs])  # type: ignore[index]
    tot_dof = dof.sum(axis=0)
    ok = tot_dof > 0
    ratio = nis.sum(axis=0)[ok] / tot_dof[ok]
    lo = stats.chi2.ppf(0.025, tot_dof[ok]) / tot_dof[ok]
    hi = stats.chi2.ppf(0.975, tot_dof[ok]) / tot_dof[ok]
    inside = float(np.mean((ratio >= lo) & (ratio <= hi)))
    print(
        f"{'NIS / dof, filter':<28}{float(np.mean(ratio)):>8.3f}{1:>10}"
        f"{f'[{np.median(lo):.3f}, {np.median(hi):.3f}]':>20}{inside:>16.3f}"
    )
    n_cal = int(runs[0]["n_cal"])  # type: ignore[arg-type]
    clo = stats.chi2.ppf(0.025, n_cal * n) / n
    chi = stats.chi2.ppf(0.975, n_cal * n) / n
    for label in ("filter", "smoother"):
        cal = np.array([r[f"cal_{label}"] for r in runs], dtype=float)
        print(
            f"{'calibration NEES, ' + label:<28}{float(np.mean(cal)):>8.2f}{n_cal:>10}"
            f"{f'[{clo:.2f}, {chi:.2f}]':>20}{'(runs ' + str(n) + ')':>16}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
