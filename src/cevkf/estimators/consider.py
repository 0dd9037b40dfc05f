"""Holding model parameters at given values, with or without their uncertainty (consider).

The streaming estimators can carry pressure-model parameters ``theta`` (the
FADS epsilon at Mach knots, the stagnation-point shift) as states. From such a
run every other mode follows without running again, because for a Gaussian
posterior of ``(y, theta)`` (``y``: every other state)

    E[y | theta = t]   = y^ + S (t - theta^),      S = P_yt P_tt^-1
    Cov[y | theta = t] = P_yy - S P_ty

is exactly (for the linearised problem) what an estimator that *knew* theta =
t would report, at every epoch of the filter and of the smoother. If ``t`` is
itself uncertain, ``t ~ N(t0, C)``, the estimate made with ``t0`` has the
error covariance

    P_consider = Cov[y | theta] + S C S^T

(Schmidt's consider covariance: the parameters move the covariance, they are
not estimated). ``C = P_tt`` gives back the joint marginal ``P_yy``; ``C = 0``
treats the model as exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from cevkf.core.linalg import chol_lower, chol_solve, pack_upper, unpack_upper
from cevkf.core.types import FloatArray
from cevkf.estimators.statespace import StateLayout


class ConsiderError(ValueError):
    """The covariance of the parameters held is not positive definite."""


@dataclass(frozen=True)
class Hold:
    """Parameters to hold: state indices, the values, and their covariance.

    Attributes
    ----------
    index : ndarray of int (m,)
        State indices of the parameters.
    value : ndarray (m,)
        Values to hold them at.
    cov : ndarray (m, m)
        Uncertainty of those values (zero: exact).
    response : ndarray (m, m) or None
        How the values move with the run's estimates of the same parameters,
        ``d value = response @ d estimate`` (a value that is a function of the
        estimate, as the models' average is); None: the values are fixed. A
        consider pass that perturbs the data moves the estimates, and so the
        values it is held at (:meth:`moved`).
    """

    index: np.ndarray
    value: FloatArray
    cov: FloatArray
    response: FloatArray | None = None

    def __post_init__(self) -> None:
        m = self.index.shape[0]
        if self.value.shape != (m,) or self.cov.shape != (m, m):
            raise ValueError("one value and one covariance row per held parameter")
        if self.response is not None and self.response.shape != (m, m):
            raise ValueError("one response row and column per held parameter")

    def moved(self, d_estimate: FloatArray) -> Hold:
        """The hold of a run whose estimates of the held parameters moved by ``d_estimate``."""
        if self.response is None:
            return self
        value = self.value + self.response @ np.asarray(d_estimate, dtype=float)
        return Hold(self.index, value, self.cov, self.response)


@numba.njit(cache=True)
def _condition_one(
    x: FloatArray,
    p: FloatArray,
    idx: np.ndarray,
    value: FloatArray,
    cov: FloatArray,
    x_out: FloatArray,
    p_out: FloatArray,
    chol: FloatArray,
    xt: FloatArray,
) -> bool:
    """One epoch: ``X = P_tt^-1 P_t.``; ``x + X^T (value - x_t)``; ``P - P_.t X + X^T C X``.

    Over the full state the one formula gives the conditioned block for the
    other states, ``S C`` across and ``C`` for the held ones (their rows of
    ``X^T`` are the identity). False if ``P_tt`` is not positive definite.
    """
    n = x.shape[0]
    m = idx.shape[0]
    ptt = np.empty((m, m))
    for a in range(m):
        for b in range(m):
            ptt[a, b] = p[idx[a], idx[b]]
    if not chol_lower(ptt, chol):
        return False
    for a in range(m):
        for c in range(n):
            xt[a, c] = p[idx[a], c]
    chol_solve(chol, xt)  # X (m, n)
    cx = cov @ xt  # C X (m, n)
    for r in range(n):
        acc = x[r]
        for a in range(m):
            acc += xt[a, r] * (value[a] - x[idx[a]])
        x_out[r] = acc
    for r in range(n):
        for c in range(r, n):
            v = p[r, c]
            for a in range(m):
                v += -p[r, idx[a]] * xt[a, c] + xt[a, r] * cx[a, c]
            p_out[r, c] = v
            p_out[c, r] = v
    for a in range(m):  # exactly the held values
        x_out[idx[a]] = value[a]
    return True


@numba.njit(cache=True)
def _condition_dense(
    x: FloatArray, p: FloatArray, idx: np.ndarray, value: FloatArray, cov: FloatArray,
    x_out: FloatArray, p_out: FloatArray,
) -> int:  # fmt: skip
    """Every epoch of a dense stack; the first epoch that failed, or -1."""
    n, m = x.shape[1], idx.shape[0]
    chol = np.empty((m, m))
    xt = np.empty((m, n))
    for k in range(x.shape[0]):
        if not _condition_one(x[k], p[k], idx, value, cov, x_out[k], p_out[k], chol, xt):
            return k
    return -1


@numba.njit(cache=True)
def _condition_packed(
    x: FloatArray, pk: FloatArray, idx: np.ndarray, value: FloatArray, cov: FloatArray,
    x_out: FloatArray, pk_out: FloatArray,
) -> int:  # fmt: skip
    """Every epoch of packed covariances; the first epoch that failed, or -1."""
    n, m = x.shape[1], idx.shape[0]
    chol = np.empty((m, m))
    xt = np.empty((m, n))
    full = np.empty((n, n))
    out = np.empty((n, n))
    for k in range(x.shape[0]):
        unpack_upper(pk[k], full)
        if not _condition_one(x[k], full, idx, value, cov, x_out[k], out, chol, xt):
            return k
        pack_upper(out, pk_out[k])
    return -1


def _check(bad: int) -> None:
    if bad >= 0:
        raise ConsiderError(f"covariance of the held parameters is not positive definite at {bad}")


def condition(x: FloatArray, p: FloatArray, hold: Hold) -> tuple[FloatArray, FloatArray]:
    """Means and covariances with the held parameters at their values, for a stack.

    Parameters
    ----------
    x : ndarray (K, n)
        Means; the held indices must be among the ``n``.
    p : ndarray (K, n, n)
        Covariances.
    hold : Hold

    Returns
    -------
    x_c : ndarray (K, n)
        ``x + S (value - x_theta)``; the held entries equal ``value``.
    p_c : ndarray (K, n, n)
        ``Cov[y | theta] + S C S^T`` for the others, ``S C`` across, ``C`` for
        the held block: the joint error covariance of the estimate made with
        the held values.

    Raises
    ------
    ConsiderError
        If the held parameters' covariance is not positive definite at some epoch.
    """
    x_c = np.empty_like(x, dtype=float)
    p_c = np.empty_like(p, dtype=float)
    xa, pa = np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(p, dtype=float)
    _check(_condition_dense(xa, pa, *_args(hold), x_c, p_c))
    return x_c, p_c


def _args(hold: Hold) -> tuple[np.ndarray, FloatArray, FloatArray]:
    return (
        np.ascontiguousarray(hold.index, dtype=np.int64),
        np.ascontiguousarray(hold.value, dtype=float),
        np.ascontiguousarray(hold.cov, dtype=float),
    )


def condition_smoother_arrays(
    x: FloatArray,
    p_head: FloatArray,
    p_first: FloatArray,
    p_last: FloatArray,
    state: StateLayout,
    hold: Hold,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Smoothed means and covariances with parameters held (see :func:`condition`).

    The smoother stores the leading block (lead and model states) at every
    epoch and the full covariance at the first and last. The constant states
    (tap scales and biases) are conditioned from the first epoch's full
    covariance and hold that value at every epoch.
    """
    hd = p_head.shape[1]
    if np.any(hold.index >= hd):
        raise ValueError("held parameters must lie in the leading block")
    xh, ph = condition(np.ascontiguousarray(x[:, :hd]), p_head, hold)
    xf, pf = condition(x[:1], p_first[None], hold)
    _, pl = condition(x[-1:], p_last[None], hold)
    out = x.copy()
    out[:, :hd] = xh
    out[:, state.cal :] = xf[0, state.cal :]
    return out, ph, pf[0], pl[0]


def condition_packed(
    x: FloatArray, p_packed: FloatArray, hold: Hold
) -> tuple[FloatArray, FloatArray]:
    """:func:`condition` for filter outputs: full covariances as packed upper triangles."""
    x_c = np.empty_like(x, dtype=float)
    p_c = np.empty_like(p_packed, dtype=float)
    _check(_condition_packed(np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(p_packed),
                             *_args(hold), x_c, p_c))  # fmt: skip
    return x_c, p_c
