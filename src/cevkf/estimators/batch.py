"""The thesis's batch estimators (chapter 6), with the memory-saving back-substitution.

Measurement model (eq. 6.1), tap ``i`` at instant ``t``::

    y_ti = s_i P_i(M_t, alpha_t, beta_t; P_inf,t) + b_i + e_ti,   e_ti ~ N(0, sigma_i^2)

Local parameters ``x_t = (M, alpha, beta)``, global ``g = (s_1..s_n, b_1..b_n)``.
Each Gauss-Newton step linearises ``y_t = A_t dg + B_t dx_t + e_t`` with
``A_t = [diag(P_t), I]`` and ``B_t = diag(s) dP/dx``, and solves the block-arrow
normal equations by eliminating every ``dx_t`` (a Schur complement: eqs.
6.6-6.9 without a priori, 6.12-6.16 with it)::

    S dg = sum_t [A^T W r_t - A^T W B N_t^-1 rho_t] + G^-1 (mu_g - g)
    S    = sum_t [A^T W A - A^T W B N_t^-1 B^T W A] + G^-1
    N_t  = B^T W B + Gamma_t^-1,    rho_t = B^T W r_t + Gamma_t^-1 (mu_t - x_t)
    dx_t = N_t^-1 (rho_t - B^T W A dg)

so memory is O(N n + n^2); the dense Jacobian is never formed. Covariances
come from the same blocks: ``Cov(g) = S^-1`` and
``Cov(x_t) = N_t^-1 + K_t Cov(g) K_t^T`` with ``K_t = N_t^-1 B^T W A``.

Least squares (``method="ls"``) is the same with ``G^-1 = Gamma_t^-1 = 0``.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
from scipy.linalg import cho_factor, cho_solve

from cevkf.core.flow import mach_from_stagnation_ratio
from cevkf.core.linalg import chol3, chol3_inverse, chol3_solve
from cevkf.core.linesearch import line_search
from cevkf.core.modelerror import shape_names
from cevkf.core.types import FloatArray
from cevkf.pressure import EpsilonCorrectedModel, PressureModel, tap_pressures
from cevkf.progress import Task

MACH_MIN = 0.05
# Rounding of the cost: sum of w |r| dh with dh ~ this many ulp of the predicted pressure
# (both the current and the trial point carry it).
COST_ROUNDING_ULPS = 32.0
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


class EstimationWarning(UserWarning):
    """A weak or degenerate direction the data cannot resolve on their own."""


@dataclass(frozen=True)
class PressureData:
    """Synchronised tap pressures: one row per instant.

    Attributes
    ----------
    t_s : ndarray (N,)
        Instants.
    y_pa : ndarray (N, n)
        Measured pressures.
    weight : ndarray (N, n)
        ``1 / sigma^2`` per sample (1/Pa^2); 0 marks an unusable sample
        (saturated, dropped, rejected as an outlier).
    p_inf_pa : ndarray (N,)
        Ambient static pressure at each instant.
    """

    t_s: FloatArray
    y_pa: FloatArray
    weight: FloatArray
    p_inf_pa: FloatArray

    @property
    def n_instants(self) -> int:
        """N."""
        return int(self.y_pa.shape[0])

    @property
    def n_taps(self) -> int:
        """n."""
        return int(self.y_pa.shape[1])


@dataclass(frozen=True)
class Prior:
    """A priori means and standard deviations (eq. 6.10).

    ``x_mean`` (N, 3) and ``x_sigma`` (3,) or (N, 3) are for (M, alpha, beta)
    in (1, rad, rad); ``g_mean`` and ``g_sigma`` (2n,) for (s_1..s_n, b_1..b_n).
    A sigma of ``inf`` means no prior on that parameter.
    """

    x_mean: FloatArray
    x_sigma: FloatArray
    g_mean: FloatArray
    g_sigma: FloatArray
    # The calibration's full covariance (2n, 2n) when its scales and biases are
    # correlated a priori (the transducers' static error shifts each tap's local
    # line along a correlated direction: cevkf.pipeline.models.static_error); None: the
    # diagonal of g_sigma. Its diagonal is g_sigma squared.
    g_cov: FloatArray | None = None

    def x_info(self, n: int) -> FloatArray:
        """Diagonal of ``Gamma_t^-1``, (N, 3)."""
        sig = np.broadcast_to(np.asarray(self.x_sigma, dtype=float), (n, 3))
        out: FloatArray = 1.0 / (sig * sig)
        return out

    def g_info(self) -> FloatArray:
        """Diagonal of ``G^-1``, (2n,) (of the diagonal a priori: see :meth:`g_information`)."""
        return 1.0 / (self.g_sigma * self.g_sigma)

    def g_covariance(self) -> FloatArray:
        """The calibration's a priori covariance ``G`` (2n, 2n)."""
        if self.g_cov is not None:
            return np.asarray(self.g_cov, dtype=float)
        return np.diag(np.asarray(self.g_sigma, dtype=float) ** 2)

    def g_information(self) -> FloatArray:
        """``G^-1`` (2n, 2n): by a Cholesky solve with a full ``g_cov``; zero where a
        sigma is infinite (no prior) with the diagonal one."""
        if self.g_cov is None:
            return np.diag(self.g_info())
        c = np.asarray(self.g_cov, dtype=float)
        out: FloatArray = cho_solve(cho_factor(c, lower=True), np.eye(c.shape[0]))
        return 0.5 * (out + out.T)


