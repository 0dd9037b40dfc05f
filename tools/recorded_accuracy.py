#!/usr/bin/env python3
"""Issue 11's acceptance figures: the recorded-shot pipeline on simulated shots.

    python tools/recorded_accuracy.py [--seeds 3] [--rate 2300] [--layout 9tap]
                                      [--mach-edges 0.9,1.1] [-q]

For every seed, simulates a default shot (``fads`` pressure truth, default
sensors, the default 0.5 s record at ``--rate`` Hz telemetry) and prints:

1. **Flight angles**: RMS error of alpha and beta against truth and the
   median reported sigma, for the IMU/radar path (``cevkf angles``, both psi0
   criteria), the batch estimator (minimum variance) and the IMU-aided EKF
   smoother (``cevkf batch`` / ``cevkf smooth`` with their defaults).
2. **Coefficients in the form of thesis table 3.1**: CN_alpha, Cm_alpha and
   CA0 per Mach band (``--mach-edges``), from the IMU/radar path (its flight
   with ``cevkf coefficients``' 5 ms running mean, radar dynamic pressure),
   from the pressure path (the batch estimate's flight, dynamic pressure from
   its Mach), and the simulator's truth (its tables averaged over the band's
   true Mach), with the percent differences from truth; mean and spread over
   the seeds.
3. **Saturation repair**: the pitch and yaw gyros clipped at 85 % of their
   peak, preprocessed with and without the parabola repair, against the
   unclipped channel preprocessed alike: RMS and max error over the clipped
   spans, next to the depth the rail cut off.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings
from typing import Any

import numpy as np
from scipy.interpolate import PchipInterpolator

from cevkf.layouts import load_layout
from cevkf.pipeline.offline.batch_job import run_batch
from cevkf.pipeline.offline.smooth_job import run_smooth
from cevkf.pipeline.recorded.coefficients import Flight, aero_coefficients, flight_from_angles
from cevkf.pipeline.recorded.imu_angles import AnglesOptions, imu_radar_angles
from cevkf.pipeline.recorded.preprocess import PreprocessOptions, preprocess_shot
from cevkf.progress import track
from cevkf.shot.model import Shot
from cevkf.sim.config import SimConfig
from cevkf.sim.simulate import simulate_shot


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


def _angle_errors(shot: Shot, t: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    assert shot.truth is not None
    tr = shot.truth.table
    ea = np.degrees(a) - np.interp(t, tr["t_s"], tr["alpha_deg"])
    eb = np.degrees(b) - np.interp(t, tr["t_s"], tr["beta_deg"])
    return _rms(ea), _rms(eb)


KEYS = ("cn_alpha_per_rad", "cm_alpha_per_rad", "ca0")


def _band_label(mach: float, edges: tuple[float, ...]) -> str:
    pts = [0.0, *edges, np.inf]
    k = int(np.searchsorted(edges, mach, side="right"))
    lo, hi = pts[k], pts[k + 1]
    return f"M < {hi:g}" if k == 0 else (f"M > {lo:g}" if hi == np.inf else f"{lo:g}-{hi:g}")


def _truth_coefficients(shot: Shot, t_s: np.ndarray) -> dict[str, float]:
    """The simulator's tables averaged over the true Mach at the instants ``t_s``."""
    assert shot.truth is not None
    aero = shot.meta.simulation["config"]["aero"]
    m = np.asarray(aero["mach"], dtype=float)
    tr = shot.truth.table
    mach = np.interp(np.asarray(t_s), tr["t_s"], tr["mach"])
    return {
        "cn_alpha_per_rad": float(np.mean(PchipInterpolator(m, aero["cn_alpha_per_rad"])(mach))),
        "cm_alpha_per_rad": float(np.mean(PchipInterpolator(m, aero["cm_alpha_per_rad"])(mach))),
        "ca0": float(np.mean(PchipInterpolator(m, aero["ca0"])(mach))),
    }


