#!/usr/bin/env python3
"""Pressure-model error: batch and smoother with and without calibration and consider.

    python tools/model_error.py [--seeds 3] [--duration 1.0] [--truths table,newtonian,fads,shifted]
                                [--database default] [--record-start S] [--rate HZ] [--workers 2]
                                [--modes cal+consider,cal,consider,exact] [--model-error-pct 2]
                                [--shapes 0,3] [--estimators batch,smoother]

For every pressure truth and seed, simulates a default full-rate 9-tap shot and
runs ``cevkf batch`` (minvar) and ``cevkf smooth`` (EKF) through the same code
as the command line, in the four modes of ``--no-model-cal`` x ``--no-consider``:

- ``cal+consider`` (the default): the FADS epsilon estimated with the calibration,
  kept if the correction is significant; what is not estimated is considered;
- ``cal``: calibrated, the covariances as if the model were exact;
- ``consider``: the table as it is, the database's uncertainty as consider covariance;
- ``exact``: the table as it is, taken as exact.

Prints per (truth, estimator, mode) the RMS error of Mach, alpha, beta over every
instant of every seed, the fraction of instants with the truth within +-3 sigma
(Mach, alpha, beta), the mean calibration NEES (2n = 18 when consistent; its 99 %
bound is printed), the mean correction chi-square and how often calibration was
kept, the RMS factor against ``--reference`` (default ``exact``), the worst draw's
coverage (the least of M, alpha, beta) and the share of draws whose alpha and beta
RMS are no larger than the reference's on the same draw, and the largest
per-draw factor of those RMS over the reference's; the fraction within +-1 sigma
(0.683 when calibrated: far above it, sigma wider than the error) and the mean
NEES of (M, alpha, beta) (3 when calibrated). ``--radar`` lists every draw's
Mach against the radar (the check's z) beside its Mach coverage; ``--conflicts``
every draw's largest prior-data conflict of the model estimates (the jobs warn
beyond 5 sigma) beside its worst coverage. Then, per truth, the
estimated epsilon at each knot against the simulator's (``--no-eps-table`` omits it).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

MODES = {
    "cal+consider": (True, True),
    "cal": (True, False),
    "consider": (False, True),
    "exact": (False, False),
}


def run_one(truth: str, seed: int, args: argparse.Namespace) -> list[dict[str, Any]]:
    """Both estimators in every mode on one simulated shot."""
    from cevkf.core.newtonian import fads_epsilon
    from cevkf.estimators.batch import EstimationWarning
    from cevkf.layouts import load_layout
    from cevkf.pipeline.evaluation.scoring import score_batch, score_smoother
    from cevkf.pipeline.models.model_error import OUTCOME_CALIBRATED, ModelErrorOptions
    from cevkf.pipeline.offline.batch_job import run_batch
    from cevkf.pipeline.offline.smooth_job import run_smooth
    from cevkf.sim.config import SimConfig
    from cevkf.sim.simulate import simulate_shot

    warnings.simplefilter("ignore", EstimationWarning)
    cfg = SimConfig()
    tel = cfg.telemetry
    tel = dataclasses.replace(
        tel,
        duration_s=args.duration,
        record_start_s=tel.record_start_s if args.record_start is None else args.record_start,
        frame_rate_hz=tel.frame_rate_hz if args.rate is None else args.rate,
    )
    pc = dataclasses.replace(cfg.pressure, static_error=not args.no_static_error,
                             model_error_pct_cp_max=args.model_error_pct)  # fmt: skip
    cfg = dataclasses.replace(cfg, telemetry=tel, pressure=pc)
    shot = simulate_shot(load_layout("9tap"), cfg, seed, pressure_truth=truth).shot
    rows = []
    shapes = [int(k) for k in args.shapes.split(",")]
    for mode in args.modes.split(","):
        cal, cons = MODES[mode]
        for k in shapes if cal or cons else shapes[:1]:
            # Without model states the shape count changes nothing: "exact" runs once.
            label = mode if len(shapes) == 1 or not (cal or cons) else f"{mode}:K{k}"
            opt = ModelErrorOptions(calibrate=cal, consider=cons, shapes=k)
            for est in args.estimators.split(","):
                if args.runs and f"{est}:{mode}" not in args.runs.split(","):
                    continue
                if est == "batch":
                    b = run_batch(shot, database=args.database, model_error=opt)
                    sc = score_batch(b, shot)
                    mc = b.model_calibration
                    radar = b.consistency.get("radar_mach")
                else:
                    s = run_smooth(shot, database=args.database, model_error=opt)
                    sc = score_smoother(s, shot)
                    mc = s.model_calibration
                    radar = s.consistency.get("radar_mach")
                row = _row(truth, seed, est, label, sc.flight, sc.calibration_nees, mc,
                           OUTCOME_CALIBRATED, fads_epsilon)  # fmt: skip
                row["radar_z"] = float("nan") if radar is None else float(radar["z"])
                rows.append(row)
    return rows


def _row(truth, seed, est, mode, sc, cal_nees, mc, calibrated, fads_epsilon):  # type: ignore[no-untyped-def]
    out = {
        "truth": truth,
        "seed": seed,
        "estimator": est,
        "mode": mode,
        "rms": sc.rms,  # pooled over seeds below
        "in3": sc.within_3sigma,
        "in1": sc.within_1sigma,
        "nees": sc.mean_nees,
        "cal_nees": cal_nees,
        "chi2": np.nan if mc is None else mc.chi2,
        "kept": mc is not None and mc.outcome == calibrated,
        # The largest prior-data conflict of the model estimates (a warning beyond 5).
        "conflict": float(np.max(mc.conflict_sigmas(), initial=0.0)) if mc is not None else 0.0,
        "eps": None,
    }
    if mc is not None and mc.names and mode.startswith("cal+consider"):
        from cevkf.pressure import SHIFTED_TRUTH_KAPPA

        # The simulator's value of each parameter: epsilon at a knot, or the shift (NaN Mach).
        knot = np.isfinite(mc.mach)
        true = np.zeros_like(mc.estimate)
        if truth == "fads":
            true[knot] = fads_epsilon(mc.mach[knot])[0]
        if truth == "shifted":
            true[~knot] = SHIFTED_TRUTH_KAPPA
        out["eps"] = (mc.mach, mc.estimate, mc.sigma, true)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--record-start", type=float, default=None, help="default: the simulator's")
    ap.add_argument("--rate", type=float, default=None,
                    help="telemetry frame rate (Hz); default: the simulator's")  # fmt: skip
    ap.add_argument(
        "--truths",
        default="table,newtonian,fads,shifted",
        help="comma-separated; also perturbed (random form, --model-error-pct)",
    )
    ap.add_argument("--database", default="default")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--model-error-pct", type=float, default=2.0,
                    help="size of the perturbed truth's departure (%% of Cp_max)")  # fmt: skip
    ap.add_argument("--modes", default=",".join(MODES),
                    help="comma-separated subset of " + ", ".join(MODES))  # fmt: skip
    ap.add_argument(
        "--shapes",
        default="4",
        help="comma-separated model-error shape counts (--model-shapes) to compare",
    )
    ap.add_argument(
        "--reference",
        default="exact",
        help="mode the RMS factor and the per-draw comparison are against "
        "(consider: the table taken as exact, its uncertainty considered)",
    )
    ap.add_argument("--estimators", default="batch,smoother", help="batch, smoother or both")
    ap.add_argument("--no-eps-table", action="store_true", help="omit the per-parameter table")
    ap.add_argument("--radar", action="store_true",
                    help="also list every draw's Mach against the radar (cevkf.pipeline.quality."
                    "radar_check: z of the mean difference, a warning beyond 3) beside its Mach "
                    "coverage")  # fmt: skip
    ap.add_argument("--conflicts", action="store_true",
                    help="also list every draw's largest prior-data conflict of the model "
                    "estimates (ModelCalibration.conflict_sigmas: a warning beyond 5) beside "
                    "its worst 3-sigma coverage")  # fmt: skip
    ap.add_argument(
        "--runs",
        default="",
        help="only these estimator:mode pairs (e.g. smoother:consider); default all",
    )
    ap.add_argument("--no-static-error", action="store_true",
                    help="simulate without the transducers' static error curve (white noise of "
                    "the layout's sigma, 1379 Pa)")  # fmt: skip
    args = ap.parse_args(argv)
    from cevkf.pipeline.models.model_error import PRIOR_CONFLICT_SIGMAS
    from cevkf.pipeline.quality.metrics import chi2_ppf, pooled_rms

    seeds = range(args.first_seed, args.first_seed + args.seeds)
    jobs = [(t, s) for t in args.truths.split(",") for s in seeds]
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(run_one, *zip(*jobs, strict=True), [args] * len(jobs)))
    rows = [r for res in results for r in res]
    bound = float(chi2_ppf(0.99, 18))
    print(f"{args.seeds} seeds x {args.duration:g} s, 9 taps, database {args.database}, "
          f"static error {'off' if args.no_static_error else 'on'}; perturbed departure "
          f"{args.model_error_pct:g} % of Cp_max; "
          f"calibration NEES 99 % bound {bound:.1f} (18 dof)")  # fmt: skip
    head = (f"{'truth':<10}{'estimator':<10}{'mode':<14}{'M rms':>8}{'a rms':>8}{'b rms':>8}"
            f"{'M in3':>7}{'a in3':>7}{'b in3':>7}{'calNEES':>9}{'chi2':>8}{'kept':>6}"
            f"{'a x':>6}{'b x':>6}{'worst':>7}{'wins':>6}{'max/ref':>8}"
            f"{'M in1':>7}{'a in1':>7}{'b in1':>7}{'NEES':>7}")  # fmt: skip
    print(head)
    print("-" * len(head))
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        groups[(r["truth"], r["estimator"], r["mode"])].append(r)
    for (truth, est, mode), rs in groups.items():
        rms = pooled_rms([r["rms"] for r in rs])
        exact = groups.get((truth, est, args.reference))
        ref = pooled_rms([r["rms"] for r in exact]) if exact else np.full(3, np.nan)
        # The worst draw's coverage (the least of M, alpha, beta), and the share of draws
        # whose alpha and beta RMS are no larger than the reference mode's on that draw.
        worst = min(float(np.min(r["in3"])) for r in rs)
        by_seed = {r["seed"]: r["rms"] for r in exact} if exact else {}
        wins = [bool(np.all(r["rms"][1:] <= by_seed[r["seed"]][1:] * (1 + 1e-12)))
                for r in rs if r["seed"] in by_seed]  # fmt: skip
        win = float(np.mean(wins)) if wins else float("nan")
        # The largest per-draw factor of the alpha/beta RMS over the reference's.
        ratios = [float(np.max(r["rms"][1:] / by_seed[r["seed"]][1:]))
                  for r in rs if r["seed"] in by_seed]  # fmt: skip
        worst_ratio = max(ratios) if ratios else float("nan")
        in3 = np.mean([r["in3"] for r in rs], axis=0)
        in1 = np.mean([r["in1"] for r in rs], axis=0)
        flight_nees = np.mean([r["nees"] for r in rs])
        nees = np.mean([r["cal_nees"] for r in rs])
        chi2 = np.nanmean([r["chi2"] for r in rs]) if mode.startswith("cal") else np.nan
        kept = sum(r["kept"] for r in rs)
        gain = ref / rms
        print(f"{truth:<10}{est:<10}{mode:<14}{rms[0]:8.4f}{np.degrees(rms[1]):8.3f}"
              f"{np.degrees(rms[2]):8.3f}{in3[0]:7.3f}{in3[1]:7.3f}{in3[2]:7.3f}{nees:9.1f}"
              f"{chi2:8.1f}{kept:>4}/{len(rs)}{gain[1]:6.2f}{gain[2]:6.2f}{worst:7.3f}"
              f"{win:6.2f}{worst_ratio:8.2f}{in1[0]:7.3f}{in1[1]:7.3f}{in1[2]:7.3f}"
              f"{flight_nees:7.2f}")  # fmt: skip
    if args.radar:
        print("\nper draw: Mach against the radar (z; |z| > 3 is a warning) and within 3 sigma:")
        print(f"{'truth':<10}{'estimator':<10}{'mode':<14}{'seed':>5}{'radar z':>9}{'M in3':>7}")
        for r in rows:
            flag = "  WARNED" if abs(r["radar_z"]) > 3.0 else ""
            print(f"{r['truth']:<10}{r['estimator']:<10}{r['mode']:<14}{r['seed']:>5}"
                  f"{r['radar_z']:9.2f}{r['in3'][0]:7.3f}{flag}")  # fmt: skip
    if args.conflicts:
        print(
            "\nper draw: the model estimates' largest prior-data conflict (sigmas; beyond "
            f"{PRIOR_CONFLICT_SIGMAS:g} a warning) and the draw's worst 3-sigma coverage:"
        )
        print(f"{'truth':<10}{'estimator':<10}{'mode':<14}{'seed':>5}{'conflict':>9}{'worst':>7}")
        for r in rows:
            flag = "  WARNED" if r["conflict"] > PRIOR_CONFLICT_SIGMAS else ""
            print(f"{r['truth']:<10}{r['estimator']:<10}{r['mode']:<14}{r['seed']:>5}"
                  f"{r['conflict']:9.2f}{float(np.min(r['in3'])):7.3f}{flag}")  # fmt: skip
    if args.no_eps_table:
        return 0
    print("\nepsilon at the knots and the stagnation shift kappa (cal+consider; estimate +- sigma,"
          " simulator's value, |z|):")  # fmt: skip
    for r in rows:
        if r["eps"] is None:
            continue
        mach, est, sig, true = r["eps"]
        z = np.abs(est - true) / sig
        cells = "  ".join(
            f"{f'M{m:.2f}' if np.isfinite(m) else 'kappa'} {e:+.4f}+-{s:.4f} ({t:+.4f}, {q:.1f})"
            for m, e, s, t, q in zip(mach, est, sig, true, z, strict=True)
        )
        print(f"{r['truth']:<10}{r['estimator']:<10}seed {r['seed']}: {cells}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
