#!/usr/bin/env python3
"""Database forms compared: fit error, and the flight error a form leaves by itself.

    python tools/database_forms.py                 # 9-tap default shot, 1 s
    python tools/database_forms.py --seed 4 --duration 0.5

Part 1 fits the seven-term series (eq. 5.3, c2 = c6 = 0) and the harmonic form
to three exact models over alpha_t in [0, 40] deg, all clock angles, Mach
0.3-3.5, cone angles 0-24 deg, and prints max and RMS |Cp_fit - Cp_exact| in
% of Cp_max:

- ``newtonian``: modified Newtonian theory (what the bundled tables are fitted to);
- ``fads``: epsilon-Newtonian with the FADS epsilon(M) (the simulator's default truth);
- ``shifted``: Newtonian with the stagnation point displaced 10 % further than the
  flow direction (alpha_t -> 1.1 alpha_t): in neither form's span.

Part 2 takes the true flight of a simulated shot, makes its tap pressures from
exact Newtonian theory without noise and with the calibration known, and solves
every instant for (Mach, alpha, beta) by Gauss-Newton with each bundled table:
what is left is the form's own error.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import Any

import numpy as np

from cevkf.aerodb import bind, builtin_database, fit_series_table
from cevkf.core.newtonian import fads_epsilon, newtonian_cp_total, zero_epsilon
from cevkf.layouts import load_layout
from cevkf.pressure import NewtonianPressureModel, PressureModel, tap_pressures
from cevkf.sim.config import SimConfig
from cevkf.sim.simulate import simulate_shot

EXACT: dict[str, Any] = {
    "newtonian": lambda m, at, dd, lam: newtonian_cp_total(m, at, dd, lam, epsilon=zero_epsilon),
    "fads": lambda m, at, dd, lam: newtonian_cp_total(m, at, dd, lam, epsilon=fads_epsilon),
    "shifted": lambda m, at, dd, lam: newtonian_cp_total(m, 1.1 * at, dd, lam),
}


def fit_errors() -> list[tuple[str, str, float, float]]:
    mach = np.round(np.arange(0.3, 3.5 + 1e-9, 0.1), 10)
    cone = np.radians(np.arange(0.0, 24.0 + 1e-9, 2.0))
    rows = []
    for model, fn in EXACT.items():
        for form in ("series", "harmonic"):
            _, rep = fit_series_table(fn, mach, cone, form=form)
            rms = float(np.sqrt(np.mean(rep.rms_error**2)))
            rows.append((model, form, 100 * float(rep.max_error.max()), 100 * rms))
    return rows


def solve_instants(
    model: PressureModel, p_pa: np.ndarray, x0: np.ndarray, p_inf_pa: float, iters: int = 12
) -> np.ndarray:
    """Unweighted Gauss-Newton in (M, alpha, beta) at every instant at once, (K, 3)."""
    x = x0.copy()
    for _ in range(iters):
        tp = tap_pressures(model, x[:, 0], x[:, 1], x[:, 2], p_inf_pa)
        j = tp.jacobian()  # (K, n_taps, 3)
        r = p_pa - tp.p_pa
        jtj = np.einsum("kti,ktj->kij", j, j)
        jtr = np.einsum("kti,kt->ki", j, r)
        x += np.linalg.solve(jtj, jtr[..., None])[..., 0]
    return x


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--layout", default="9tap")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=1.0, help="record length (s)")
    ap.add_argument("--stride", type=int, default=20, help="every n-th truth instant")
    args = ap.parse_args(argv)

    print("fit error against the exact model, % of Cp_max")
    print(f"{'exact model':<12}{'form':<10}{'max':>9}{'rms':>9}")
    for model, form, mx, rms in fit_errors():
        print(f"{model:<12}{form:<10}{mx:9.4f}{rms:9.4f}")

    layout = load_layout(args.layout)
    cfg = SimConfig()
    tel = dataclasses.replace(cfg.telemetry, duration_s=args.duration)
    shot = simulate_shot(layout, dataclasses.replace(cfg, telemetry=tel), args.seed).shot
    assert shot.truth is not None
    tr = shot.truth
    sel = slice(None, None, args.stride)
    x_true = np.column_stack([tr.mach[sel], tr.alpha_rad[sel], tr.beta_rad[sel]])
    p_inf = 1.0e5
    p_exact = tap_pressures(
        NewtonianPressureModel(layout), x_true[:, 0], x_true[:, 1], x_true[:, 2], p_inf
    ).p_pa
    print(
        f"\nnoise-free Newtonian pressures, {args.layout}, seed {args.seed}: {x_true.shape[0]} "
        f"instants, Mach {x_true[:, 0].max():.2f} -> {x_true[:, 0].min():.2f}, "
        f"alpha_t up to {np.degrees(np.abs(x_true[:, 1:]).max()):.1f} deg"
    )
    print(f"{'table':<10}{'M rms':>10}{'a rms deg':>11}{'b rms deg':>11}{'a max deg':>11}")
    for name in ("series", "harmonic"):
        pm = bind(builtin_database(name), layout)
        x = solve_instants(pm, p_exact, x_true, p_inf)
        e = x - x_true
        rms = np.sqrt(np.mean(e**2, axis=0))
        print(
            f"{name:<10}{rms[0]:10.2e}{np.degrees(rms[1]):11.2e}{np.degrees(rms[2]):11.2e}"
            f"{np.degrees(np.abs(e[:, 1]).max()):11.2e}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
