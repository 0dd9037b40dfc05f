"""Per-instant fits of (M, alpha, beta): Levenberg-Marquardt, warm starts from bracketing seeds."""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from cevkf.core.flow import mach_from_stagnation_ratio
from cevkf.core.linalg import chol3, chol3_inverse, chol3_solve
from cevkf.core.types import FloatArray
from cevkf.estimators.batch.model import MACH_MIN, _model_at
from cevkf.estimators.batch.types import PressureData
from cevkf.pressure import PressureModel

# Standard deviations of (M, alpha rad, beta rad) beyond which an instant's flight is not
# determined by its taps at all (a Mach of +-1, angles of +-57 deg): left out of the solve.
UNDETERMINED_SIGMA = np.array([1.0, 1.0, 1.0])


# Per-instant starts. Every SEED_STRIDE-th instant of a contiguous run is fitted from
# the cold start; the others start from the seeds that bracket them and stop when
# their step is below LOCAL_TOL sigma, after WARM_ITER iterations at most; a fit whose
# data cost per tap exceeds POOR_COST times the median is refitted from the cold start.
SEED_STRIDE = 32


WARM_ITER = 10


LOCAL_TOL = 1e-2


POOR_COST = 4.0


# A time step longer than GAP_FACTOR median steps (a dropout) ends a run.
GAP_FACTOR = 1.5


def initial_mach(data: PressureData, cone_rad: FloatArray, g: FloatArray) -> FloatArray:
    """Mach from the most forward tap's pressure as a stagnation pressure.

    Inverts the isentropic / Rayleigh-pitot relation for the tap with the
    smallest cone angle (the nose tap), after removing the current scale and
    bias. Where that tap is unusable the next most forward one is used.
    """
    n = data.n_taps
    order = np.argsort(cone_rad, kind="stable")
    mach = np.full(data.n_instants, np.nan)
    for j in order:
        need = np.isnan(mach) & (data.weight[:, j] > 0)
        if not need.any():
            continue
        p = (data.y_pa[need, j] - g[n + j]) / g[j]
        mach[need] = mach_from_stagnation_ratio(np.maximum(p / data.p_inf_pa[need], 1.0))
    out: FloatArray = np.clip(np.nan_to_num(mach, nan=0.5), MACH_MIN + 0.05, None)
    return out


@numba.njit(cache=True)
def _lm_step_kernel(
    jac: FloatArray,
    w: FloatArray,
    r: FloatArray,
    x_info: FloatArray,
    x_dev: FloatArray,
    lam: FloatArray,
    step: FloatArray,
    sigma: FloatArray,
    ok: np.ndarray,
) -> None:
    """One damped Gauss-Newton (Levenberg-Marquardt) step of every instant's 3 x 3 problem.

    Per instant ``N = B^T W B + Gamma^-1``, gradient ``B^T W r + Gamma^-1 (mu - x)``;
    the step solves ``(N + lam diag N) step = gradient`` by Cholesky (zero and
    ``ok`` False where that matrix is not positive definite). ``sigma`` is the
    square root of the diagonal of the undamped ``N^-1`` (inf where ``N`` is
    singular): the scale the step is judged small against.
    """
    n_inst, n = w.shape
    for t in range(n_inst):
        a00 = x_info[t, 0]
        a11 = x_info[t, 1]
        a22 = x_info[t, 2]
        a10 = 0.0
        a20 = 0.0
        a21 = 0.0
        g0 = x_info[t, 0] * x_dev[t, 0]
        g1 = x_info[t, 1] * x_dev[t, 1]
        g2 = x_info[t, 2] * x_dev[t, 2]
        for i in range(n):
            wi = w[t, i]
            if wi == 0.0:
                continue
            b0 = jac[t, i, 0]
            b1 = jac[t, i, 1]
            b2 = jac[t, i, 2]
            u0 = wi * b0
            u1 = wi * b1
            u2 = wi * b2
            a00 += u0 * b0
            a10 += u1 * b0
            a11 += u1 * b1
            a20 += u2 * b0
            a21 += u2 * b1
            a22 += u2 * b2
            ri = r[t, i]
            g0 += u0 * ri
            g1 += u1 * ri
            g2 += u2 * ri
        full, f = chol3(a00, a10, a11, a20, a21, a22)
        if full:
            c = chol3_inverse(f)
            sigma[t, 0] = np.sqrt(c[0])
            sigma[t, 1] = np.sqrt(c[2])
            sigma[t, 2] = np.sqrt(c[5])
        else:
            sigma[t, 0] = np.inf
            sigma[t, 1] = np.inf
            sigma[t, 2] = np.inf
        d = 1.0 + lam[t]
        good, f = chol3(a00 * d, a10, a11 * d, a20, a21, a22 * d)
        ok[t] = good
        if good:
            s0, s1, s2 = chol3_solve(f, g0, g1, g2)
            step[t, 0] = s0
            step[t, 1] = s1
            step[t, 2] = s2
        else:
            step[t, 0] = 0.0
            step[t, 1] = 0.0
            step[t, 2] = 0.0


