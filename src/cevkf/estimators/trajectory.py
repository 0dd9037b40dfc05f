"""The whole-trajectory problem of the sequential estimators, and its direct solution.

The filters and smoothers of :mod:`cevkf.estimators.sequential` approximate one
maximum a posteriori problem; this module states it as a sum of squared
residuals (factors) and solves it directly, by damped Gauss-Newton on all
epochs at once, without any Kalman recursion. It is the independent batch
solution the iterated smoother is checked against (``cevkf check``), and its
cost is what the iterated smoother's line search measures.

Unknowns: the lead block ``x_k`` (L,) at every epoch ``k`` and the constant
states ``theta`` (the pressure-model parameters and every tap's scale and
bias). The cost, twice the negative log posterior up to a constant, is

* **prior**: ``(z_0 - m_0)^T P_0^-1 (z_0 - m_0)`` with ``z_0 = (x_0, theta)`` and
  the filters' initial distribution ``(m_0, P_0)``;
* **process**: ``w_k^T Q_k^-1 w_k`` with ``w_k = x_k - f_k(x_{k-1})`` for every
  ``k >= 1``: ``f_k`` the process model (the IMU-aided kinematics through the
  held inputs, the nearly-constant-rate model, or the reset model's a priori
  mean) and ``Q_k`` its process noise **held at a given nominal trajectory**
  (the noise of the IMU-aided model depends on the state; the problem is
  defined with it fixed);
* **measurements**: ``(y_i - h_i(x_k, theta))^2 / r_i`` for every pressure
  sample of a **given set** (the samples the smoother used: its gating is an
  input, not re-decided here);
* **pseudo-measurements**: the epochs' finite a priori flight parameters (the
  radar Mach), ``(mu_k - F(x_k))^2 / s_k^2`` (not for the reset model, which
  has them as its process).

Only the process and measurement *models* are shared with the filters
(:mod:`cevkf.estimators.statespace`); the assembly and the solve are this
module's own. The normal matrix is block tridiagonal in the epochs' lead
blocks with an arrow of ``theta`` columns: it is factored by a block Cholesky
factorisation of the tridiagonal part and a Schur complement for ``theta``
(a sparse Cholesky solve of ``O(K L^3)``), and the marginal covariances come
from the same factor by the Takahashi recursion for the selected inverse.
Steps are damped (Levenberg-Marquardt) and accepted only if they lower the
cost.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numba
import numpy as np

from cevkf.core.linalg import chol_lower, chol_solve
from cevkf.core.linesearch import line_search
from cevkf.core.types import FloatArray
from cevkf.estimators.filtermodel import KernelInputs, pressure_tuple
from cevkf.estimators.statespace import (
    KIND_IMU,
    KIND_NCR,
    KIND_RESET,
    flight_at,
    imu_propagate,
    ncr_transition,
    segment_index,
    tap_measurement,
)


@dataclass(frozen=True)
class TrajectoryProblem:
    """One instance of the whole-trajectory problem (see the module docstring).

    Attributes
    ----------
    ki : KernelInputs
        Model, samples and a priori as the filters' kernels take them.
    m0, p0 : ndarray (n,), (n, n)
        Initial distribution of the whole state at the first epoch.
    used : ndarray of bool (Ns,)
        The pressure samples in the problem.
    q : ndarray (K, L, L)
        Process noise of the lead block into each epoch (row 0 unused).
    """

    ki: KernelInputs
    m0: FloatArray
    p0: FloatArray
    used: np.ndarray
    q: FloatArray

    def __post_init__(self) -> None:
        ki = self.ki
        if np.any(ki.q_cal != 0.0):
            raise ValueError("the trajectory problem takes the tap states as constants")
        kk, lead = ki.ep_t.shape[0], ki.lead
        if self.q.shape != (kk, lead, lead):
            raise ValueError(f"process noise must be ({kk}, {lead}, {lead})")
        if self.used.shape != ki.s_t.shape:
            raise ValueError("one 'used' flag per sample")

    @property
    def n_epochs(self) -> int:
        return int(self.ki.ep_t.shape[0])

    @property
    def lead(self) -> int:
        return int(self.ki.lead)

    @property
    def n(self) -> int:
        return int(self.m0.shape[0])


@dataclass(frozen=True)
class CostTerms:
    """The cost split by factor kind (each a sum of squared whitened residuals)."""

    prior: float
    process: float
    measurement: float
    pseudo: float

    @property
    def total(self) -> float:
        return self.prior + self.process + self.measurement + self.pseudo


@dataclass(frozen=True)
class TrajectorySolution:
    """The minimiser of a :class:`TrajectoryProblem` and its marginal covariances.

    Attributes
    ----------
    x : ndarray (K, n)
        Lead block per epoch, the constant states repeated on every row (the
        layout of a smoother's result).
    cov_lead : ndarray (K, L, L)
        Marginal covariance of each epoch's lead block.
    cov_theta : ndarray (G, G)
        Covariance of the constant states.
    cross : ndarray (K, L, G)
        Covariance of each lead block with the constant states.
    cost : CostTerms
        At the solution.
    history : list of float
        Total cost after every accepted step (the first entry at the start).
    iterations : int
    converged : bool
    criterion : str
    step_sigma : float
        Largest state change of the last step, in its marginal sigmas.
    """

    x: FloatArray
    cov_lead: FloatArray
    cov_theta: FloatArray
    cross: FloatArray
    cost: CostTerms
    history: list[float] = field(default_factory=list)
    iterations: int = 0
    converged: bool = False
    criterion: str = ""
    step_sigma: float = np.inf
    timing_s: float = 0.0

    def head_covariance(self, n_model: int) -> FloatArray:
        """Covariance (K, H, H) of each epoch's lead block and the first ``n_model``
        constant states (the pressure-model parameters): a smoother's ``p_head``."""
        kk, lead = self.cov_lead.shape[:2]
        h = lead + n_model
        out = np.empty((kk, h, h))
        out[:, :lead, :lead] = self.cov_lead
        out[:, :lead, lead:] = self.cross[:, :, :n_model]
        out[:, lead:, :lead] = np.transpose(self.cross[:, :, :n_model], (0, 2, 1))
        out[:, lead:, lead:] = self.cov_theta[:n_model, :n_model]
        return out


# --- the factors -------------------------------------------------------------------------------


@numba.njit(cache=True)
def _transition(
    kind: int,
    k: int,
    xprev: FloatArray,
    lead: int,
    scales: bool,
    ep_t: FloatArray,
    prior_mean: FloatArray,
    seg_t: FloatArray,
    seg_u: FloatArray,
    seg_q: FloatArray,
    q_flight: FloatArray,
    hint: int,
    f: FloatArray,
    phi: FloatArray,
    want_jac: bool,
) -> int:
    """``f = f_k(xprev)`` (L,) and, with ``want_jac``, ``phi = df/dxprev``; returns the hint."""
    if kind == KIND_RESET:
        for i in range(lead):
            f[i] = prior_mean[k, i]
            for j in range(lead):
                phi[i, j] = 0.0
        return hint
    if kind == KIND_NCR:
        qq = np.empty((6, 6))
        ncr_transition(ep_t[k] - ep_t[k - 1], q_flight, phi, qq)
        for i in range(6):
            acc = 0.0
            for j in range(6):
                acc += phi[i, j] * xprev[j]
            f[i] = acc
        return hint
    for i in range(lead):
        f[i] = xprev[i]
    qbar = np.empty(6)
    return imu_propagate(f, ep_t[k - 1], ep_t[k], seg_t, seg_u, seg_q, scales, hint, phi, qbar,
                         want_jac)  # fmt: skip


@numba.njit(cache=True)
def _factors(
    kind: int,
    lead: int,
    n_taps: int,
    scales: bool,
    cal: int,
    ep_t: FloatArray,
    ep_first: np.ndarray,
    ep_pinf: FloatArray,
    ep_a: FloatArray,
    prior_mean: FloatArray,
    prior_var: FloatArray,
    s_t: FloatArray,
    s_tap: np.ndarray,
    s_val: FloatArray,
    used: np.ndarray,
    r_var: FloatArray,
    seg_t: FloatArray,
    seg_u: FloatArray,
    seg_q: FloatArray,
    pm: tuple,  # type: ignore[type-arg]
    q_flight: FloatArray,
    m0: FloatArray,
    p0: FloatArray,
    qk: FloatArray,
    xl: FloatArray,
    theta: FloatArray,
    want_normal: bool,
    costs: FloatArray,
    a_diag: FloatArray,
    a_sub: FloatArray,
    b_arrow: FloatArray,
    c_theta: FloatArray,
    g_x: FloatArray,
    g_theta: FloatArray,
) -> bool:
    """Cost of every factor at ``(xl, theta)`` into ``costs`` (4,); with ``want_normal`` the
    Gauss-Newton normal equations ``J^T J`` (blocks ``a_diag`` (K, L, L), ``a_sub`` (K, L, L)
    with ``a_sub[k] = A[k, k-1]``, ``b_arrow`` (K, L, G), ``c_theta`` (G, G)) and the
    gradient ``J^T r`` (``g_x`` (K, L), ``g_theta`` (G,)) of half the cost.

    Returns False when a process noise or the prior covariance is not positive definite.
    """
    kk = ep_t.shape[0]
    n = m0.shape[0]
    ng = n - lead
    for c in range(4):
        costs[c] = 0.0
    if want_normal:
        a_diag[:] = 0.0
        a_sub[:] = 0.0
        b_arrow[:] = 0.0
        c_theta[:] = 0.0
        g_x[:] = 0.0
        g_theta[:] = 0.0
    # Prior on z0 = (x_0, theta).
    lp = np.empty((n, n))
    if not chol_lower(p0, lp):
        return False
    dz = np.empty((n, 1))
    for i in range(lead):
        dz[i, 0] = xl[0, i] - m0[i]
    for i in range(ng):
        dz[lead + i, 0] = theta[i] - m0[lead + i]
    sol = dz.copy()
    chol_solve(lp, sol)  # P0^-1 dz
    acc = 0.0
    for i in range(n):
        acc += dz[i, 0] * sol[i, 0]
    costs[0] = acc
    if want_normal:
        pinv = np.eye(n)
        chol_solve(lp, pinv)
        for i in range(n):
            for j in range(n):
                v = pinv[i, j]
                if i < lead and j < lead:
                    a_diag[0, i, j] += v
                elif i < lead:
                    b_arrow[0, i, j - lead] += v
                elif j >= lead:
                    c_theta[i - lead, j - lead] += v
            if i < lead:
                g_x[0, i] += sol[i, 0]
            else:
                g_theta[i - lead] += sol[i, 0]
    # Process factors.
    f = np.empty(lead)
    phi = np.zeros((lead, lead))
    lq = np.empty((lead, lead))
    w = np.empty((lead, lead + 1))
    hint = 0
    for k in range(1, kk):
        hint = _transition(kind, k, xl[k - 1].copy(), lead, scales, ep_t, prior_mean, seg_t,
                           seg_u, seg_q, q_flight, hint, f, phi, want_normal)  # fmt: skip
        if not chol_lower(qk[k], lq):
            return False
        for i in range(lead):
            w[i, lead] = xl[k, i] - f[i]
            for j in range(lead):
                w[i, j] = phi[i, j]
        resid = w[:, lead].copy()
        chol_solve(lq, w)  # [Q^-1 phi | Q^-1 w]
        acc = 0.0
        for i in range(lead):
            acc += resid[i] * w[i, lead]
        costs[1] += acc
        if not want_normal:
            continue
        # r = Lq^-1 (x_k - f(x_{k-1})): dr/dx_k = Lq^-1, dr/dx_{k-1} = -Lq^-1 phi.
        qinv = np.eye(lead)
        chol_solve(lq, qinv)
        for i in range(lead):
            g_x[k, i] += w[i, lead]
            for j in range(lead):
                a_diag[k, i, j] += qinv[i, j]
                a_sub[k, i, j] -= w[i, j]  # A[k, k-1] = -Q^-1 phi
        for i in range(lead):
            acc = 0.0
            for r in range(lead):
                acc += phi[r, i] * w[r, lead]
            g_x[k - 1, i] -= acc  # -phi^T Q^-1 w
            for j in range(lead):
                acc = 0.0
                for r in range(lead):
                    acc += phi[r, i] * w[r, j]
                a_diag[k - 1, i, j] += acc  # phi^T Q^-1 phi
    # Measurement and pseudo-measurement factors.
    z = np.empty(n)
    h = np.zeros(n)
    jac = np.empty((3, lead))
    u6 = np.zeros(6)
    hint = 0
    for k in range(kk):
        for i in range(lead):
            z[i] = xl[k, i]
        for i in range(ng):
            z[lead + i] = theta[i]
        if kind == KIND_IMU:
            hint = segment_index(seg_t, ep_t[k], hint)
            u6[:] = seg_u[hint]
        for s in range(ep_first[k], ep_first[k + 1]):
            if not used[s]:
                continue
            pred = tap_measurement(kind, z, lead, cal, n_taps, s_tap[s], s_t[s] - ep_t[k], u6,
                                   ep_a[k], ep_pinf[k], scales, pm, h, want_normal)  # fmt: skip
            res = pred - s_val[s]
            wgt = 1.0 / r_var[s_tap[s]]
            costs[2] += res * res * wgt
            if want_normal:
                _rank_one(k, lead, h, res, wgt, a_diag, b_arrow, c_theta, g_x, g_theta)
        if kind == KIND_RESET:
            continue
        for c in range(3):
            var = prior_var[k, c]
            if not np.isfinite(var):
                continue
            fl = flight_at(kind, z[:lead], 0.0, u6, ep_a[k], scales, jac, want_normal)
            res = fl[c] - prior_mean[k, c]
            costs[3] += res * res / var
            if want_normal:
                for i in range(n):
                    h[i] = jac[c, i] if i < lead else 0.0
                _rank_one(k, lead, h, res, 1.0 / var, a_diag, b_arrow, c_theta, g_x, g_theta)
    return True


@numba.njit(cache=True)
def _rank_one(
    k: int,
    lead: int,
    h: FloatArray,
    res: float,
    wgt: float,
    a_diag: FloatArray,
    b_arrow: FloatArray,
    c_theta: FloatArray,
    g_x: FloatArray,
    g_theta: FloatArray,
) -> None:
    """Add one scalar factor ``wgt (h . dz + res)^2`` to the normal equations at epoch ``k``."""
    n = h.shape[0]
    for i in range(n):
        hi = h[i]
        if hi == 0.0:
            continue
        wi = wgt * hi
        if i < lead:
            g_x[k, i] += wi * res
        else:
            g_theta[i - lead] += wi * res
        for j in range(n):
            hj = h[j]
            if hj == 0.0:
                continue
            v = wi * hj
            if i < lead and j < lead:
                a_diag[k, i, j] += v
            elif i < lead:
                b_arrow[k, i, j - lead] += v
            elif j >= lead:
                c_theta[i - lead, j - lead] += v


# --- the sparse solve --------------------------------------------------------------------------


@numba.njit(cache=True)
def _block_cholesky(a_diag: FloatArray, a_sub: FloatArray, l_diag: FloatArray,
                    l_sub: FloatArray) -> int:  # fmt: skip
    """Block Cholesky factor of the block-tridiagonal ``A``: ``L`` lower block bidiagonal,
    ``l_diag[k]`` lower triangular, ``l_sub[k] = L[k, k-1]``. Returns -1, or the epoch whose
    block is not positive definite."""
    kk, lead = a_diag.shape[0], a_diag.shape[1]
    m = np.empty((lead, lead))
    for k in range(kk):
        m[:, :] = a_diag[k]
        if k > 0:
            # L[k, k-1] = A[k, k-1] L[k-1]^-T, i.e. L[k-1] L[k, k-1]^T = A[k, k-1]^T
            t = a_sub[k].T.copy()
            _lower_solve(l_diag[k - 1], t)
            l_sub[k] = t.T
            for i in range(lead):
                for j in range(lead):
                    acc = 0.0
                    for r in range(lead):
                        acc += l_sub[k, i, r] * l_sub[k, j, r]
                    m[i, j] -= acc
        if not chol_lower(m, l_diag[k]):
            return k
    return -1


@numba.njit(cache=True)
def _lower_solve(lo: FloatArray, b: FloatArray) -> None:
    """``b <- lo^-1 b`` for lower-triangular ``lo`` (n, n), ``b`` (n, m), in place."""
    n, m = b.shape
    for c in range(m):
        for i in range(n):
            acc = b[i, c]
            for j in range(i):
                acc -= lo[i, j] * b[j, c]
            b[i, c] = acc / lo[i, i]


@numba.njit(cache=True)
def _upper_solve(lo: FloatArray, b: FloatArray) -> None:
    """``b <- lo^-T b`` for lower-triangular ``lo``, in place."""
    n, m = b.shape
    for c in range(m):
        for i in range(n - 1, -1, -1):
            acc = b[i, c]
            for j in range(i + 1, n):
                acc -= lo[j, i] * b[j, c]
            b[i, c] = acc / lo[i, i]


@numba.njit(cache=True)
def _tridiag_solve(l_diag: FloatArray, l_sub: FloatArray, b: FloatArray) -> None:
    """``b <- A^-1 b`` (K, L, m) from the block Cholesky factor of ``A``."""
    kk = l_diag.shape[0]
    for k in range(kk):  # L y = b
        if k > 0:
            b[k] -= l_sub[k] @ b[k - 1]
        _lower_solve(l_diag[k], b[k])
    for k in range(kk - 1, -1, -1):  # L^T z = y
        if k < kk - 1:
            b[k] -= l_sub[k + 1].T @ b[k + 1]
        _upper_solve(l_diag[k], b[k])


@numba.njit(cache=True)
def _selected_inverse(l_diag: FloatArray, l_sub: FloatArray, z_diag: FloatArray) -> None:
    """Diagonal blocks of ``A^-1`` from its block Cholesky factor (Takahashi's recursion):
    ``L^T Z = L^-1`` read block row by block row from the last."""
    kk, lead = l_diag.shape[0], l_diag.shape[1]
    linv = np.empty((lead, lead))
    for k in range(kk - 1, -1, -1):
        linv[:, :] = np.eye(lead)
        _lower_solve(l_diag[k], linv)  # L_k^-1
        if k == kk - 1:
            t = linv.copy()
        else:
            # Z[k, k+1] = -L_k^-T L[k+1, k]^T Z[k+1, k+1]
            # Z[k, k] = L_k^-T (L_k^-1 - L[k+1, k]^T Z[k+1, k])
            zk1 = -(l_sub[k + 1].T @ z_diag[k + 1])
            _upper_solve(l_diag[k], zk1)  # Z[k, k+1]
            t = linv - l_sub[k + 1].T @ zk1.T
        _upper_solve(l_diag[k], t)
        for i in range(lead):
            for j in range(i + 1, lead):
                v = 0.5 * (t[i, j] + t[j, i])
                t[i, j] = v
                t[j, i] = v
        z_diag[k] = t


def _factor(problem: TrajectoryProblem, xl: FloatArray, theta: FloatArray,
            want_normal: bool) -> tuple[np.ndarray, ...]:  # fmt: skip
    ki = problem.ki
    kk, lead, ng = problem.n_epochs, problem.lead, problem.n - problem.lead
    costs = np.zeros(4)
    if want_normal:
        arrays = (np.zeros((kk, lead, lead)), np.zeros((kk, lead, lead)), np.zeros((kk, lead, ng)),
                  np.zeros((ng, ng)), np.zeros((kk, lead)), np.zeros(ng))  # fmt: skip
    else:
        arrays = (np.zeros((1, 1, 1)), np.zeros((1, 1, 1)), np.zeros((1, 1, 1)), np.zeros((1, 1)),
                  np.zeros((1, 1)), np.zeros(1))  # fmt: skip
    ok = _factors(ki.kind, ki.lead, ki.n_taps, ki.scales, ki.cal, ki.ep_t, ki.ep_first, ki.ep_pinf,
                  ki.ep_a, ki.prior_mean, ki.prior_var, ki.s_t, ki.s_tap, ki.s_val,
                  np.ascontiguousarray(problem.used, dtype=np.bool_), ki.r_var, ki.seg_t,
                  ki.seg_u, ki.seg_q, pressure_tuple(ki), ki.q_flight,
                  np.ascontiguousarray(problem.m0, dtype=float),
                  np.ascontiguousarray(problem.p0, dtype=float),
                  np.ascontiguousarray(problem.q, dtype=float), np.ascontiguousarray(xl),
                  np.ascontiguousarray(theta), want_normal, costs, *arrays)  # fmt: skip
    if not ok:
        raise ValueError("a process noise or the prior covariance is not positive definite")
    return (costs, *arrays)


def cost(problem: TrajectoryProblem, x: FloatArray) -> CostTerms:
    """The cost at the trajectory ``x`` (K, n) (constant states read from its first row)."""
    x = np.asarray(x, dtype=float)
    c = _factor(problem, x[:, : problem.lead], x[0, problem.lead :], False)[0]
    return CostTerms(float(c[0]), float(c[1]), float(c[2]), float(c[3]))


@dataclass(frozen=True)
class _Normal:
    costs: FloatArray
    a_diag: FloatArray
    a_sub: FloatArray
    b: FloatArray
    c: FloatArray
    g_x: FloatArray
    g_t: FloatArray


def _normal(problem: TrajectoryProblem, xl: FloatArray, theta: FloatArray) -> _Normal:
    return _Normal(*_factor(problem, xl, theta, True))


def _solve_step(nm: _Normal, lam: float) -> tuple[FloatArray, FloatArray, tuple[FloatArray, ...]]:
    """The damped Gauss-Newton step ``(A + lam D) dx = -g`` by the block factorisation.

    The normal matrix mixes units (Pa of bias, rad of flow angle, m/s): it is solved
    in variables scaled to unit diagonal (Jacobi equilibration, which keeps its
    blocks), so that only the problem's own correlations limit the accuracy.
    """
    dx_ = np.sqrt(np.einsum("kii->ki", nm.a_diag))
    dt_ = np.sqrt(np.diag(nm.c))
    if not (np.all(dx_ > 0) and np.all(dt_ > 0)):
        raise np.linalg.LinAlgError("a state has no information")
    a = nm.a_diag / (dx_[:, :, None] * dx_[:, None, :])
    a_sub = nm.a_sub.copy()
    a_sub[1:] /= dx_[1:, :, None] * dx_[:-1, None, :]
    b = nm.b / (dx_[:, :, None] * dt_[None, None, :])
    c = nm.c / np.outer(dt_, dt_)
    if lam > 0.0:
        idx = np.arange(a.shape[1])
        a[:, idx, idx] *= 1.0 + lam
        c[np.diag_indices_from(c)] *= 1.0 + lam
    ng = c.shape[0]
    l_diag = np.zeros_like(a)
    l_sub = np.zeros_like(a)
    bad = _block_cholesky(a, a_sub, l_diag, l_sub)
    if bad >= 0:
        raise np.linalg.LinAlgError(f"normal matrix not positive definite at epoch {bad}")
    rhs = np.concatenate([b, -(nm.g_x / dx_)[:, :, None]], axis=2)  # [B | -g_x], scaled
    _tridiag_solve(l_diag, l_sub, rhs)
    w = rhs[:, :, :ng]  # A^-1 B
    ax = rhs[:, :, ng]  # -A^-1 g_x
    s = c - np.einsum("kig,kih->gh", b, w)
    ls = np.linalg.cholesky(s)
    rt = -nm.g_t / dt_ - np.einsum("kig,ki->g", b, ax)
    dth = np.linalg.solve(ls.T, np.linalg.solve(ls, rt))
    dx = ax - np.einsum("kig,g->ki", w, dth)
    return dx / dx_, dth / dt_, (l_diag, l_sub, w, ls, dx_, dt_)


def _covariances(factor: tuple[FloatArray, ...]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Marginal covariances from the (scaled) factor of :func:`_solve_step`, unscaled."""
    l_diag, l_sub, w, ls, dx_, dt_ = factor
    ng = ls.shape[0]
    s_inv = np.linalg.solve(ls.T, np.linalg.solve(ls, np.eye(ng)))  # the Schur complement's
    z = np.zeros_like(l_diag)
    _selected_inverse(l_diag, l_sub, z)
    cross = -np.einsum("kig,gh->kih", w, s_inv)
    cov_lead = z + np.einsum("kig,gh,kjh->kij", w, s_inv, w)
    cov_lead /= dx_[:, :, None] * dx_[:, None, :]
    cross /= dx_[:, :, None] * dt_[None, None, :]
    s_inv /= np.outer(dt_, dt_)
    return cov_lead, s_inv, cross


def solve_trajectory(
    problem: TrajectoryProblem,
    x_start: FloatArray,
    *,
    tol_sigma: float = 1e-10,
    max_iter: int = 100,
) -> TrajectorySolution:
    """Minimise the problem's cost from ``x_start`` (K, n) by Levenberg-Marquardt.

    Each step solves the normal equations exactly (the sparse block
    factorisation) and is scaled by :func:`line_search`; a direction along which
    no step lowers the cost is replaced by a damped one (Levenberg-Marquardt: the
    damping raised tenfold, lowered tenfold after each accepted step). Converged
    when a whole undamped step moved no state by more than ``tol_sigma`` of its
    marginal sigma.
    """
    t0 = time.perf_counter()
    lead = problem.lead
    xl = np.array(x_start[:, :lead], dtype=float)
    th = np.array(x_start[0, lead:], dtype=float)
    nm = _normal(problem, xl, th)
    j0 = float(nm.costs.sum())
    history = [j0]
    lam = 0.0
    converged = False
    criterion = "max_iter"
    step_sigma = np.inf
    it = 0
    factor = None
    for it in range(1, max_iter + 1):  # noqa: B007
        try:
            dx, dth, factor = _solve_step(nm, lam)
        except np.linalg.LinAlgError:
            lam = max(10.0 * lam, 1e-6)
            continue
        if lam == 0.0:
            # The undamped step's size in marginal sigmas (the covariances of this factor).
            cov_lead, cov_t, _ = _covariances(factor)
            sl = np.sqrt(np.maximum(np.einsum("kii->ki", cov_lead), 1e-300))
            st = np.sqrt(np.maximum(np.diag(cov_t), 1e-300))
            step_sigma = float(max(np.max(np.abs(dx) / sl), np.max(np.abs(dth) / st, initial=0.0)))

        def along(t: float, dx: FloatArray = dx, dth: FloatArray = dth, x0: FloatArray = xl,
                  t0: FloatArray = th) -> float:  # fmt: skip
            return float(_factor(problem, x0 + t * dx, t0 + t * dth, False)[0].sum())

        t, c_new = line_search(along, j0)
        if t > 0.0:
            xl, th = xl + t * dx, th + t * dth
            j0 = c_new
            history.append(j0)
            nm = _normal(problem, xl, th)
            if lam == 0.0 and step_sigma <= tol_sigma:
                converged, criterion = True, "step below tolerance"
                break
            lam = lam / 10.0 if lam > 1e-9 else 0.0
        elif lam == 0.0 and step_sigma <= tol_sigma:
            converged, criterion = True, "cost at its minimum to rounding"
            break
        else:
            lam = max(10.0 * lam, 1e-6)
            if lam > 1e12:
                criterion = "no step lowers the cost"
                break
    # Covariances at the solution: the undamped factor there.
    _, _, factor = _solve_step(nm, 0.0)
    cov_lead, cov_t, cross = _covariances(factor)
    kk = problem.n_epochs
    x = np.empty((kk, problem.n))
    x[:, :lead] = xl
    x[:, lead:] = th
    c = nm.costs
    return TrajectorySolution(
        x, cov_lead, cov_t, cross, CostTerms(*map(float, c)), history, it, converged, criterion,
        step_sigma, time.perf_counter() - t0,
    )  # fmt: skip


def dense_normal(problem: TrajectoryProblem, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The Gauss-Newton normal matrix ``J^T J`` and gradient ``J^T r`` at ``x`` as dense
    arrays over ``(x_0, ..., x_{K-1}, theta)``: a reference for small problems (tests)."""
    lead = problem.lead
    nm = _normal(problem, np.asarray(x[:, :lead], dtype=float), np.asarray(x[0, lead:], float))
    kk = problem.n_epochs
    ng = problem.n - lead
    big = np.zeros((kk * lead + ng, kk * lead + ng))
    for k in range(kk):
        s = slice(k * lead, (k + 1) * lead)
        big[s, s] = nm.a_diag[k]
        big[s, kk * lead :] = nm.b[k]
        big[kk * lead :, s] = nm.b[k].T
        if k > 0:
            p = slice((k - 1) * lead, k * lead)
            big[s, p] = nm.a_sub[k]
            big[p, s] = nm.a_sub[k].T
    big[kk * lead :, kk * lead :] = nm.c
    return big, np.concatenate([nm.g_x.reshape(-1), nm.g_t])


def with_used(problem: TrajectoryProblem, used: np.ndarray) -> TrajectoryProblem:
    """The same problem over another sample set."""
    return dataclasses.replace(problem, used=np.asarray(used, dtype=bool))


__all__ = [
    "CostTerms",
    "TrajectoryProblem",
    "TrajectorySolution",
    "cost",
    "dense_normal",
    "solve_trajectory",
    "with_used",
]