def _repair(shot: Shot) -> list[tuple[str, float, float, float, float]]:
    chans = dict(shot.channels)
    for n in ("gy", "gz"):
        c = chans[n]
        x = 0.85 * float(np.abs(c.values).max())
        chans[n] = dataclasses.replace(c, values=np.clip(c.values, -x, x), range_lo=-x, range_hi=x)
    clipped = dataclasses.replace(shot, channels=chans)
    ref = preprocess_shot(shot, kinds=("gyro",))
    rep = preprocess_shot(clipped, kinds=("gyro",))
    rows = []
    for n in ("gy", "gz"):
        mask = rep.repaired[n]
        truth = np.interp(rep.t_s, ref.t_s, ref.values[n])
        err = np.degrees(rep.values[n] - truth)[mask]
        rail = 0.85 * float(np.abs(shot.channels[n].values).max())
        depth = np.degrees(np.abs(truth[mask]) - rail)
        rows.append(
            (n, float(mask.mean()), _rms(err), float(np.max(np.abs(err))), float(depth.max()))
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="shots (seeds 0..N-1) (default: 3)")
    ap.add_argument(
        "--rate", type=float, default=2300.0, help="telemetry frame rate, Hz (default: 2300)"
    )
    ap.add_argument("--layout", default="9tap", help="tap layout (default: 9tap)")
    ap.add_argument(
        "--mach-edges",
        type=lambda x: tuple(float(v) for v in x.split(",")) if x != "none" else (),
        default=(0.9, 1.1),
        help="Mach band edges of the regressions, or none (default: 0.9,1.1)",
    )
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    cfg = SimConfig()
    cfg = dataclasses.replace(
        cfg, telemetry=dataclasses.replace(cfg.telemetry, frame_rate_hz=args.rate)
    )
    layout = load_layout(args.layout)
    angle_rows: dict[str, list[tuple[float, float, float, float]]] = {}
    coef_rows: dict[str, list[dict[str, Any]]] = {"imu/radar": [], "pressure": [], "truth": []}
    repair_rows = []
    for seed in track(range(args.seeds), "seeds", quiet=args.quiet):
        shot = simulate_shot(layout, cfg, seed).shot
        for crit in ("torque", "force"):
            res = imu_radar_angles(shot, AnglesOptions(psi0=crit, seed=seed))
            ea, eb = _angle_errors(shot, res.t_s, res.alpha_rad, res.beta_rad)
            sig = np.degrees(np.median(res.sigma[:, 1:3], axis=0))
            angle_rows.setdefault(f"imu/radar ({crit})", []).append((ea, eb, sig[0], sig[1]))
        # the coefficients' IMU/radar flight: cevkf coefficients' default 5 ms running mean
        res = imu_radar_angles(
            shot, AnglesOptions(seed=seed), PreprocessOptions(running_mean_s=5e-3)
        )
        imu_flight = flight_from_angles(res)
        bat = run_batch(shot)
        sol = bat.solution
        v = sol.valid
        t = bat.data.t_s[v]
        ea, eb = _angle_errors(shot, t, sol.x[v, 1], sol.x[v, 2])
        sig = np.degrees(np.median(sol.x_sigma[v, 1:3], axis=0))
        angle_rows.setdefault("batch minvar", []).append((ea, eb, sig[0], sig[1]))
        sm = run_smooth(shot)
        est = sm.smoothed_flight
        t_sm = sm.build.stream.epoch_t_s
        ok = np.isfinite(est.x).all(axis=1)
        ea, eb = _angle_errors(shot, t_sm[ok], est.x[ok, 1], est.x[ok, 2])
        sig = np.degrees(np.median(est.sigma[ok, 1:3], axis=0))
        angle_rows.setdefault("EKF smoother (IMU-aided)", []).append((ea, eb, sig[0], sig[1]))
        pflight = Flight(
            t, sol.x[v, 0], sol.x[v, 1], sol.x[v, 2], sol.x_sigma[v, 1], sol.x_sigma[v, 2], "batch"
        )
        for name, flight, qsrc in (
            ("imu/radar", imu_flight, "radar"),
            ("pressure", pflight, "mach"),
        ):
            c = aero_coefficients(
                shot, flight, dynamic_pressure=qsrc, mach_edges=args.mach_edges, seed=seed
            )
            for _, row in c.derivatives.iterrows():
                sel = (c.instants["mach"] >= row["mach_lo"]) & (c.instants["mach"] < row["mach_hi"])
                entry: dict[str, Any] = {"band": _band_label(row["mach_mean"], args.mach_edges)}
                entry["mach_mean"] = float(row["mach_mean"])
                for k in KEYS:
                    entry[k] = float(row[k])
                    entry[f"{k}_sigma"] = float(row[f"{k}_sigma"])
                if name == "pressure":
                    coef_rows["truth"].append(
                        {"band": entry["band"], **_truth_coefficients(shot, c.instants["t_s"][sel])}
                    )
                coef_rows[name].append(entry)
        repair_rows += [(seed, *r) for r in _repair(shot)]

    print(f"\n1. Flight angles, {args.seeds} default shots ({args.layout}, {args.rate:g} Hz): "
          "mean over seeds of the per-shot RMS error and median sigma (deg)")  # fmt: skip
    print(f"{'estimator':<28}{'alpha rms':>10}{'beta rms':>10}{'alpha sig':>10}{'beta sig':>10}")
    for name, rows in angle_rows.items():
        m = np.mean(np.asarray(rows), axis=0)
        print(f"{name:<28}{m[0]:10.3f}{m[1]:10.3f}{m[2]:10.3f}{m[3]:10.3f}")

    print("\n2. Coefficients per Mach band (the form of thesis table 3.1): mean over seeds, "
          "std over seeds, mean reported sigma; percent differences from truth")  # fmt: skip
    labels = {"cn_alpha_per_rad": "CNalpha", "cm_alpha_per_rad": "Cmalpha", "ca0": "CA0"}
    order: dict[str, list[float]] = {}
    for r in coef_rows["pressure"]:
        order.setdefault(r["band"], []).append(r["mach_mean"])
    bands = sorted(order, key=lambda b: -float(np.mean(order[b])))
    print(
        f"{'band':<10}{'':<9}{'IMU/radar':>24}{'pressure':>24}{'truth':>8}"
        f"{'IMU %':>8}{'press %':>9}"
    )
    for band in bands:
        for key, label in labels.items():
            cells, pct = [], []
            tru = [r[key] for r in coef_rows["truth"] if r["band"] == band]
            for name in ("imu/radar", "pressure"):
                rows = [r for r in coef_rows[name] if r["band"] == band]
                vals = np.array([r[key] for r in rows])
                sig = np.mean([r[f"{key}_sigma"] for r in rows])
                cells.append(f"{vals.mean():7.3f} ±{vals.std():.3f} (σ {sig:.3f})")
                pct.append(100 * np.mean([(v - t) / t for v, t in zip(vals, tru, strict=True)]))
            print(f"{band:<10}{label:<9}{cells[0]:>24}{cells[1]:>24}{np.mean(tru):8.3f}"
                  f"{pct[0]:7.1f}%{pct[1]:8.1f}%")  # fmt: skip
    print("(thesis table 3.1, CEV-TM-4 vs EXTRACTR: CNalpha 0.23 vs 0.20, 15 %; Cmalpha -0.10 vs "
          "-0.10, 0 %; CA0 1.21 vs 1.47, 18 %)")  # fmt: skip

    print("\n3. Saturation repair: gy, gz clipped at 85 % of their peak, against the unclipped "
          "channel (deg/s)")  # fmt: skip
    print(f"{'seed':>4} {'gyro':>5}{'clipped %':>10}{'rms err':>9}{'max err':>9}{'max depth':>10}")
    for seed, n, frac, rms, mx, depth in repair_rows:
        print(f"{seed:>4} {n:>5}{100 * frac:10.1f}{rms:9.2f}{mx:9.2f}{depth:10.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
