"""The live (causal) filter's errors against truth: are its sigmas honest?

    python tools/live_accuracy.py [--shots DIR ...] [--filter ekf|ukf]
                                  [--noise-scale 1,4,16] [--skip-s 0.05]
                                  [--shapes 4]

Each shot is replayed as ``cevkf replay --asap --rate 0`` does (every epoch,
in this process), and every estimate of Mach, alpha and beta is compared with
the shot's ``truth.csv`` interpolated to its instant, past the first
``--skip-s`` of the record (the start's transient): the rms of error over
sigma (1 for honest sigmas), the share within 3 sigma, and the rms error.
``--noise-scale`` repeats it with every tap's noise variance scaled
(``RealtimeOptions.tap_noise_scale``): an experiment on how far the white
noise model is from the shot's errors. ``--shapes 0,4`` repeats it with that many
model-error shape terms estimated in flight (``cevkf replay --model-shapes``).

Without ``--shots`` two shots are simulated: the default shot of ``cevkf
simulate`` (0.5 s at 11.5 kHz, FADS truth) and a table-truth one (seed 1, 1 s).
"""

from __future__ import annotations

import argparse
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from _shots import simulate
from cevkf.estimators.batch import EstimationWarning
from cevkf.pipeline.live.realtime import RealtimeOptions
from cevkf.pipeline.live.replay_job import replay
from cevkf.shot.io import read_shot

QUANTITIES = (
    ("mach", "mach_sigma"),
    ("alpha_deg", "alpha_sigma_deg"),
    ("beta_deg", "beta_sigma_deg"),
)


def score(
    shot_dir: Path, method: str, scale: float, skip_s: float, shapes: int = 4
) -> dict[str, tuple[float, ...]]:
    """``{quantity: (rms of error / sigma, share within 3 sigma, rms error)}``."""
    rows: list[dict[str, Any]] = []
    opts = RealtimeOptions(method=method, output_rate_hz=0.0, tap_noise_scale=scale, shapes=shapes)
    replay(read_shot(shot_dir), opts, emit=rows.append)
    est = pd.DataFrame(rows)
    truth = pd.read_csv(shot_dir / "truth.csv")
    est = est[est["t_s"] > est["t_s"].iloc[0] + skip_s]
    out: dict[str, tuple[float, ...]] = {}
    for q, s in QUANTITIES:
        err = est[q].to_numpy() - np.interp(est["t_s"], truth["t_s"], truth[q])
        z = err / est[s].to_numpy()
        out[q] = (float(np.sqrt(np.mean(z**2))), float(np.mean(np.abs(z) < 3.0)),
                  float(np.sqrt(np.mean(err**2))))  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shots", nargs="*", type=Path, help="shot directories (with truth.csv)")
    ap.add_argument("--filter", choices=["ekf", "ukf"], default="ekf")
    ap.add_argument("--noise-scale", default="1,4,16", help="tap noise variance factors")
    ap.add_argument("--skip-s", type=float, default=0.05)
    ap.add_argument("--shapes", default="4", help="model-error shape terms, a list (0 to 4)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", EstimationWarning)
    scales = [float(v) for v in args.noise_scale.split(",")]
    shapes = [int(v) for v in args.shapes.split(",")]
    with tempfile.TemporaryDirectory(prefix="cevkf-live-acc-") as tmp:
        shots = args.shots
        if not shots:
            shots = [
                simulate(Path(tmp) / "default"),
                simulate(Path(tmp) / "table", 1.0, "--pressure-truth", "table", "--seed", "1"),
            ]
        print(f"{args.filter}: error / sigma against truth.csv past the first {args.skip_s} s "
              "(rms z, % within 3 sigma, rms error)")  # fmt: skip
        print(f"{'shot':<28}{'noise x':>8}{'shapes':>7}{'Mach':>24}{'alpha':>26}{'beta':>26}")
        for shot in shots:
            for scale in scales:
                for k in shapes:
                    res = score(shot, args.filter, scale, args.skip_s, k)
                    cells = [
                        f"{res[q][0]:6.2f} {100 * res[q][1]:4.0f}% {res[q][2]:9.4f}"
                        for q, _ in QUANTITIES
                    ]
                    name = shot.parent.name if shot.name == "shot" else shot.name
                    print(f"{name:<28}{scale:>8g}{k:>7}{cells[0]:>24}{cells[1]:>26}{cells[2]:>26}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
