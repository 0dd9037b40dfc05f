"""The batch method's Gauss-Newton iteration over the globals, and the linear responses
of its solution."""

from __future__ import annotations

import dataclasses
import functools
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cevkf.core.linesearch import line_search
from cevkf.core.types import FloatArray
from cevkf.estimators.batch.arrow import _Step, arrow_step
from cevkf.estimators.batch.localfit import (
    UNDETERMINED_SIGMA,
    _LocalProblem,
    _solve_locals,
    _undetermined,
    initial_mach,
)
from cevkf.estimators.batch.model import (
    COST_ROUNDING_ULPS,
    MACH_MIN,
    _cost,
    _Linearisation,
    _linearise,
)
from cevkf.estimators.batch.screen import _common_tap_set, _reject_outliers, _weak_direction_notes
from cevkf.estimators.batch.types import (
    BatchOptions,
    BatchSolution,
    EstimationWarning,
    ModelParameters,
    PressureData,
    Prior,
)
from cevkf.pressure import PressureModel
from cevkf.progress import Task


def solve_batch(
    model: PressureModel,
    data: PressureData,
    *,
    method: str = "minvar",
    prior: Prior,
    options: BatchOptions | None = None,
    progress: Task | None = None,
    model_params: ModelParameters | None = None,
    start: BatchSolution | None = None,
) -> BatchSolution:
    """Estimate (M, alpha, beta) at every instant and, optionally, every tap's scale and bias.

    Parameters
    ----------
    model : PressureModel
        The estimator's pressure model (usually the seven-term series).
    data : PressureData
        Synchronised measurements.
    method : {"ls", "minvar"}
        ``ls``: weighted least squares, no a priori (eq. 6.9); the prior means are
        only the starting point. ``minvar``: minimum variance with a priori on
        both local and global parameters (eqs. 6.10-6.16).
    prior : Prior
        Starting point (both methods) and a priori information (``minvar``).
    options : BatchOptions, optional
        Iteration control; ``estimate_global=False`` keeps scale and bias at the
        prior means (the thesis's first pass "assuming no scale factors or biases").
    progress : Task, optional
        Advanced once per Gauss-Newton iteration (see :mod:`cevkf.progress`).
    model_params : ModelParameters, optional
        Estimate the pressure model's FADS epsilon at these Mach knots as
        further globals, with their a priori (with either method: it is the
        database's own uncertainty). Ignored with ``estimate_global=False``.
    start : BatchSolution, optional
        A solution of a nearby problem (same instants and parameters) to start
        from instead of the prior: its instants' estimates, calibration and model
        parameters. Only the starting point changes, not the answer.

    Notes
    -----
    Every Gauss-Newton step is scaled by :func:`cevkf.core.linesearch.line_search`
    on the total cost (a parabola through the cost along the step, then halving).
    If no fraction lowers it the step is rejected (the current point is kept) and
    the solve stops: converged if the rejected step was already below ``tol``
    sigma everywhere, or if the linearised model's own predicted decrease for the
    whole step is within the cost's rounding (the minimum reached to rounding);
    otherwise ``converged=False`` with the criterion saying so.
    """
    opt = options or BatchOptions()
    if method not in ("ls", "minvar"):
        raise ValueError("method must be 'ls' or 'minvar'")
    t_start = time.perf_counter()
    if progress is not None:
        progress.update(description="per-instant fits")
    notes: list[str] = []
    n_inst, n = data.n_instants, data.n_taps
    w = data.weight.copy()
    use_prior = method == "minvar"
    x_info = prior.x_info(n_inst) if use_prior else np.zeros((n_inst, 3))
    g_info = prior.g_information() if use_prior else np.zeros(2 * n)
    g = prior.g_mean.astype(float).copy()
    names = tuple(getattr(model.layout, "tap_ids", ())) or tuple(str(j) for j in range(n))
    # Taps with no usable sample at all: their calibration is not estimated.
    dead = np.sum(w > 0, axis=0) == 0
    for j in np.flatnonzero(dead):
        notes.append(
            f"tap {names[j]} has no usable sample (dead, saturated or out of range throughout); "
            "excluded, its scale and bias stay at the prior"
        )
    free_g = np.concatenate([~dead, ~dead]) & opt.estimate_global
    mp = model_params if opt.estimate_global else None
    n_theta = 0 if mp is None else mp.prior_sigma.shape[0]
    theta = np.zeros(n_theta)
    theta_info = np.zeros(0) if mp is None else 1.0 / mp.prior_sigma**2

    # Instants with fewer than three usable taps cannot determine (M, alpha, beta).
    n_used = np.sum(w > 0, axis=1)
    valid = n_used >= 3
    if (~valid).any():
        notes.append(f"{int((~valid).sum())} instants have fewer than 3 usable taps; not estimated")
        w[~valid] = 0.0
    # Invalid instants carry no data (w = 0) and so do not couple to g; unit
    # information keeps their local blocks regular.
    x_info[~valid] = 1.0
    lam = getattr(model.layout, "cone_rad", np.zeros(n))
    x = np.zeros((n_inst, 3))
    x[:, 0] = initial_mach(data, lam, g)
    if use_prior:
        # Start from the prior where it is informative.
        informative = np.broadcast_to(np.asarray(prior.x_sigma), (n_inst, 3)) < 1.0
        x = np.where(informative, prior.x_mean, x)
    if start is not None:
        ok = np.all(np.isfinite(start.x), axis=1)
        x[ok] = start.x[ok]
        g = np.where(free_g, start.g, g)
        if start.theta.shape == theta.shape:
            theta = start.theta.copy()
    local = _LocalProblem(
        model,
        data,
        w,
        g,
        prior.x_info(n_inst) if use_prior else np.zeros((n_inst, 3)),
        np.asarray(prior.x_mean, dtype=float) if use_prior else np.zeros((n_inst, 3)),
    )
    fits = _solve_locals(local, valid, valid, x, opt.local_iter)
    n_outliers = 0
    # First outlier screen on the per-instant fits: a spike in one tap cannot be
    # absorbed by three local parameters, so it stands out before the global solve.
    if opt.outlier_sigma > 0:
        w_new, valid, found = _reject_outliers(
            fits.r, w, valid, opt.outlier_sigma, rows=_common_tap_set(w, valid)
        )
        if found:
            n_outliers += found
            changed = np.any(w_new != w, axis=1)
            w = w_new
            local = _LocalProblem(model, data, w, g, local.x_info, local.mu)
            fits = _solve_locals(local, changed, valid, x, opt.local_iter, fits)
            x_info[~valid] = 1.0
    x = fits.x.copy()
    history: list[float] = []
    n_loose = 0
    converged = False
    criterion = "max_iter"
    iterations = 0
    cost_prior = prior if use_prior else None
    x_ref = prior.x_mean if use_prior else None

    prob = _Problem(model, data, mp, w, x_info, g_info, theta_info, prior, cost_prior,
                    use_prior, free_g, x_ref)  # fmt: skip
    total_cost, linearise, normal_step = prob.cost, prob.linearise, prob.step
    lin = linearise(x, g, theta)
    r = data.y_pa - lin.h
    task = progress
    stalled = False
    for _pass in range(3):  # outlier rejection passes
        converged = False
        cost = total_cost(r, x, g, theta)
        for _ in range(opt.max_iter):
            iterations += 1
            history.append(cost)
            if task is not None:
                task.update(
                    completed=min(iterations, opt.max_iter),
                    description=f"Gauss-Newton, cost {cost:.6g}",
                )
            loose = valid & _undetermined(lin.b, w, x_info)
            if loose.any():
                # Instants whose taps leave (M, alpha, beta) undetermined (three taps in a
                # degenerate pattern, say, after lost frames): their Gauss-Newton step is
                # meaningless (tens of radians) and no fraction of the whole step then
                # lowers the cost; without an a priori their local block is singular and
                # there is no step at all. Not estimated, as instants with too few taps
                # are not (decided before the step: the ls method failed on them, "1
                # instants have a singular local block", on 4 of 12 shots with bursts of
                # lost frames and bit errors, tools/variant_matrix.py --faults).
                valid &= ~loose
                w[loose] = 0.0
                x_info[loose] = 1.0
                n_loose += int(loose.sum())
                cost = total_cost(r, x, g, theta)
                history[-1] = cost
            try:
                step = normal_step(lin, r, x, g, theta)
            except np.linalg.LinAlgError as exc:
                raise np.linalg.LinAlgError(
                    f"normal equations are singular ({exc}); scale and bias may not be "
                    "separable from these data without a prior: use method 'minvar'"
                ) from None
            sx = np.sqrt(np.maximum(np.einsum("nii->ni", step.cov_x), 1e-300))
            sg = np.sqrt(np.maximum(np.diag(step.cov_g), 1e-300))
            st = np.sqrt(np.maximum(np.diag(step.cov_t), 1e-300))
            # The line search on the total cost keeps Gauss-Newton from overshooting. A
            # trial within the cost's rounding error of the current one (the model's
            # pressures are exact to a few ulp, so each residual is too) is no increase.
            floor = (
                COST_ROUNDING_ULPS
                * np.finfo(float).eps
                * float(np.sum(w * np.abs(r) * np.abs(lin.h)))
            )
            band = 1e-12 * cost + floor
            trials: dict[float, _Trial] = {}
            along = functools.partial(_trial_cost, prob, step, x, g, theta, trials)
            frac, _ = line_search(along, cost, band)
            if frac == 0.0:
                # No fraction of the step lowers the cost: reject it, keep the current point.
                # At the minimum to rounding if the step is below the tolerance, or if the
                # Gauss-Newton model's own predicted decrease is within the cost's rounding.
                full_small = bool(
                    np.all(np.abs(step.dx[valid]) <= opt.tol * sx[valid])
                    and np.all(np.abs(step.dg[free_g]) <= opt.tol * sg[free_g])
                    and np.all(np.abs(step.dtheta) <= opt.tol * st)
                )
                predicted = cost - _model_cost(lin, r, x, g, theta, step, total_cost)
                converged, criterion = rejected_step_verdict(full_small, predicted, band, cost,
                                                             opt.tol)  # fmt: skip
                stalled = not converged
                break
            tr = trials[frac]
            x, g, theta, lin, r, cost_before, cost = (
                tr.x,
                tr.g,
                tr.theta,
                tr.lin,
                tr.r,
                cost,
                tr.cost,
            )
            small_x = np.all(np.abs(frac * step.dx[valid]) <= opt.tol * sx[valid])
            small_g = np.all(np.abs(frac * step.dg[free_g]) <= opt.tol * sg[free_g]) and np.all(
                np.abs(frac * step.dtheta) <= opt.tol * st
            )
            if small_x and small_g:
                converged, criterion = True, f"|step| < {opt.tol:g} sigma for every parameter"
                break
            if abs(cost_before - cost) <= opt.cost_rtol * max(cost_before, 1.0):
                converged, criterion = True, f"relative cost change < {opt.cost_rtol:g}"
                break
            tiny_x = np.all(np.abs(frac * step.dx[valid]) <= 1e-10 * (1.0 + np.abs(x[valid])))
            tiny_g = np.all(np.abs(frac * step.dg) <= 1e-10 * (1.0 + np.abs(g))) and np.all(
                np.abs(frac * step.dtheta) <= 1e-10
            )
            if tiny_x and tiny_g:
                converged, criterion = True, "step at rounding level (1e-10 relative)"
                break
        if stalled or opt.outlier_sigma <= 0 or not converged:
            break
        w, valid, found = _reject_outliers(r, w, valid, opt.outlier_sigma)
        if not found:
            break
        n_outliers += found
        x_info[~valid] = 1.0
        prob = dataclasses.replace(prob, w=w)
        total_cost, linearise, normal_step = prob.cost, prob.linearise, prob.step
    # Final covariance at the converged point (lin and r are already there).
    final = normal_step(lin, r, x, g, theta)
    # chi2 of the data term alone, against the degrees of freedom of the data
    # (observations minus estimated parameters): chi2/dof ~ 1 when the noise
    # model is right and the prior is not pulling hard.
    cov_x_final = final.cov_x
    if not opt.estimate_global:
        # Calibration held at its prior: its uncertainty still reaches (M, alpha,
        # beta). "Consider" covariance: Cov(x_t) = N_t^-1 + K_t G K_t^T.
        g_var = np.where(np.isfinite(prior.g_sigma), prior.g_sigma**2, 0.0)
        cov_x_final = cov_x_final + np.einsum("tkj,j,tmj->tkm", final.gain, g_var, final.gain)
    bad_x = ~(np.isfinite(x).all(axis=1) & np.isfinite(cov_x_final).all(axis=(1, 2))) & valid
    if bad_x.any() or not (np.isfinite(g).all() and np.isfinite(final.cov_g).all()):
        # Never hand back NaN as an estimate: a non-finite value means the solve failed.
        raise np.linalg.LinAlgError(
            f"non-finite estimates or covariances at {int(bad_x.sum())} instants"
            + ("" if np.isfinite(final.cov_g).all() else " and in the calibration")
        )
    chi2 = float(np.sum(w * r * r))
    dof = int(np.sum(w > 0)) - 3 * int(valid.sum()) - int(free_g.sum()) - n_theta
    n_used = np.sum(w > 0, axis=1)
    if n_outliers:
        notes.append(f"{n_outliers} samples rejected as outliers (> {opt.outlier_sigma:g} sigma)")
    if n_loose:
        notes.append(
            f"{n_loose} instants not estimated: their taps leave Mach, alpha or beta "
            f"undetermined (sigma above {UNDETERMINED_SIGMA[0]:g} in Mach or "
            f"{np.degrees(UNDETERMINED_SIGMA[1]):.0f} deg in alpha or beta)"
        )
    notes += _weak_direction_notes(final.cov_g, lin.p, w, free_g, n, use_prior, names)
    for note in notes:
        warnings.warn(note, EstimationWarning, stacklevel=2)
    x_out = np.where(valid[:, None], x, np.nan)
    cov_x = np.where(valid[:, None, None], cov_x_final, np.nan)
    resid = np.where(w > 0, r, np.nan)
    # Parameters held at the prior report the prior's variance (the one the consider
    # covariance above carried), not zero: their value is known only that well.
    g_cov = final.cov_g.copy()
    fixed = np.flatnonzero(~free_g)
    g_cov[fixed, :] = 0.0
    g_cov[:, fixed] = 0.0
    g_cov[fixed, fixed] = np.where(np.isfinite(prior.g_sigma), prior.g_sigma**2, 0.0)[fixed]
    return BatchSolution(
        method=method,
        x=x_out,
        x_cov=cov_x,
        g=g,
        g_cov=g_cov,
        residual_pa=resid,
        valid=valid,
        n_used=n_used,
        iterations=iterations,
        converged=converged,
        criterion=criterion,
        chi2=chi2,
        dof=dof,
        timing_s=time.perf_counter() - t_start,
        n_outliers=n_outliers,
        warnings=notes,
        history=history,
        g_estimated=free_g.copy(),
        theta=theta.copy(),
        theta_cov=final.cov_t,
        g_theta_cov=final.cov_gt,
        x_theta_cov=(
            np.where(valid[:, None, None], final.cov_xt, np.nan)
            if n_theta
            else np.zeros((n_inst, 3, 0))
        ),
    )


