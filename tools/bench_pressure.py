#!/usr/bin/env python3
"""Benchmark: tap pressures with analytic derivatives, taps x instants.

    python tools/bench_pressure.py [--instants 100000] [--repeat 7]

Prints the best and median wall time per call for the two database forms (the
estimators' model, one compiled kernel: seven-term series and harmonic form) and
the exact Newtonian model (numpy), for the 5- and 9-tap layouts. The first call,
which compiles or loads the numba cache, is timed separately.
"""

from __future__ import annotations

import argparse
import sys
import time

import numba
import numpy as np

from cevkf.aerodb import bind, builtin_database
from cevkf.layouts import load_layout
from cevkf.pressure import NewtonianPressureModel, PressureModel, tap_pressures


def _time(model: PressureModel, args: tuple[np.ndarray, ...], repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        tap_pressures(model, *args)
        out.append(time.perf_counter() - t0)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--instants", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    n = args.instants
    cond = (
        rng.uniform(0.3, 3.5, n),
        rng.uniform(-0.4, 0.4, n),
        rng.uniform(-0.4, 0.4, n),
        rng.uniform(2e4, 1e5, n),
    )
    print(f"{n} instants, numba threads: {numba.get_num_threads()}")
    print(f"{'model':<12}{'layout':<8}{'first call s':>14}{'best s':>10}{'median s':>10}")
    for name in ("5tap", "9tap"):
        layout = load_layout(name)
        models: list[tuple[str, PressureModel]] = [
            ("series", bind(builtin_database("series"), layout)),
            ("harmonic", bind(builtin_database("harmonic"), layout)),
            ("newtonian", NewtonianPressureModel(layout)),
        ]
        for label, model in models:
            t0 = time.perf_counter()
            tap_pressures(model, *cond)
            first = time.perf_counter() - t0
            times = _time(model, cond, args.repeat)
            print(f"{label:<12}{name:<8}{first:>14.4f}{min(times):>10.4f}{np.median(times):>10.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
