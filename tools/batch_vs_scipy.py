#!/usr/bin/env python3
"""The batch minimum-variance solve against scipy's sparse trust-region least squares.

    python tools/batch_vs_scipy.py [--duration 1.0] [--seed 0] [--pressure-truth table]
                                   [--layout 9tap] [--tight-tol 1e-12]
                                   [--tight-lsmr-tol 1e-10] [-q]

Simulates a full-rate shot (11.5 kHz; by default 1 s of the 9-tap layout with
the estimators' own table as the pressure truth, so that nothing but noise
separates model and data) and solves the same minimum-variance problem with:

- ``cevkf``: :func:`cevkf.estimators.batch.solve_batch` (Gauss-Newton on the
  block-arrow normal equations, per-instant blocks eliminated), as the batch job
  calls it, with the outlier screen off so that both solve exactly the same
  problem;
- ``scipy``: :func:`scipy.optimize.least_squares` (``method="trf"``,
  ``tr_solver="lsmr"``, ``x_scale="jac"``) on the stacked residual vector
  ``[sqrt(w) (y - s P(x) - b); sqrt(Gamma_t^-1) (x - mu_t); sqrt(G^-1) (g - mu_g)]``
  with its sparse analytic Jacobian (the prior rows included), from the same
  start as cevkf (nose-tap Mach or the radar prior, zero angles, the prior
  calibration): once with scipy's default tolerances, once tight (``ftol =
  xtol = gtol = 1e-12``, LSMR ``atol = btol = 1e-10``) so that it reaches the
  optimum too.

It prints the wall time of each (cevkf's second solve in the process: the
first also loads numba's compiled kernels, about 0.2 s), the final cost of
each (sum of squares, all evaluated by the same function), how many instants
scipy left more than one sigma away, and the largest difference of M, alpha, beta (in units of
cevkf's per-instant sigma) and of every scale and bias (in units of their
sigma). Timings are of this machine at the time of the run: a table, not a test.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
import warnings

import numpy as np
import scipy.sparse as sp
from scipy.optimize import least_squares

from cevkf.estimators.batch import (
    BatchOptions,
    EstimationWarning,
    PressureData,
    Prior,
    initial_mach,
)
from cevkf.layouts import load_layout
from cevkf.pipeline.offline.batch_job import run_batch
from cevkf.pressure import PressureModel, tap_pressures
from cevkf.progress import progress
from cevkf.sim.config import SimConfig
from cevkf.sim.simulate import simulate_shot

FloatArray = np.ndarray


@dataclasses.dataclass
class StackedProblem:
    """The minimum-variance cost as one residual vector over the valid instants.

    Unknowns ``theta = [x_1 (M, alpha, beta), ..., x_N, s_1..s_n, b_1..b_n]``.
    """

    model: PressureModel
    y: FloatArray  # (N, n)
    sqrt_w: FloatArray  # (N, n)
    p_inf: FloatArray  # (N,)
    x_mean: FloatArray  # (N, 3)
    sqrt_x_info: FloatArray  # (N, 3)
    g_mean: FloatArray  # (2n,)
    sqrt_g_info: FloatArray  # (2n,)

    def __post_init__(self) -> None:
        n_inst, n = self.y.shape
        self.n_inst, self.n = n_inst, n
        t_idx, tap = np.nonzero(self.sqrt_w > 0)
        self.t_idx, self.tap = t_idx, tap
        pt, pk = np.nonzero(self.sqrt_x_info > 0)
        self.prior_t, self.prior_k = pt, pk
        self.g_rows = np.flatnonzero(self.sqrt_g_info > 0)
        self._at: FloatArray | None = None
        self._eval: tuple[FloatArray, FloatArray, FloatArray] | None = None

    def split(self, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(x (N, 3), g (2n,))`` from the stacked unknowns."""
        return theta[: 3 * self.n_inst].reshape(self.n_inst, 3), theta[3 * self.n_inst :]

    def _evaluate(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        if self._at is None or not np.array_equal(self._at, theta):
            x, _ = self.split(theta)
            tp = tap_pressures(self.model, x[:, 0], x[:, 1], x[:, 2], self.p_inf)
            self._eval = (tp.p_pa, tp.jacobian(), x)
            self._at = theta.copy()
        assert self._eval is not None
        return self._eval

    def residuals(self, theta: FloatArray) -> FloatArray:
        """Stacked weighted residuals: data, local prior, global prior."""
        p, _, x = self._evaluate(theta)
        _, g = self.split(theta)
        s, b = g[: self.n], g[self.n :]
        t, i = self.t_idx, self.tap
        data = self.sqrt_w[t, i] * (self.y[t, i] - s[i] * p[t, i] - b[i])
        pt, pk = self.prior_t, self.prior_k
        loc = self.sqrt_x_info[pt, pk] * (x[pt, pk] - self.x_mean[pt, pk])
        r = self.g_rows
        glob = self.sqrt_g_info[r] * (g[r] - self.g_mean[r])
        out: FloatArray = np.concatenate([data, loc, glob])
        return out

    def jacobian(self, theta: FloatArray) -> sp.csr_matrix:
        """Sparse analytic Jacobian of :meth:`residuals`."""
        p, jac, _ = self._evaluate(theta)
        _, g = self.split(theta)
        s = g[: self.n]
        t, i = self.t_idx, self.tap
        m = t.shape[0]
        sw = self.sqrt_w[t, i]
        rows_d = np.arange(m)
        # d/dx: -sqrt(w) s_i dP/dx (three columns per row); d/ds_i: -sqrt(w) P; d/db_i: -sqrt(w).
        rows = [np.repeat(rows_d, 3), rows_d, rows_d]
        cols = [
            (3 * t[:, None] + np.arange(3)[None, :]).reshape(-1),
            3 * self.n_inst + i,
            3 * self.n_inst + self.n + i,
        ]
        vals = [
            (-(sw * s[i])[:, None] * jac[t, i]).reshape(-1),
            -sw * p[t, i],
            -sw,
        ]
        pt, pk = self.prior_t, self.prior_k
        rows.append(m + np.arange(pt.shape[0]))
        cols.append(3 * pt + pk)
        vals.append(self.sqrt_x_info[pt, pk])
        r = self.g_rows
        rows.append(m + pt.shape[0] + np.arange(r.shape[0]))
        cols.append(3 * self.n_inst + r)
        vals.append(self.sqrt_g_info[r])
        shape = (m + pt.shape[0] + r.shape[0], 3 * self.n_inst + 2 * self.n)
        return sp.csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=shape
        )

    def cost(self, x: FloatArray, g: FloatArray) -> float:
        """Sum of squares of the stacked residuals at ``(x, g)`` (cevkf's cost, no 1/2)."""
        f = self.residuals(np.concatenate([x.reshape(-1), g]))
        return float(f @ f)