@dataclass(frozen=True)
class BatchOptions:
    """Iteration control.

    Convergence: every parameter's last step is below ``tol`` times its
    standard deviation (``|dx| < tol sigma_x`` and ``|dg| < tol sigma_g``),
    or the cost changed by less than ``cost_rtol`` relatively, or every step is
    at rounding level (``1e-10`` relative to the parameter).
    """

    max_iter: int = 200
    tol: float = 1e-4
    cost_rtol: float = 1e-12
    local_iter: int = 40
    outlier_sigma: float = 6.0
    estimate_global: bool = True


@dataclass(frozen=True)
class ModelParameters:
    """Pressure-model parameters estimated as globals: the FADS epsilon at Mach knots,
    then ``n_shapes`` shape coefficients at ``shape_knots`` (shape-major).

    ``eps(M)`` and each ``c_k(M)`` pass smoothly through their knot values (see
    :class:`cevkf.pressure.EpsilonCorrectedModel`), with zero-mean a priori of
    one-sigma ``sigma`` at every epsilon knot and ``shape_sigma`` at every shape knot.
    """

    knots: FloatArray
    sigma: FloatArray
    shape_knots: FloatArray = field(default_factory=lambda: np.zeros(0))
    n_shapes: int = 0
    shape_sigma: float = 0.02

    def __post_init__(self) -> None:
        if self.knots.shape != self.sigma.shape or self.knots.ndim != 1:
            raise ValueError("one a priori sigma per Mach knot")
        for kn in (self.knots, self.shape_knots):
            if kn.shape[0] > 1 and np.any(np.diff(kn) <= 0):
                raise ValueError("Mach knots must be strictly increasing")
        if self.n_shapes and not (np.isfinite(self.shape_sigma) and self.shape_sigma > 0):
            raise ValueError("a priori sigmas must be positive and finite")
        if not np.all(np.isfinite(self.sigma) & (self.sigma > 0)):
            raise ValueError("a priori sigmas must be positive and finite")

    @property
    def n_shape_terms(self) -> int:
        """Number of shape coefficients."""
        return self.n_shapes * int(self.shape_knots.shape[0])

    @property
    def prior_sigma(self) -> FloatArray:
        """A priori one-sigma of every parameter (m,)."""
        out: FloatArray = np.concatenate([self.sigma, np.full(self.n_shape_terms,
                                                              self.shape_sigma)])  # fmt: skip
        return out

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names (as the streaming estimators' states)."""
        eps = [f"fads_epsilon_{b}" for b in range(self.knots.shape[0])]
        return (*eps, *shape_names(self.n_shapes, int(self.shape_knots.shape[0])))

    @property
    def mach(self) -> FloatArray:
        """The knot Mach of every parameter (m,)."""
        out: FloatArray = np.concatenate([self.knots, np.tile(self.shape_knots, self.n_shapes)])
        return out

    def corrected(self, model: PressureModel, theta: FloatArray) -> EpsilonCorrectedModel:
        """``model`` with these parameters at ``theta``."""
        return EpsilonCorrectedModel(model, self.knots, theta, self.shape_knots, self.n_shapes)


@dataclass(frozen=True)
class BatchSolution:
    """Result of a batch solve.

    ``x`` and ``x_cov`` are (N, 3) and (N, 3, 3) in (1, rad, rad); ``g`` and
    ``g_cov`` are (2n,) and (2n, 2n) for (s..., b...). Instants with fewer than
    three usable taps are not estimated: ``valid`` is False there and their
    values are NaN.

    Global parameters that were not estimated (``g_estimated`` False: all of
    them with ``estimate_global=False``, or a dead tap's) stay at the prior
    mean, and ``g_cov`` holds the prior variance for them — the variance the
    consider covariance of ``x_cov`` carried — with no correlation.
    """

    method: str
    x: FloatArray
    x_cov: FloatArray
    g: FloatArray
    g_cov: FloatArray
    residual_pa: FloatArray
    valid: np.ndarray
    n_used: np.ndarray
    iterations: int
    converged: bool
    criterion: str
    chi2: float
    dof: int
    timing_s: float
    n_outliers: int
    warnings: list[str] = field(default_factory=list)
    history: list[float] = field(default_factory=list)
    g_estimated: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    # Model parameters (none unless asked for): estimates (m,), covariance (m, m), and
    # their covariances with the calibration (2n, m) and with every instant (N, 3, m).
    theta: FloatArray = field(default_factory=lambda: np.zeros(0))
    theta_cov: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    g_theta_cov: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    x_theta_cov: FloatArray = field(default_factory=lambda: np.zeros((0, 3, 0)))

    @property
    def scale(self) -> FloatArray:
        """Per-tap scale factors."""
        return self.g[: self.g.shape[0] // 2]

    @property
    def bias_pa(self) -> FloatArray:
        """Per-tap biases (Pa)."""
        return self.g[self.g.shape[0] // 2 :]

    @property
    def x_sigma(self) -> FloatArray:
        """One-sigma of (M, alpha, beta), (N, 3)."""
        out: FloatArray = np.sqrt(np.maximum(np.einsum("nii->ni", self.x_cov), 0.0))
        return out

    @property
    def g_sigma(self) -> FloatArray:
        """One-sigma of the global parameters, (2n,)."""
        return np.sqrt(np.maximum(np.diag(self.g_cov), 0.0))


@dataclass(frozen=True)
class _Linearisation:
    h: FloatArray  # (N, n) predicted measurement
    p: FloatArray  # (N, n) model pressure (dh/ds)
    b: FloatArray  # (N, n, 3) dh/dx
    e: FloatArray | None = None  # (N, n, m) dh/dtheta of the model parameters


def _model_at(
    model: PressureModel,
    p_inf_pa: FloatArray,
    x: FloatArray,
    g: FloatArray,
    with_theta: bool = False,
) -> _Linearisation:
    """Predicted measurements ``s P + b``, ``P`` and ``dh/dx`` at the instants' ``x`` (M, 3).

    ``with_theta`` (an :class:`~cevkf.pressure.EpsilonCorrectedModel`): also
    ``dh/dtheta = s dP/dtheta``.
    """
    n = g.shape[0] // 2
    s, bias = g[:n], g[n:]
    tp = tap_pressures(model, x[:, 0], x[:, 1], x[:, 2], p_inf_pa)
    jac = tp.jacobian()
    jac *= s[None, :, None]
    e = None
    if with_theta:
        assert isinstance(model, EpsilonCorrectedModel)
        q = 0.5 * model.gamma * np.asarray(p_inf_pa, dtype=float) * x[:, 0] ** 2
        e = model.cp_theta(x[:, 0], x[:, 1], x[:, 2])
        e *= (q[:, None] * s[None, :])[..., None]
    return _Linearisation(s * tp.p_pa + bias, tp.p_pa, jac, e)


def _linearise(
    model: PressureModel,
    data: PressureData,
    x: FloatArray,
    g: FloatArray,
    with_theta: bool = False,
) -> _Linearisation:
    return _model_at(model, data.p_inf_pa, x, g, with_theta)


def _cost(
    r: FloatArray,
    w: FloatArray,
    x: FloatArray,
    g: FloatArray,
    prior: Prior | None,
    x_info: FloatArray | None,
    g_info: FloatArray | None,
) -> FloatArray:
    """Per-instant cost (N,) plus the global prior term spread evenly."""
    c = np.sum(w * r * r, axis=1)
    if prior is not None and x_info is not None:
        dx = x - prior.x_mean
        c = c + np.sum(x_info * dx * dx, axis=1)
    if prior is not None and g_info is not None:
        dg = g - prior.g_mean
        quad = dg @ g_info @ dg if g_info.ndim == 2 else np.sum(g_info * dg * dg)
        c = c + float(quad) / max(c.shape[0], 1)
    out: FloatArray = c
    return out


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


@dataclass(frozen=True)
class _Step:
    dg: FloatArray
    dx: FloatArray
    cov_g: FloatArray
    cov_x: FloatArray
    v: FloatArray  # (N, 3, n) N_t^-1 w_i B_i: the bias columns of the gain
    p: FloatArray  # (N, n) model pressure: the scale columns are P_i v_i
    # Model parameters (none: m = 0): their step, covariances with g and themselves, the
    # per-instant gain N_t^-1 B^T W E (N, 3, m) and Cov(x_t, theta) (N, 3, m).
    dtheta: FloatArray = field(default_factory=lambda: np.zeros(0))
    cov_gt: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    cov_t: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    vf: FloatArray = field(default_factory=lambda: np.zeros((0, 3, 0)))
    cov_xt: FloatArray = field(default_factory=lambda: np.zeros((0, 3, 0)))

    @property
    def gain(self) -> FloatArray:
        """``K_t = N_t^-1 B^T W A``, (N, 3, 2n): ``dx_t = N_t^-1 rho_t - K_t dg``."""
        out: FloatArray = np.concatenate([self.v * self.p[:, None, :], self.v], axis=2)
        return out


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
    lam, vec = np.linalg.eigh(info)
    tiny = np.finfo(float).tiny
    var = np.einsum("tjk,tk->tj", vec * vec, 1.0 / np.maximum(lam, tiny))
    out: np.ndarray = np.any(var > UNDETERMINED_SIGMA**2, axis=1)
    return out


# Instants per chunk of the compiled block-arrow kernels: the chunks (not the
# threads) fix the order of the sums, so results do not depend on the thread count.
_CHUNK = 256
_MAX_CHUNKS = 64


def _n_chunks(n_inst: int) -> int:
    return max(1, min(n_inst // _CHUNK, _MAX_CHUNKS))


@numba.njit(cache=True)
def _arrow_reduce_chunk(
    lo: int,
    hi: int,
    p: FloatArray,
    jac: FloatArray,
    w: FloatArray,
    r: FloatArray,
    x_info: FloatArray,
    x_dev: FloatArray,
    vout: FloatArray,
    n_rho: FloatArray,
    n_inv: FloatArray,
    ok: np.ndarray,
    s_acc: FloatArray,
    rhs_acc: FloatArray,
) -> None:
    """Instants ``lo:hi`` of :func:`_arrow_reduce_kernel`; sums go to ``s_acc``, ``rhs_acc``.

    With ``u_i = w_i B_i`` (the bias row of ``C_t = A^T W B``; the scale row is
    ``P_i u_i``) and ``v_i = N_t^-1 u_i``, the instant's share of the reduced
    matrix is ``-P_i P_j u_i.v_j`` (scale-scale), ``-P_i u_i.v_j`` (scale-bias)
    and ``-u_i.v_j`` (bias-bias), plus the data terms of ``A^T W A``. Only the
    upper triangle of ``s_acc`` is accumulated.
    """
    n = p.shape[1]
    u = np.zeros((n, 3))
    v = np.zeros((n, 3))
    for t in range(lo, hi):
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
                u[i, 0] = 0.0
                u[i, 1] = 0.0
                u[i, 2] = 0.0
                continue
            b0 = jac[t, i, 0]
            b1 = jac[t, i, 1]
            b2 = jac[t, i, 2]
            u0 = wi * b0
            u1 = wi * b1
            u2 = wi * b2
            u[i, 0] = u0
            u[i, 1] = u1
            u[i, 2] = u2
            a00 += u0 * b0
            a10 += u1 * b0
            a11 += u1 * b1
            a20 += u2 * b0
            a21 += u2 * b1
            a22 += u2 * b2
            ri = r[t, i]
            pi = p[t, i]
            g0 += u0 * ri
            g1 += u1 * ri
            g2 += u2 * ri
            wp = wi * pi
            s_acc[i, i] += wp * pi
            s_acc[i, n + i] += wp
            s_acc[n + i, n + i] += wi
            rhs_acc[i] += wp * ri
            rhs_acc[n + i] += wi * ri
        good, f = chol3(a00, a10, a11, a20, a21, a22)
        ok[t] = good
        if not good:
            continue
        c00, c10, c11, c20, c21, c22 = chol3_inverse(f)
        n_inv[t, 0, 0] = c00
        n_inv[t, 1, 0] = c10
        n_inv[t, 0, 1] = c10
        n_inv[t, 1, 1] = c11
        n_inv[t, 2, 0] = c20
        n_inv[t, 0, 2] = c20
        n_inv[t, 2, 1] = c21
        n_inv[t, 1, 2] = c21
        n_inv[t, 2, 2] = c22
        q0, q1, q2 = chol3_solve(f, g0, g1, g2)
        n_rho[t, 0] = q0
        n_rho[t, 1] = q1
        n_rho[t, 2] = q2
        for i in range(n):
            v0, v1, v2 = chol3_solve(f, u[i, 0], u[i, 1], u[i, 2])
            v[i, 0] = v0
            v[i, 1] = v1
            v[i, 2] = v2
            pi = p[t, i]
            vout[t, 0, i] = v0
            vout[t, 1, i] = v1
            vout[t, 2, i] = v2
            d = u[i, 0] * q0 + u[i, 1] * q1 + u[i, 2] * q2
            rhs_acc[i] -= pi * d
            rhs_acc[n + i] -= d
        for i in range(n):
            pi = p[t, i]
            for j in range(i, n):
                q = u[i, 0] * v[j, 0] + u[i, 1] * v[j, 1] + u[i, 2] * v[j, 2]
                pj = p[t, j]
                s_acc[i, j] -= pi * pj * q
                s_acc[n + i, n + j] -= q
                s_acc[i, n + j] -= pi * q
                if j > i:
                    s_acc[j, n + i] -= pj * q


@numba.njit(cache=True, parallel=True)
def _arrow_reduce_kernel(
    p: FloatArray,
    jac: FloatArray,
    w: FloatArray,
    r: FloatArray,
    x_info: FloatArray,
    x_dev: FloatArray,
    v: FloatArray,
    n_rho: FloatArray,
    n_inv: FloatArray,
    ok: np.ndarray,
    s_part: FloatArray,
    rhs_part: FloatArray,
) -> None:
    """Per-instant blocks and the chunks' shares of the reduced system (see :func:`arrow_step`).

    Writes ``v_i = N_t^-1 w_i B_i`` (N, 3, n) — the gain ``K_t = N_t^-1 C_t^T``
    is ``[P_i v_i, v_i]`` — ``N_t^-1 rho_t`` (N, 3), ``N_t^-1``
    (N, 3, 3) and ``ok`` (``N_t`` positive definite); ``s_part`` (chunks, 2n,
    2n) and ``rhs_part`` (chunks, 2n) receive each chunk's sums (zeroed here).
    """
    n_inst = p.shape[0]
    n_chunks = s_part.shape[0]
    for c in numba.prange(n_chunks):
        lo = c * n_inst // n_chunks
        hi = (c + 1) * n_inst // n_chunks
        s_part[c, :, :] = 0.0
        rhs_part[c, :] = 0.0
        _arrow_reduce_chunk(
            lo, hi, p, jac, w, r, x_info, x_dev, v, n_rho, n_inv, ok, s_part[c], rhs_part[c]
        )


@numba.njit(cache=True, parallel=True)
def _arrow_back_kernel(
    v: FloatArray,
    p: FloatArray,
    n_rho: FloatArray,
    n_inv: FloatArray,
    dg: FloatArray,
    cov_g: FloatArray,
    n_chunks: int,
    dx: FloatArray,
    cov_x: FloatArray,
) -> None:
    """Back-substitution ``dx_t = N_t^-1 rho_t - K_t dg``; ``Cov(x_t) = N_t^-1 + K_t Cov(g) K_t^T``.

    ``K_t = [P_i v_i, v_i]`` (3, 2n) from ``v`` (N, 3, n) and ``p`` (N, n) of
    :func:`_arrow_reduce_kernel`: with ``D_t = P Cov(g)[s, :] + Cov(g)[b, :]``
    (n, 2n), ``K_t Cov(g) = v_t D_t``.
    """
    n_inst, n = p.shape
    m = 2 * n
    for c in numba.prange(n_chunks):
        lo = c * n_inst // n_chunks
        hi = (c + 1) * n_inst // n_chunks
        d = np.empty((n, m))
        tmp = np.empty((3, m))
        for t in range(lo, hi):
            for i in range(n):
                pi = p[t, i]
                for col in range(m):
                    d[i, col] = pi * cov_g[i, col] + cov_g[n + i, col]
            for k in range(3):
                acc = n_rho[t, k]
                for col in range(m):
                    tmp[k, col] = 0.0
                for i in range(n):
                    vki = v[t, k, i]
                    acc -= vki * (p[t, i] * dg[i] + dg[n + i])
                    for col in range(m):
                        tmp[k, col] += vki * d[i, col]
                dx[t, k] = acc
            # (K Cov(g) K^T)[k, q] = tmp_k . K_q with K_q = [P v_q, v_q].
            for k in range(3):
                for q in range(k, 3):
                    s = 0.0
                    for i in range(n):
                        pi = p[t, i]
                        s += (tmp[k, i] * pi + tmp[k, n + i]) * v[t, q, i]
                        s += (tmp[q, i] * pi + tmp[q, n + i]) * v[t, k, i]
                    e = 0.5 * (n_inv[t, k, q] + n_inv[t, q, k]) + 0.5 * s
                    cov_x[t, k, q] = e
                    cov_x[t, q, k] = e


def arrow_step(
    lin_p: FloatArray,
    lin_b: FloatArray,
    w: FloatArray,
    r: FloatArray,
    x: FloatArray,
    g: FloatArray,
    x_info: FloatArray,
    x_mean: FloatArray,
    g_info: FloatArray,
    g_mean: FloatArray,
    free_g: np.ndarray,
    lin_e: FloatArray | None = None,
    theta: FloatArray | None = None,
    theta_info: FloatArray | None = None,
) -> _Step:
    """One Gauss-Newton step of the block-arrow normal equations by back-substitution.

    Parameters
    ----------
    lin_p : (N, n)
        ``dh/ds`` = model pressure.
    lin_b : (N, n, 3)
        ``dh/dx``.
    w : (N, n)
        Weights ``1/sigma^2``.
    r : (N, n)
        Residuals ``y - h``.
    x, g : current estimates; ``x_info`` (N, 3), ``g_info`` (2n,) or (2n, 2n) prior
        information (zeros for none) with means ``x_mean``, ``g_mean``.
    free_g : bool (2n,)
        Global parameters that are estimated; the others stay fixed.
    lin_e : (N, n, m), optional
        ``dh/dtheta`` of ``m`` pressure-model parameters, estimated as further
        globals about the current ``theta`` with a zero-mean a priori of
        information ``theta_info`` (m,). Their rows and columns of the reduced
        matrix are dense (every instant informs them): ``E^T W E - F^T N^-1 F``
        with ``F = B^T W E``, and across to the scales and biases
        ``A^T W E - A^T W B N^-1 F``; in the back-substitution
        ``dx_t -= N_t^-1 F_t dtheta``.

    Returns
    -------
    _Step
        Increments and the covariances of the linearised problem.
    """
    n_inst, n = lin_p.shape
    m = 2 * n
    pc = np.ascontiguousarray(lin_p, dtype=float)
    v = np.empty((n_inst, 3, n))
    n_rho = np.empty((n_inst, 3))
    n_inv = np.empty((n_inst, 3, 3))
    ok = np.zeros(n_inst, dtype=bool)
    n_chunks = _n_chunks(n_inst)
    s_part = np.empty((n_chunks, m, m))
    rhs_part = np.empty((n_chunks, m))
    _arrow_reduce_kernel(
        pc,
        np.ascontiguousarray(lin_b, dtype=float),
        np.ascontiguousarray(w, dtype=float),
        np.ascontiguousarray(r, dtype=float),
        np.ascontiguousarray(x_info, dtype=float),
        np.ascontiguousarray(x_mean - x, dtype=float),
        v,
        n_rho,
        n_inv,
        ok,
        s_part,
        rhs_part,
    )
    if not ok.all():
        raise np.linalg.LinAlgError(f"{int((~ok).sum())} instants have a singular local block")
    # Reduced matrix S (upper triangle accumulated) and right-hand side, summed over
    # the chunks in a fixed order.
    upper = s_part.sum(axis=0)
    g_mat = g_info if g_info.ndim == 2 else np.diag(g_info)
    s_mat = np.triu(upper) + np.triu(upper, 1).T + g_mat
    rhs = rhs_part.sum(axis=0) + g_mat @ (g_mean - g)
    fi = np.flatnonzero(free_g)
    dg = np.zeros(m)
    cov_g = np.zeros((m, m))
    if lin_e is not None and lin_e.shape[2] > 0:
        assert theta is not None and theta_info is not None
        return _theta_step(s_mat, rhs, fi, v, pc, n_rho, n_inv, n_chunks, lin_b, lin_e, w, r,
                           theta, theta_info)  # fmt: skip
    if fi.size:
        sub = 0.5 * (s_mat[np.ix_(fi, fi)] + s_mat[np.ix_(fi, fi)].T)
        factor = cho_factor(sub, lower=True)
        dg[fi] = cho_solve(factor, rhs[fi])
        cov_g[np.ix_(fi, fi)] = cho_solve(factor, np.eye(fi.size))
    # dx_t = N^-1 rho_t - K_t dg and Cov(x_t) = N_t^-1 + K_t Cov(g) K_t^T, K = N^-1 C^T.
    dx = np.empty((n_inst, 3))
    cov_x = np.empty((n_inst, 3, 3))
    _arrow_back_kernel(v, pc, n_rho, n_inv, dg, np.ascontiguousarray(cov_g), n_chunks, dx, cov_x)
    return _Step(dg, dx, cov_g, cov_x, v, pc)


def _theta_step(
    s_mat: FloatArray,
    rhs: FloatArray,
    fi: np.ndarray,
    v: FloatArray,
    pc: FloatArray,
    n_rho: FloatArray,
    n_inv: FloatArray,
    n_chunks: int,
    lin_b: FloatArray,
    e: FloatArray,
    w: FloatArray,
    r: FloatArray,
    theta: FloatArray,
    theta_info: FloatArray,
) -> _Step:
    """:func:`arrow_step` with model parameters: the reduced system grows by ``m`` dense rows."""
    n_inst, n = pc.shape
    m2, mt = 2 * n, e.shape[2]
    f = np.einsum("tnk,tn,tnm->tkm", lin_b, w, e, optimize=True)  # B^T W E
    vf = np.einsum("tkn,tnm->tkm", v, e, optimize=True)  # N^-1 F (v = N^-1 w B)
    we = w[..., None] * e
    uvf = np.einsum("tnk,tkm->tnm", w[..., None] * lin_b, vf, optimize=True)
    s_bt = np.sum(we - uvf, axis=0)  # (n, m): bias rows
    s_st = np.einsum("tn,tnm->nm", pc, we - uvf, optimize=True)  # scale rows
    s_gt = np.concatenate([s_st, s_bt])
    s_tt = np.einsum("tnm,tnq->mq", we, e, optimize=True)
    s_tt -= np.einsum("tkm,tkq->mq", f, vf, optimize=True)
    s_tt += np.diag(theta_info)
    rhs_t = np.einsum("tnm,tn->m", we, r) - np.einsum("tkm,tk->m", f, n_rho) - theta_info * theta
    nf = fi.size
    big = np.empty((nf + mt, nf + mt))
    big[:nf, :nf] = s_mat[np.ix_(fi, fi)]
    big[:nf, nf:] = s_gt[fi]
    big[nf:, :nf] = s_gt[fi].T
    big[nf:, nf:] = s_tt
    big = 0.5 * (big + big.T)
    factor = cho_factor(big, lower=True)
    sol = cho_solve(factor, np.concatenate([rhs[fi], rhs_t]))
    cov = cho_solve(factor, np.eye(nf + mt))
    dg = np.zeros(m2)
    cov_g = np.zeros((m2, m2))
    cov_gt = np.zeros((m2, mt))
    dg[fi] = sol[:nf]
    dtheta = sol[nf:]
    cov_g[np.ix_(fi, fi)] = cov[:nf, :nf]
    cov_gt[fi] = cov[:nf, nf:]
    cov_t = 0.5 * (cov[nf:, nf:] + cov[nf:, nf:].T)
    dx = np.empty((n_inst, 3))
    cov_x = np.empty((n_inst, 3, 3))
    _arrow_back_kernel(v, pc, n_rho, n_inv, dg, np.ascontiguousarray(cov_g), n_chunks, dx, cov_x)
    # dx_t = N^-1 rho - K dg - VF dtheta: the theta columns of the gain add their share.
    dx -= np.einsum("tkm,m->tk", vf, dtheta)
    kc = np.einsum("tki,ti,im->tkm", v, pc, cov_gt[:n], optimize=True)
    kc += np.einsum("tki,im->tkm", v, cov_gt[n:], optimize=True)  # K_t Cov(g, theta)
    cross = np.einsum("tkm,tqm->tkq", kc, vf, optimize=True)
    cov_x += cross + np.swapaxes(cross, 1, 2)
    cov_x += np.einsum("tkm,mq,tlq->tkl", vf, cov_t, vf, optimize=True)
    cov_xt = -(kc + np.einsum("tkm,mq->tkq", vf, cov_t))
    return _Step(dg, dx, cov_g, cov_x, v, pc, dtheta, cov_gt, cov_t, vf, cov_xt)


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

    def model_of(th: FloatArray) -> PressureModel:
        return model if mp is None else mp.corrected(model, th)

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

    def total_cost(r: FloatArray, x: FloatArray, g: FloatArray, th: FloatArray) -> float:
        c = _cost(
            r, w, x, g, cost_prior, x_info if use_prior else None, g_info if use_prior else None
        ).sum()
        return float(c + np.sum(theta_info * th * th))

    def linearise(x: FloatArray, g: FloatArray, th: FloatArray) -> _Linearisation:
        return _linearise(model_of(th), data, x, g, mp is not None)

    def normal_step(
        lin: _Linearisation, r: FloatArray, x: FloatArray, g: FloatArray, th: FloatArray
    ) -> _Step:
        # Without a priori the local prior terms vanish: x_info is zero except on
        # invalid instants, whose reference is then their own value.
        return arrow_step(
            lin.p,
            lin.b,
            w,
            r,
            x,
            g,
            x_info,
            x if x_ref is None else x_ref,
            g_info,
            prior.g_mean,
            free_g,
            lin_e=lin.e,
            theta=th,
            theta_info=theta_info,
        )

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
            try:
                step = normal_step(lin, r, x, g, theta)
            except np.linalg.LinAlgError as exc:
                raise np.linalg.LinAlgError(
                    f"normal equations are singular ({exc}); scale and bias may not be "
                    "separable from these data without a prior: use method 'minvar'"
                ) from None
            loose = valid & _undetermined(lin.b, w, x_info)
            if loose.any():
                # Instants whose taps leave (M, alpha, beta) undetermined (three taps in a
                # degenerate pattern, say, after lost frames): their Gauss-Newton step is
                # meaningless (tens of radians) and no fraction of the whole step then
                # lowers the cost. Not estimated, as instants with too few taps are not.
                valid &= ~loose
                w[loose] = 0.0
                x_info[loose] = 1.0
                n_loose += int(loose.sum())
                cost = total_cost(r, x, g, theta)
                history[-1] = cost
                step = normal_step(lin, r, x, g, theta)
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
            trials: dict[float, tuple[Any, ...]] = {}

            def along(t: float, step: _Step = step, x: FloatArray = x, g: FloatArray = g,
                      theta: FloatArray = theta,
                      trials: dict[float, tuple[Any, ...]] = trials) -> float:  # fmt: skip
                x_t = x + t * step.dx
                x_t[:, 0] = np.maximum(x_t[:, 0], MACH_MIN)
                g_t = g + t * step.dg
                th_t = theta + t * step.dtheta
                lin_t = linearise(x_t, g_t, th_t)
                r_t = data.y_pa - lin_t.h
                c_t = total_cost(r_t, x_t, g_t, th_t)
                trials[t] = (x_t, g_t, th_t, lin_t, r_t, c_t)
                return c_t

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
                if full_small or predicted <= band:
                    converged = True
                    criterion = (
                        f"|step| < {opt.tol:g} sigma for every parameter (cost flat to rounding)"
                        if full_small
                        else f"cost at its minimum to rounding (the step's predicted decrease "
                        f"{predicted:.3g} is within the cost's rounding {band:.3g})"
                    )
                else:
                    stalled = True
                    criterion = (
                        f"line search failed: no fraction of the step lowered the cost "
                        f"{cost:.6g} (its predicted decrease {predicted:.3g}); the step was "
                        "rejected"
                    )
                break
            x_t, g_t, th_t, lin_t, r_t, c_t = trials[frac]
            x, g, theta, lin, r, cost_before, cost = x_t, g_t, th_t, lin_t, r_t, cost, c_t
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


# Instants of a tap's running median in the outlier screen: a spike stands out of its
# neighbours; a residual that follows a slowly varying model or static error does not.
SCREEN_WINDOW = 15


def _common_tap_set(w: FloatArray, valid: np.ndarray) -> np.ndarray:
    """Valid instants whose set of used taps is the shot's most common one.

    Before the calibration is solved a per-instant fit's residuals are the
    calibration's error (thousands of Pa, smooth in time), and an instant that
    lacks a tap (a sample out of range, a lost one) fits the rest differently:
    its residuals jump against its neighbours' without any reading being bad.
    The first screen compares only instants fitted to the same taps.
    """
    used = w > 0
    if not valid.any():
        return valid
    _, inverse, counts = np.unique(used[valid], axis=0, return_inverse=True, return_counts=True)
    rows = np.zeros_like(valid)
    rows[np.flatnonzero(valid)] = inverse.ravel() == int(np.argmax(counts))
    return rows


def _reject_outliers(
    r: FloatArray, w: FloatArray, valid: np.ndarray, k: float, rows: np.ndarray | None = None
) -> tuple[FloatArray, np.ndarray, int]:
    """Zero the weight of residuals beyond ``k`` robust sigmas; instants left with < 3 taps drop.

    Each tap's normalised residuals are compared with their running median over
    :data:`SCREEN_WINDOW` of its instants and the deviations scaled by their MAD
    (never below the nominal sigma): a bit-flip spike stands out of its
    neighbours, while the residuals of a tap whose readings carry the pressure
    model's or the transducer's static error -- largest where the pressures are,
    at the nose early in the flight -- follow that error smoothly and are kept.
    ``rows`` (default: every instant) limits the screen to those instants.
    """
    from scipy.ndimage import median_filter

    z = r * np.sqrt(np.where(w > 0, w, 0.0))
    used = w > 0
    if rows is not None:
        used = used & rows[:, None]
    out = np.zeros_like(used)
    for j in np.flatnonzero(used.any(axis=0)):  # a dead tap has nothing to screen
        rows = np.flatnonzero(used[:, j])
        zj = z[rows, j]
        dev = zj - median_filter(zj, size=min(SCREEN_WINDOW, zj.shape[0]), mode="nearest")
        spread = max(1.4826 * float(np.median(np.abs(dev - np.median(dev)))), 1.0)
        out[rows, j] = np.abs(dev) > k * spread
    if not out.any():
        return w, valid, 0
    w = np.where(out, 0.0, w)
    valid = valid & (np.sum(w > 0, axis=1) >= 3)
    w[~valid] = 0.0
    return w, valid, int(out.sum())


def _weak_direction_notes(
    cov_g: FloatArray,
    p: FloatArray,
    w: FloatArray,
    free_g: np.ndarray,
    n: int,
    with_prior: bool,
    names: tuple[str, ...],
) -> list[str]:
    """Warn where scale and bias of a tap are nearly indistinguishable."""
    notes = []
    for j in range(n):
        if not (free_g[j] and free_g[n + j]):
            continue
        used = w[:, j] > 0
        if used.sum() < 2:
            continue
        spread = float(np.ptp(p[used, j]) / max(float(np.mean(p[used, j])), 1.0))
        sd = np.sqrt(cov_g[j, j] * cov_g[n + j, n + j])
        corr = abs(cov_g[j, n + j] / sd) if sd > 0 else 0.0
        if spread < 0.05 or corr > 0.999:
            tail = (
                "scale and bias are separated mostly by the prior"
                if with_prior
                else "scale and bias are not separable from these data without a prior "
                "(use --method minvar)"
            )
            notes.append(
                f"tap {names[j]}: pressure varies by {100 * spread:.1f} % over the record "
                f"(scale-bias correlation {corr:.4f}); {tail}"
            )
    return notes