@dataclass(frozen=True)
class _Problem:
    """The batch problem at fixed sample weights: its cost, linearisation and normal step.

    ``w`` and ``x_info`` are the solver's own arrays (an instant the solver drops is
    zeroed in them in place); ``prior_cost`` is None for least squares, and ``x_ref``
    the local prior means (None: each instant's own value, as without a priori).
    """

    model: PressureModel
    data: PressureData
    mp: ModelParameters | None
    w: FloatArray
    x_info: FloatArray
    g_info: FloatArray
    theta_info: FloatArray
    prior: Prior
    prior_cost: Prior | None
    use_prior: bool
    free_g: np.ndarray
    x_ref: FloatArray | None

    def model_of(self, theta: FloatArray) -> PressureModel:
        """The pressure model with the model parameters ``theta`` applied."""
        return self.model if self.mp is None else self.mp.corrected(self.model, theta)

    def cost(self, r: FloatArray, x: FloatArray, g: FloatArray, theta: FloatArray) -> float:
        """Weighted squared residuals ``r`` plus the priors' terms at ``(x, g, theta)``."""
        c = _cost(r, self.w, x, g, self.prior_cost, self.x_info if self.use_prior else None,
                  self.g_info if self.use_prior else None).sum()  # fmt: skip
        return float(c + np.sum(self.theta_info * theta * theta))

    def linearise(self, x: FloatArray, g: FloatArray, theta: FloatArray) -> _Linearisation:
        """Predicted readings and their derivatives at ``(x, g, theta)``."""
        return _linearise(self.model_of(theta), self.data, x, g, self.mp is not None)

    def step(
        self, lin: _Linearisation, r: FloatArray, x: FloatArray, g: FloatArray, theta: FloatArray
    ) -> _Step:
        """The Gauss-Newton step and covariances by the block-arrow back-substitution."""
        # Without a priori the local prior terms vanish: x_info is zero except on
        # invalid instants, whose reference is then their own value.
        return arrow_step(lin.p, lin.b, self.w, r, x, g, self.x_info,
                          x if self.x_ref is None else self.x_ref, self.g_info,
                          self.prior.g_mean, self.free_g, lin_e=lin.e, theta=theta,
                          theta_info=self.theta_info)  # fmt: skip


