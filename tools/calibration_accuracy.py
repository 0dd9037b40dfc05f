#!/usr/bin/env python3
"""Issue 11, item 5: transducer calibration from simulated static records, and its use.

    python tools/calibration_accuracy.py [--seeds 3] [--rate 2300] [--no-smooth] [-q]

For every seed, simulates the static calibration record of that seed's
transducers (``cevkf simulate --calibration-record``: stepped pressures to
827 kPa) and the seed's default shot, then prints:

1. **Calibration against the simulator's transducers**: for every transducer,
   the fitted scale and bias minus the straight line through the true
   response ``s p + b + e(p)`` at the plateau pressures, in units of the
   fit's own sigma (they should look standard normal), and against the
   full-range line (the shot's ``truth_taps.csv``) in the prior file's
   sigma; the noise per sample against what the shot declares; the measured
   non-linearity against the true curve's deviation from that line.
2. **A shot estimated with that a priori** against the shot's own metadata
   priors and a flat prior (scale sigma 1, bias sigma 1e6 Pa): RMS error of
   Mach, alpha, beta and of the taps' scale and bias against truth, and the
   median reported sigma, for ``cevkf batch`` (minimum variance) and the
   IMU-aided EKF smoother (``--no-smooth`` skips it).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

from cevkf.layouts import load_layout
from cevkf.pipeline.offline.batch_job import run_batch
from cevkf.pipeline.offline.smooth_job import run_smooth
from cevkf.pipeline.recorded.calibrate import fit_records, prior_document, read_record
from cevkf.progress import track
from cevkf.shot.model import Shot
from cevkf.sim.calibration import simulate_calibration
from cevkf.sim.config import SimConfig
from cevkf.sim.sensors import StaticErrorCurve
from cevkf.sim.simulate import simulate_shot
from cevkf.tables import write_csv_atomic


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.asarray(x, dtype=float) ** 2)))


def _score(shot: Shot, t: np.ndarray, x: np.ndarray, sig: np.ndarray, g: np.ndarray) -> list[float]:
    assert shot.truth is not None and shot.truth_taps is not None
    tr = shot.truth.table
    ok = np.isfinite(x).all(axis=1)
    m = x[ok, 0] - np.interp(t[ok], tr["t_s"], tr["mach"])
    a = np.degrees(x[ok, 1]) - np.interp(t[ok], tr["t_s"], tr["alpha_deg"])
    b = np.degrees(x[ok, 2]) - np.interp(t[ok], tr["t_s"], tr["beta_deg"])
    n = shot.meta.layout.n_taps
    ds = g[:n] - shot.truth_taps.scale
    db = g[n:] - shot.truth_taps.bias_pa
    s = np.median(sig[ok], axis=0)
    return [_rms(m), _rms(a), _rms(b), s[0], float(np.degrees(s[1])), float(np.degrees(s[2])),
            _rms(ds), _rms(db)]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="shots (seeds 0..N-1) (default: 3)")
    ap.add_argument("--rate", type=float, default=2300.0, help="telemetry rate, Hz (default: 2300)")
    ap.add_argument("--no-smooth", action="store_true", help="batch only (default: off)")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    cfg = SimConfig()
    cfg = dataclasses.replace(
        cfg, telemetry=dataclasses.replace(cfg.telemetry, frame_rate_hz=args.rate)
    )
    layout = load_layout("9tap")
    z_fit: list[float] = []
    z_full: list[float] = []
    noise_ratio: list[float] = []
    nonlin: list[tuple[float, float]] = []
    scores: dict[str, list[list[float]]] = {}
    tmp = Path(tempfile.mkdtemp(prefix="cevkf-cal-"))
    for seed in track(range(args.seeds), "seeds", quiet=args.quiet):
        rec = simulate_calibration(layout, cfg, seed)
        path = tmp / f"record_{seed}.csv"
        write_csv_atomic(rec.table, path)
        records = [read_record(path)]
        fits = fit_records(records)
        doc = prior_document(fits, records)
        shot = simulate_shot(layout, cfg, seed).shot
        declared = dict(zip(layout.tap_ids, shot.meta.layout.noise_sigma_pa, strict=True))
        for name, f in fits.items():
            curve = StaticErrorCurve(
                rec.full_scale_pa[name], np.asarray(rec.static_error_coefficients_pa[name])
            )
            pm = f.plateau_p_pa
            s_t, b_t = np.polyfit(pm, rec.scale[name] * pm + rec.bias_pa[name] + curve(pm), 1)
            z_fit += [(f.scale - s_t) / f.scale_sigma, (f.bias_pa - b_t) / f.bias_sigma_pa]
            grid = np.linspace(pm.min(), pm.max(), 200)
            dev = rec.scale[name] * grid + rec.bias_pa[name] + curve(grid) - (s_t * grid + b_t)
            nonlin.append((f.nonlinearity_pa, float(np.max(np.abs(dev)))))
            if name in declared:
                e = doc["taps"][name]
                z_full += [
                    (e["scale"] - rec.scale[name]) / e["scale_sigma"],
                    (e["bias_pa"] - rec.bias_pa[name]) / e["bias_sigma_pa"],
                ]
                noise_ratio.append(f.noise_sigma_pa / declared[name])
        prior = tmp / f"prior_{seed}.json"
        prior.write_text(json.dumps(doc))
        flat = tmp / "flat.json"
        wide = {"scale": 1.0, "scale_sigma": 1.0, "bias_pa": 0.0, "bias_sigma_pa": 1e6}
        flat.write_text(json.dumps({"taps": {t: wide for t in layout.tap_ids}}))
        for label, pfile in (("shot priors", None), ("calibration", prior), ("flat", flat)):
            bat = run_batch(shot, prior_path=pfile)
            sol = bat.solution
            x = np.where(sol.valid[:, None], sol.x, np.nan)
            g = np.concatenate([sol.scale, sol.bias_pa])
            scores.setdefault(f"batch, {label}", []).append(
                _score(shot, bat.data.t_s, x, sol.x_sigma, g)
            )
            if args.no_smooth:
                continue
            sm = run_smooth(shot, prior_path=pfile)
            est = sm.smoothed_flight
            g_sm, _ = sm.calibration()
            scores.setdefault(f"smoother, {label}", []).append(
                _score(shot, sm.build.stream.epoch_t_s, est.x, est.sigma, g_sm)
            )
    z = np.abs(np.asarray(z_fit))
    zf = np.abs(np.asarray(z_full))
    nl = np.asarray(nonlin)
    nr = np.asarray(noise_ratio)
    print(f"\n1. Calibration of {len(nl)} transducers ({args.seeds} seeds, 9 taps + blind each)")
    print("   fit - true line at the plateau pressures, in the fit's sigma (scale and bias):")
    print(f"     RMS z {_rms(z):.2f}, within 1 sigma {100 * np.mean(z < 1):.0f} %, within 2 "
          f"{100 * np.mean(z < 2):.0f} %, max {z.max():.2f}")  # fmt: skip
    print("   prior file - full-range truth (truth_taps.csv), in the prior file's sigma:")
    print(f"     RMS z {_rms(zf):.2f}, within 2 sigma {100 * np.mean(zf < 2):.0f} %, "
          f"max {zf.max():.2f}")  # fmt: skip
    print(f"   noise per sample / the shot's declared noise_sigma_pa: median {np.median(nr):.3f}, "
          f"range {nr.min():.3f}-{nr.max():.3f}")  # fmt: skip
    print(f"   non-linearity (peak deviation from the line, Pa): measured median "
          f"{np.median(nl[:, 0]):.0f}, true median {np.median(nl[:, 1]):.0f}, "
          f"RMS difference {_rms(nl[:, 0] - nl[:, 1]):.0f}")  # fmt: skip
    print("\n2. Shots estimated with the calibration prior, the shot's priors, a flat prior: "
          "mean over seeds")  # fmt: skip
    head = ["Mach rms", "a rms", "b rms", "Mach sig", "a sig", "b sig", "scale rms", "bias rms"]
    print(f"{'estimator, prior':<28}" + "".join(f"{h:>10}" for h in head))
    for name, rows in scores.items():
        m = np.mean(np.asarray(rows), axis=0)
        print(f"{name:<28}{m[0]:10.4f}{m[1]:10.3f}{m[2]:10.3f}{m[3]:10.4f}{m[4]:10.3f}"
              f"{m[5]:10.3f}{m[6]:10.5f}{m[7]:10.0f}")  # fmt: skip
    print("(angles in deg, bias in Pa)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