def stacked_problem(
    model: PressureModel, data: PressureData, prior: Prior, valid: np.ndarray
) -> StackedProblem:
    """The minimum-variance problem of the valid instants, as cevkf's ``minvar`` poses it."""
    n_inst = data.n_instants
    x_info = prior.x_info(n_inst)[valid]
    x_info = np.where(np.isfinite(x_info), x_info, 0.0)
    g_info = prior.g_info()
    g_info = np.where(np.isfinite(g_info), g_info, 0.0)
    return StackedProblem(
        model,
        data.y_pa[valid],
        np.sqrt(data.weight[valid]),
        data.p_inf_pa[valid],
        np.asarray(prior.x_mean, dtype=float)[valid],
        np.sqrt(x_info),
        np.asarray(prior.g_mean, dtype=float),
        np.sqrt(g_info),
    )


def cold_start(model: PressureModel, data: PressureData, prior: Prior) -> FloatArray:
    """cevkf's starting point: nose-tap Mach (or the informative prior), zero angles."""
    n_inst = data.n_instants
    x = np.zeros((n_inst, 3))
    x[:, 0] = initial_mach(data, model.layout.cone_rad, prior.g_mean)
    informative = np.broadcast_to(np.asarray(prior.x_sigma), (n_inst, 3)) < 1.0
    out: FloatArray = np.where(informative, prior.x_mean, x)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--duration", type=float, default=1.0, help="record length (s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--layout", default="9tap")
    ap.add_argument("--pressure-truth", choices=("table", "newtonian", "fads"), default="table")
    ap.add_argument(
        "--tight-tol",
        type=float,
        default=1e-12,
        help="ftol, xtol, gtol of the tight scipy run (default 1e-12)",
    )
    ap.add_argument(
        "--tight-lsmr-tol",
        type=float,
        default=1e-10,
        help="atol, btol of the tight run's inner LSMR solves (default 1e-10)",
    )
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    args = ap.parse_args(argv)
    cfg = SimConfig()
    cfg = dataclasses.replace(
        cfg, telemetry=dataclasses.replace(cfg.telemetry, duration_s=args.duration)
    )
    warnings.simplefilter("ignore", EstimationWarning)
    with progress("simulating the shot", quiet=args.quiet) as task:
        shot = simulate_shot(
            load_layout(args.layout),
            cfg,
            args.seed,
            pressure_truth=args.pressure_truth,
            progress=task,
        ).shot
    with progress(
        "cevkf batch solve (twice: the first loads the compiled kernels)", quiet=args.quiet
    ):
        run_batch(shot, options=BatchOptions(outlier_sigma=0.0))
        run = run_batch(shot, options=BatchOptions(outlier_sigma=0.0))
    sol = run.solution
    valid = sol.valid
    prob = stacked_problem(run.model, run.data, run.prior, valid)
    theta0 = np.concatenate([cold_start(run.model, run.data, run.prior)[valid].reshape(-1),
                             run.prior.g_mean])  # fmt: skip
    runs = {
        "scipy default": {},
        "scipy tight": {
            "ftol": args.tight_tol,
            "xtol": args.tight_tol,
            "gtol": args.tight_tol,
            "tr_options": {"atol": args.tight_lsmr_tol, "btol": args.tight_lsmr_tol},
        },
    }
    results = {}
    for name, kw in runs.items():
        t0 = time.perf_counter()
        with progress(f"{name}: least_squares (trf, lsmr)", quiet=args.quiet):
            res = least_squares(
                prob.residuals,
                theta0,
                jac=prob.jacobian,
                method="trf",
                tr_solver="lsmr",
                x_scale="jac",
                **kw,
            )
        results[name] = (res, time.perf_counter() - t0)
    x_c, g_c = sol.x[valid], sol.g
    sig_x, sig_g = sol.x_sigma[valid], sol.g_sigma
    n = prob.n
    cost_c = prob.cost(x_c, g_c)

    print(
        f"{args.duration:g} s {args.layout} shot at 11.5 kHz, pressure truth "
        f"{args.pressure_truth}, seed {args.seed}: {int(valid.sum())} instants, "
        f"{prob.t_idx.shape[0]} samples, {theta0.shape[0]} unknowns"
    )
    tight = runs["scipy tight"]
    print(
        "scipy default: ftol = xtol = gtol = 1e-8, LSMR's own tolerances; scipy tight: "
        f"ftol = xtol = gtol = {tight['ftol']:g}, LSMR atol = btol = "
        f"{args.tight_lsmr_tol:g}; both x_scale='jac', from cevkf's cold start"
    )
    names = ["cevkf", *results]
    print(f"{'':<44}" + "".join(f"{k:>17}" for k in names))

    def row(label: str, values: list[str]) -> None:
        print(f"{label:<44}" + "".join(f"{v:>17}" for v in values))

    row(
        "wall time of the solve (s)",
        [f"{sol.timing_s:.2f}"] + [f"{t:.2f}" for _, t in results.values()],
    )
    row(
        "iterations / function evaluations",
        [f"{sol.iterations}"] + [f"{r.nfev}" for r, _ in results.values()],
    )
    row(
        "converged",
        [f"{sol.converged}"] + [f"{r.status > 0} ({r.status})" for r, _ in results.values()],
    )
    costs = [prob.cost(*prob.split(r.x)) for r, _ in results.values()]
    row("final cost (sum of squares)", [f"{cost_c:.10g}"] + [f"{c:.10g}" for c in costs])
    row("cost - cevkf's cost", ["0"] + [f"{c - cost_c:.3g}" for c in costs])
    diffs = []
    for r, _ in results.values():
        xs, gs = prob.split(r.x)
        diffs.append((np.abs(xs - x_c) / sig_x, np.abs(gs - g_c) / sig_g))
    row(
        "instants > 1 sigma from cevkf",
        ["-"] + [f"{int(np.sum(dz.max(axis=1) > 1))}" for dz, _ in diffs],
    )
    print("max |scipy - cevkf| in units of cevkf's sigma of each estimate")
    for k, label in enumerate(("M", "alpha", "beta")):
        row(f"  {label}", ["-"] + [f"{dz[:, k].max():.3g}" for dz, _ in diffs])
    row("  scale", ["-"] + [f"{dg[:n].max():.3g}" for _, dg in diffs])
    row("  bias", ["-"] + [f"{dg[n:].max():.3g}" for _, dg in diffs])
    print(f"cevkf stopped on: {sol.criterion}")
    for name, (r, _) in results.items():
        print(f"{name} stopped on: {r.message}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