@dataclass(frozen=True)
class _Trial:
    """A point of the line search and what was computed there."""

    x: FloatArray
    g: FloatArray
    theta: FloatArray
    lin: _Linearisation
    r: FloatArray
    cost: float


def _trial_cost(
    prob: _Problem,
    step: _Step,
    x: FloatArray,
    g: FloatArray,
    theta: FloatArray,
    trials: dict[float, _Trial],
    t: float,
) -> float:
    """The cost a fraction ``t`` along ``step`` (Mach kept above :data:`MACH_MIN`), kept in
    ``trials`` for the point the line search takes."""
    x_t = x + t * step.dx
    x_t[:, 0] = np.maximum(x_t[:, 0], MACH_MIN)
    g_t = g + t * step.dg
    th_t = theta + t * step.dtheta
    lin_t = prob.linearise(x_t, g_t, th_t)
    r_t = prob.data.y_pa - lin_t.h
    c_t = prob.cost(r_t, x_t, g_t, th_t)
    trials[t] = _Trial(x_t, g_t, th_t, lin_t, r_t, c_t)
    return c_t


def rejected_step_verdict(
    full_small: bool, predicted: float, band: float, cost: float, tol: float
) -> tuple[bool, str]:
    """Whether a step no fraction of which lowered the cost ends the iteration converged.

    At the minimum to rounding if the whole step is below the tolerance
    (``full_small``), or if the Gauss-Newton model's own predicted decrease is within
    the cost's rounding ``band``; otherwise the line search failed. Returns
    (converged, the criterion as the solution reports it).
    """
    if full_small:
        return True, f"|step| < {tol:g} sigma for every parameter (cost flat to rounding)"
    if predicted <= band:
        return True, (f"cost at its minimum to rounding (the step's predicted decrease "
                      f"{predicted:.3g} is within the cost's rounding {band:.3g})")  # fmt: skip
    return False, (f"line search failed: no fraction of the step lowered the cost {cost:.6g} "
                   f"(its predicted decrease {predicted:.3g}); the step was rejected")  # fmt: skip


