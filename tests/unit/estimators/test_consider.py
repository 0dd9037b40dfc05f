"""Holding parameters and consider covariance, against dense linear-Gaussian solutions."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cevkf.core.linalg import pack_upper
from cevkf.estimators.consider import ConsiderError, Hold, condition, condition_packed


def _problem(seed: int = 3):  # type: ignore[no-untyped-def]
    """y = A z + v with z = (x (5), theta (2)), Gaussian prior on z."""
    rng = np.random.default_rng(seed)
    n_x, n_t, n_y = 5, 2, 12
    a = rng.standard_normal((n_y, n_x + n_t))
    r = np.diag(rng.uniform(0.5, 2.0, n_y))
    p0 = np.diag(rng.uniform(0.5, 3.0, n_x + n_t))
    z0 = rng.standard_normal(n_x + n_t)
    y = rng.standard_normal(n_y)
    return n_x, n_t, a, r, p0, z0, y


def _posterior(a, r, p0, z0, y):  # type: ignore[no-untyped-def]
    """Dense Bayesian linear regression (information form, numpy solves)."""
    info = np.linalg.solve(p0, np.eye(p0.shape[0])) + a.T @ np.linalg.solve(r, a)
    cov = np.linalg.solve(info, np.eye(info.shape[0]))
    mean = cov @ (np.linalg.solve(p0, z0) + a.T @ np.linalg.solve(r, y))
    return mean, cov


def test_holding_equals_the_estimator_that_knew_the_parameters() -> None:
    n_x, n_t, a, r, p0, z0, y = _problem()
    mean, cov = _posterior(a, r, p0, z0, y)
    t = np.array([0.3, -1.2])
    idx = np.arange(n_x, n_x + n_t)
    xc, pc = condition(mean[None], cov[None], Hold(idx, t, np.zeros((n_t, n_t))))
    # theta known: subtract its contribution and solve for x alone.
    m_known, c_known = _posterior(a[:, :n_x], r, p0[:n_x, :n_x], z0[:n_x], y - a[:, n_x:] @ t)
    np.testing.assert_allclose(xc[0, :n_x], m_known, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(xc[0, n_x:], t)
    np.testing.assert_allclose(pc[0, :n_x, :n_x], c_known, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(pc[0, n_x:, :], 0.0, atol=1e-12)


def test_consider_covariance_is_the_error_covariance_of_the_held_estimate() -> None:
    # The estimate made with theta held at t0 is linear in (x, theta, v): its exact error
    # covariance when theta ~ N(t0, C), x ~ N(x0, P0x), v ~ N(0, R).
    n_x, n_t, a, r, p0, z0, y = _problem(5)
    mean, cov = _posterior(a, r, p0, z0, y)
    idx = np.arange(n_x, n_x + n_t)
    t0 = z0[n_x:]
    c = np.array([[0.4, 0.1], [0.1, 0.2]])
    _xc, pc = condition(mean[None], cov[None], Hold(idx, t0, c))
    ax, at = a[:, :n_x], a[:, n_x:]
    pxx = p0[:n_x, :n_x]
    _, c_known = _posterior(ax, r, pxx, z0[:n_x], y)
    gain = c_known @ ax.T @ np.linalg.solve(r, np.eye(r.shape[0]))  # x^ = ... + K (y - At t0)
    # error = (K Ax - I)(x - x0) + K At (theta - t0) + K v
    e_x = gain @ ax - np.eye(n_x)
    e_t = gain @ at
    expect = e_x @ pxx @ e_x.T + e_t @ c @ e_t.T + gain @ r @ gain.T
    np.testing.assert_allclose(pc[0, :n_x, :n_x], expect, rtol=1e-9, atol=1e-12)
    # Across: the held value's error is t0 - theta, which enters the estimate as -K At.
    np.testing.assert_allclose(pc[0, :n_x, n_x:], -e_t @ c, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(pc[0, n_x:, n_x:], c)
    # Holding at the posterior's own covariance gives the joint marginal back.
    _, back = condition(mean[None], cov[None], Hold(idx, mean[idx], cov[np.ix_(idx, idx)]))
    np.testing.assert_allclose(back[0], cov, rtol=1e-9, atol=1e-12)


def test_packed_form_and_bad_covariance() -> None:
    _n_x, _n_t, a, r, p0, z0, y = _problem(7)
    mean, cov = _posterior(a, r, p0, z0, y)
    idx = np.array([1, 6])
    hold = Hold(idx, np.array([0.1, 0.2]), 0.01 * np.eye(2))
    n = cov.shape[0]
    packed = np.empty((3, n * (n + 1) // 2))
    for k in range(3):
        pack_upper(cov * (1 + k), packed[k])
    xs = np.stack([mean, 2 * mean, -mean])
    x_a, p_a = condition_packed(xs, packed, hold)
    x_b, p_b = condition(xs, np.stack([cov * (1 + k) for k in range(3)]), hold)
    # Entries that cancel to round-off (1e-18 beside 1e-2) differ in every digit between
    # two orders of summation: the tolerance has an absolute part on the matrix's scale.
    np.testing.assert_allclose(x_a, x_b, rtol=1e-10, atol=1e-13 * np.abs(x_b).max())
    for k in range(3):
        q = np.empty(n * (n + 1) // 2)
        pack_upper(np.ascontiguousarray(p_b[k]), q)
        np.testing.assert_allclose(p_a[k], q, rtol=1e-10, atol=1e-13 * np.abs(q).max())
    bad = cov.copy()
    bad[6, :] = bad[:, 6] = 0.0
    with pytest.raises(ConsiderError, match="not positive definite at 0"):
        condition(mean[None], bad[None], hold)
    with pytest.raises(ValueError, match="one value"):
        dataclasses.replace(hold, value=np.zeros(3))