@dataclass
class _LocalFits:
    """Per-instant fits with the global parameters held, and their residuals.

    ``x`` (N, 3); ``r`` (N, n) residuals ``y - h`` at ``x`` (zero where the
    instant was not fitted); ``objective`` (N,) the per-instant cost that the
    fit minimises (data plus local prior); ``dcost`` (N,) the data cost per
    usable tap, which flags a poor minimum.
    """

    x: FloatArray
    r: FloatArray
    objective: FloatArray
    dcost: FloatArray


@dataclass(frozen=True)
class _LocalProblem:
    """What the per-instant fits hold fixed: data, weights, global parameters, local prior."""

    model: PressureModel
    data: PressureData
    w: FloatArray
    g: FloatArray
    x_info: FloatArray  # (N, 3) diagonal of Gamma_t^-1 (zero: no prior)
    mu: FloatArray  # (N, 3) prior means

    def residuals(self, idx: np.ndarray, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Residuals ``y - h`` (M, n) and ``dh/dx`` (M, n, 3) of instants ``idx`` at ``x``."""
        lin = _model_at(self.model, self.data.p_inf_pa[idx], x, self.g)
        return self.data.y_pa[idx] - lin.h, lin.b

    def objective(self, idx: np.ndarray, r: FloatArray, x: FloatArray) -> FloatArray:
        """Per-instant cost: ``sum w r^2 + sum Gamma^-1 (x - mu)^2``, (M,)."""
        dx = x - self.mu[idx]
        out: FloatArray = np.sum(self.w[idx] * r * r, axis=1) + np.sum(
            self.x_info[idx] * dx * dx, axis=1
        )
        return out

    def dcost(self, idx: np.ndarray, r: FloatArray) -> FloatArray:
        """Data cost per usable tap, (M,)."""
        w = self.w[idx]
        out: FloatArray = np.sum(w * r * r, axis=1) / np.maximum(np.sum(w > 0, axis=1), 1)
        return out


def _canonical_angles(x: FloatArray) -> FloatArray:
    """``x`` with (alpha, beta) outside ``(-pi, pi] x [-pi/2, pi/2]`` mapped into it, in place.

    ``(alpha + pi, pi - beta)`` and ``(alpha, beta)`` describe the same wind
    direction (``u = cos a cos b``, ``v = sin b``, ``w = sin a cos b``), so the
    pressures are the same; a fit started far away can end on such an alias.
    The canonical pair is ``alpha = atan2(w, u)``, ``beta = asin(v)``. Points
    already in range are left untouched.
    """
    a, b = x[:, 1], x[:, 2]
    out = ~((np.abs(b) <= 0.5 * np.pi) & (np.abs(a) <= np.pi))
    if out.any():
        ao, bo = a[out], b[out]
        cb = np.cos(bo)
        x[out, 1] = np.arctan2(np.sin(ao) * cb, np.cos(ao) * cb)
        x[out, 2] = np.arcsin(np.clip(np.sin(bo), -1.0, 1.0))
    return x


def _local_lm(
    prob: _LocalProblem, idx: np.ndarray, x0: FloatArray, iters: int
) -> tuple[FloatArray, FloatArray, FloatArray, np.ndarray]:
    """Levenberg-Marquardt on the instants ``idx`` at once, each stopping on its own.

    An instant stops when its accepted step is below :data:`LOCAL_TOL` of its
    standard deviation (with little damping left), or its step is at rounding
    level, or after ``iters`` iterations; only the instants still iterating are
    evaluated. Angles stay in their canonical range (:func:`_canonical_angles`).

    Returns
    -------
    x : (M, 3)
        The fits.
    r : (M, n)
        Their residuals.
    objective : (M,)
        Their per-instant cost.
    converged : bool (M,)
        Which stopped on a small step rather than on the iteration cap or a
        singular block.
    """
    m = idx.shape[0]
    x = _canonical_angles(np.array(x0, dtype=float, copy=True))
    r, jac = prob.residuals(idx, x)
    cost = prob.objective(idx, r, x)
    lam = np.full(m, 1e-3)
    conv = np.zeros(m, dtype=bool)
    act = np.arange(m)
    w, x_info, mu = prob.w[idx], prob.x_info[idx], prob.mu[idx]
    for _ in range(iters):
        if act.size == 0:
            break
        step = np.empty((act.size, 3))
        sig = np.empty((act.size, 3))
        ok = np.empty(act.size, dtype=bool)
        _lm_step_kernel(
            np.ascontiguousarray(jac[act]),
            np.ascontiguousarray(w[act]),
            np.ascontiguousarray(r[act]),
            np.ascontiguousarray(x_info[act]),
            np.ascontiguousarray(mu[act] - x[act]),
            np.ascontiguousarray(lam[act]),
            step,
            sig,
            ok,
        )
        trial = _canonical_angles(x[act] + step)
        trial[:, 0] = np.maximum(trial[:, 0], MACH_MIN)
        r_t, jac_t = prob.residuals(idx[act], trial)
        cost_t = prob.objective(idx[act], r_t, trial)
        better = cost_t <= cost[act]
        acc = act[better]
        x[acc] = trial[better]
        cost[acc] = cost_t[better]
        r[acc] = r_t[better]
        jac[acc] = jac_t[better]
        tiny = np.all(np.abs(step) <= 1e-10 * (1.0 + np.abs(x[act])), axis=1)
        small = better & (lam[act] <= 1e-2) & np.all(np.abs(step) <= LOCAL_TOL * sig, axis=1)
        lam[act] = np.where(better, np.maximum(lam[act] / 3.0, 1e-9), lam[act] * 10.0)
        done = tiny | small | ~ok
        conv[act[done & ok]] = True
        act = act[~done]
    return x, r, cost, conv


def _run_ids(t_s: FloatArray, idx: np.ndarray) -> np.ndarray:
    """Contiguous runs of the instants ``idx`` (sorted): a skipped instant or a time gap breaks one.

    A gap is a time step longer than :data:`GAP_FACTOR` times the median step
    (a telemetry dropout); over it the flight may have moved anywhere.
    """
    if idx.shape[0] < 2:
        return np.zeros(idx.shape[0], dtype=np.int64)
    dt = np.diff(t_s[idx])
    typical = float(np.median(dt))
    brk = (np.diff(idx) > 1) | ~(dt <= GAP_FACTOR * typical)
    out: np.ndarray = np.concatenate([[0], np.cumsum(brk)]).astype(np.int64)
    return out


def _seed_positions(run: np.ndarray, stride: int) -> np.ndarray:
    """Positions in ``run`` of each run's first and last instant and of every ``stride``-th."""
    m = run.shape[0]
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    pos = np.arange(m)
    first = np.concatenate([[True], run[1:] != run[:-1]])
    last = np.concatenate([run[1:] != run[:-1], [True]])
    start = np.maximum.accumulate(np.where(first, pos, 0))
    out: np.ndarray = np.flatnonzero(first | last | ((pos - start) % stride == 0))
    return out


def _poor(dcost: FloatArray, reference: FloatArray) -> np.ndarray:
    """Fits left in a poor minimum: data cost per tap above :data:`POOR_COST` times the median."""
    level = POOR_COST * max(float(np.median(reference)), 1.0) if reference.size else np.inf
    out: np.ndarray = ~(dcost <= level)
    return out


def _keep_better(
    fits: _LocalFits,
    prob: _LocalProblem,
    idx: np.ndarray,
    cand: tuple[FloatArray, FloatArray, FloatArray, np.ndarray],
) -> None:
    """Replace the fits of ``idx`` by candidate ones where the candidate's cost is lower."""
    x, r, obj, _ = cand
    better = obj < fits.objective[idx]
    k = idx[better]
    fits.x[k] = x[better]
    fits.r[k] = r[better]
    fits.objective[k] = obj[better]
    fits.dcost[k] = prob.dcost(k, r[better])


def _nearest(sorted_pos: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Index into ``sorted_pos`` (non-empty, increasing) of the element nearest each ``pos``."""
    hi = np.clip(np.searchsorted(sorted_pos, pos), 0, sorted_pos.size - 1)
    lo = np.clip(hi - 1, 0, sorted_pos.size - 1)
    out: np.ndarray = np.where(np.abs(sorted_pos[lo] - pos) <= np.abs(sorted_pos[hi] - pos), lo, hi)
    return out


def _bracketed_starts(
    t_s: FloatArray,
    run: np.ndarray,
    seeds: np.ndarray,
    x_seed: FloatArray,
    rest: np.ndarray,
    x_cold: FloatArray,
) -> FloatArray:
    """Starts of the instants at positions ``rest`` from the seeds at positions ``seeds``.

    Linear in time between the two seeds that bracket an instant in its own
    run; the one seed of its run on one side only; ``x_cold`` with none.
    """
    start = x_cold.copy()
    if seeds.size == 0:
        return start
    hi = np.clip(np.searchsorted(seeds, rest), 0, seeds.size - 1)
    lo = np.clip(hi - 1, 0, seeds.size - 1)
    ok_lo = (seeds[lo] < rest) & (run[seeds[lo]] == run[rest])
    ok_hi = (seeds[hi] > rest) & (run[seeds[hi]] == run[rest])
    tl, th, tr = t_s[seeds[lo]], t_s[seeds[hi]], t_s[rest]
    span = np.where(th > tl, th - tl, 1.0)
    frac = np.clip((tr - tl) / span, 0.0, 1.0)[:, None]
    xl, xh = x_seed[lo], x_seed[hi]
    start = np.where((ok_lo & ok_hi)[:, None], xl + frac * (xh - xl), start)
    start = np.where((ok_lo & ~ok_hi)[:, None], xl, start)
    out: FloatArray = np.where((ok_hi & ~ok_lo)[:, None], xh, start)
    return out


def _solve_locals(
    prob: _LocalProblem,
    todo: np.ndarray,
    valid: np.ndarray,
    x_cold: FloatArray,
    iters: int,
    fits: _LocalFits | None = None,
) -> _LocalFits:
    """Per-instant fits (global parameters fixed) of the valid instants in ``todo``.

    First pass (no earlier ``fits``): every :data:`SEED_STRIDE`-th instant of
    each contiguous run (:func:`_run_ids`), and each run's first and last, are
    fitted from the cold start ``x_cold`` (nose-tap Mach and zero angles, or
    the prior mean) by the full Levenberg-Marquardt of ``iters`` iterations; a
    seed left in a poor minimum restarts from the nearest good seed of its run.
    Every other instant starts from the good seeds that bracket it in its run
    (linear in time: at 11.5 kHz a stride is 2.8 ms, over which the flight
    barely moves) and needs a few iterations (:data:`WARM_ITER` at most).
    Nothing is carried over a gap, nor from a seed with a poor fit.

    Later passes (``fits`` given, after outliers were rejected): the instants
    ``todo`` restart from their own previous fit; the others keep theirs.

    Safety net, every pass: an instant whose warm-started fit did not converge
    or has a poor cost (:func:`_poor`, against the median of all valid
    instants) is refitted from the cold start, and one still poor from its
    neighbour's fit (the previous valid instant); the lowest cost wins.
    """
    n_inst = x_cold.shape[0]
    first = fits is None
    if fits is None:
        n = prob.data.n_taps
        fits = _LocalFits(
            x_cold.copy(), np.zeros((n_inst, n)), np.full(n_inst, np.inf), np.full(n_inst, np.inf)
        )
    idx = np.flatnonzero(todo & valid)
    if idx.size == 0:
        return fits
    cold_done = np.zeros(n_inst, dtype=bool)
    warm = idx
    if first:
        run = _run_ids(prob.data.t_s, idx)
        seeds = _seed_positions(run, SEED_STRIDE)
        si = idx[seeds]
        x, r, obj, conv = _local_lm(prob, si, x_cold[si], iters)
        fits.x[si], fits.r[si], fits.objective[si], fits.dcost[si] = x, r, obj, prob.dcost(si, r)
        cold_done[si] = True
        good = conv & ~_poor(fits.dcost[si], fits.dcost[si])
        if good.any() and not good.all():
            bad = np.flatnonzero(~good)
            near = np.flatnonzero(good)[_nearest(seeds[good], seeds[bad])]
            same = run[seeds[near]] == run[seeds[bad]]
            kb = si[bad[same]]
            _keep_better(fits, prob, kb, _local_lm(prob, kb, fits.x[si[near[same]]], iters))
            good = conv & ~_poor(fits.dcost[si], fits.dcost[si])
        rest = np.setdiff1d(np.arange(idx.size), seeds, assume_unique=True)
        warm = idx[rest]
        start = _bracketed_starts(
            prob.data.t_s[idx], run, seeds[good], fits.x[si[good]], rest, x_cold[warm]
        )
        cap = WARM_ITER
    else:
        start = fits.x[warm]
        cap = iters
    unconverged = np.zeros(n_inst, dtype=bool)
    if warm.size:
        x, r, obj, conv = _local_lm(prob, warm, start, cap)
        fits.x[warm], fits.r[warm], fits.objective[warm] = x, r, obj
        fits.dcost[warm] = prob.dcost(warm, r)
        unconverged[warm[~conv]] = True
    reference = fits.dcost[valid]
    # Safety net 1: the cold start, for warm fits that did not converge or are poor.
    again = idx[(unconverged[idx] | _poor(fits.dcost[idx], reference)) & ~cold_done[idx]]
    if again.size:
        _keep_better(fits, prob, again, _local_lm(prob, again, x_cold[again], iters))
    # Safety net 2: an instant still poor restarts from its neighbour's fit.
    vi = np.flatnonzero(valid)
    bad = _poor(fits.dcost[idx], reference)
    if bad.any() and vi.size > 1:
        pb = np.searchsorted(vi, idx[bad])
        ref = vi[np.where(pb > 0, pb - 1, pb + 1)]
        kb = idx[bad]
        _keep_better(fits, prob, kb, _local_lm(prob, kb, fits.x[ref], iters))
    return fits


def _undetermined(b: FloatArray, w: FloatArray, x_info: FloatArray) -> np.ndarray:
    """Instants whose own data leave (M, alpha, beta) undetermined, (N,) bool.

    The local information ``N_t = B_t^T W_t B_t + Gamma_t^-1`` with the calibration
    known: a standard deviation ``sqrt(diag N_t^-1)`` above :data:`UNDETERMINED_SIGMA`
    in any of the three (an eigen-decomposition of the symmetric 3 x 3 block, which a
    singular ``N_t`` does not break). The calibration's own uncertainty is left out:
    a shot whose scales and biases the data barely separate is not an instant's fault.
    """
    info = np.einsum("ti,tij,tik->tjk", w, b, b)
    info[:, [0, 1, 2], [0, 1, 2]] += x_info
    # A non-finite block (a NaN in the model) is not this test's to judge: the step's own
    # checks stop the solve there, naming it.
    fin = np.all(np.isfinite(info), axis=(1, 2))
    out: np.ndarray = np.zeros(info.shape[0], dtype=bool)
    lam, vec = np.linalg.eigh(info[fin])
    tiny = np.finfo(float).tiny
    var = np.einsum("tjk,tk->tj", vec * vec, 1.0 / np.maximum(lam, tiny))
    out[fin] = np.any(var > UNDETERMINED_SIGMA**2, axis=1)
    return out