def linear_responses(
    model: PressureModel,
    data: PressureData,
    sol: BatchSolution,
    deltas_pa: list[FloatArray],
    *,
    method: str = "minvar",
    prior: Prior,
    model_params: ModelParameters | None = None,
    steps: int = 1,
) -> list[BatchSolution]:
    """The solution's response to each change of the readings.

    For a change ``delta`` (N, n; Pa) of the readings, the Gauss-Newton step from the
    converged solution with the residuals replaced by ``delta`` and the priors' pulls
    by zero: ``d = (J^T W J + Gamma^-1)^-1 J^T W delta`` over every local and global
    parameter, by the same block-arrow back-substitution as :func:`solve_batch`. At the
    minimum the residuals' own gradient vanishes, so this is the first Gauss-Newton
    step of the perturbed problem from the solution (one linearisation for every
    change, where a new solve per change would re-fit every instant first). The
    solution's own samples (its finite residuals) and instants; the others do not move.

    ``steps > 1`` takes that many Gauss-Newton steps of the perturbed problem in all
    (each relinearised where the last ended, its residuals the perturbed readings'):
    where the residuals are large (a model error well above the noise) the normal
    matrix ``J^T W J`` leaves out the cost's curvature ``sum r d2h`` and the first step
    alone can miss the response by more than half; the next steps restore it.

    Returns
    -------
    list of BatchSolution
        ``sol`` with ``x``, ``g`` and ``theta`` moved by each response (NaN instants
        stay NaN); the covariances are the solution's.
    """
    n_inst, n = data.n_instants, data.n_taps
    use_prior = method == "minvar"
    valid = np.asarray(sol.valid, dtype=bool)
    w = np.where(np.isfinite(sol.residual_pa) & valid[:, None], data.weight, 0.0)
    x_info = prior.x_info(n_inst).copy() if use_prior else np.zeros((n_inst, 3))
    x_info[~valid] = 1.0  # no data there: a regular local block that stays put
    g_info = prior.g_information() if use_prior else np.zeros((2 * n, 2 * n))
    free_g = (
        np.asarray(sol.g_estimated, dtype=bool)
        if sol.g_estimated.size
        else np.zeros(2 * n, dtype=bool)
    )
    mp = model_params if sol.theta.size else None

    def linearise(x: FloatArray, g: FloatArray, theta: FloatArray) -> _Linearisation:
        return _linearise(model if mp is None else mp.corrected(model, theta), data, x, g,
                          mp is not None)  # fmt: skip

    x = np.where(valid[:, None], sol.x, np.array([1.0, 0.0, 0.0]))
    lin = linearise(x, sol.g, sol.theta)
    theta_info = np.zeros(0) if mp is None else 1.0 / mp.prior_sigma**2
    zero_theta = np.zeros(sol.theta.shape[0])
    x_ref = np.where(valid[:, None], prior.x_mean, x) if use_prior else x
    out = []
    for delta in deltas_pa:
        d = np.asarray(delta, dtype=float)
        r = np.where(w > 0, d, 0.0)
        step = arrow_step(lin.p, lin.b, w, r, x, sol.g, x_info, x, g_info, sol.g, free_g,
                          lin_e=lin.e, theta=zero_theta, theta_info=theta_info)  # fmt: skip
        xk, gk = x + step.dx, sol.g + step.dg
        tk = sol.theta + step.dtheta if step.dtheta.size else sol.theta
        y = np.where(w > 0, data.y_pa + d, 0.0)
        for _ in range(steps - 1):
            xk[:, 0] = np.maximum(xk[:, 0], MACH_MIN)
            lk = linearise(xk, gk, tk)
            rk = np.where(w > 0, y - lk.h, 0.0)
            # Without a priori (ls) g_info is zero and the prior means do not enter.
            sk = arrow_step(lk.p, lk.b, w, rk, xk, gk, x_info, x_ref, g_info, prior.g_mean,
                            free_g, lin_e=lk.e, theta=tk, theta_info=theta_info)  # fmt: skip
            xk, gk = xk + sk.dx, gk + sk.dg
            tk = tk + sk.dtheta if sk.dtheta.size else tk
        x_out = np.where(valid[:, None], xk, np.nan)
        out.append(dataclasses.replace(sol, x=x_out, g=gk, theta=tk))
    return out


def _model_cost(
    lin: _Linearisation,
    r: FloatArray,
    x: FloatArray,
    g: FloatArray,
    theta: FloatArray,
    step: _Step,
    total_cost: Callable[[FloatArray, FloatArray, FloatArray, FloatArray], float],
) -> float:
    """The cost the linearised model predicts after the whole step (the priors are
    quadratic, so exact; the residuals ``r - J step``)."""
    n = g.shape[0] // 2
    jd = np.einsum("tik,tk->ti", lin.b, step.dx) + lin.p * step.dg[:n] + step.dg[n:]
    if lin.e is not None and step.dtheta.size:
        jd = jd + np.einsum("tim,m->ti", lin.e, step.dtheta)
    return float(total_cost(r - jd, x + step.dx, g + step.dg, theta + step.dtheta))
