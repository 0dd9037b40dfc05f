"""The EKF's scalar update against the Joseph form written as matrix products."""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.estimators.ekf import scalar_update


@pytest.mark.parametrize("seed", range(5))
def test_scalar_update_equals_the_dense_joseph_form(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 40
    a = rng.normal(size=(n, n)) * 10.0 ** rng.uniform(-4, 2, size=n)
    p = a @ a.T + 1e-6 * np.eye(n)
    p = 0.5 * (p + p.T)
    p = np.triu(p) + np.triu(p, 1).T  # exactly symmetric, as the filter keeps it
    h = np.zeros(n)
    nz = rng.choice(n, size=12, replace=False)
    h[nz] = rng.normal(size=12)
    x = rng.normal(size=n)
    nu, r = float(rng.normal()), float(10.0 ** rng.uniform(-3, 1))

    s = h @ p @ h + r
    k = p @ h / s
    ikh = np.eye(n) - np.outer(k, h)
    p_joseph = ikh @ p @ ikh.T + r * np.outer(k, k)

    x1, p1 = x.copy(), p.copy()
    ok, nis = scalar_update(x1, p1, h, nu, r, 0.0, np.empty(n), np.empty(n))
    assert ok and nis == pytest.approx(nu * nu / s, rel=1e-12)
    np.testing.assert_allclose(x1, x + k * nu, rtol=1e-10, atol=1e-12 * np.abs(x).max())
    scale = np.sqrt(np.outer(np.diag(p), np.diag(p)))
    assert np.max(np.abs(p1 - p_joseph) / scale) < 1e-9
    assert np.array_equal(p1, p1.T)  # symmetric bit for bit
    np.linalg.cholesky(p1)


def test_scalar_update_gate_leaves_the_state_alone() -> None:
    n = 6
    p = np.eye(n)
    h = np.zeros(n)
    h[2] = 1.0
    x = np.zeros(n)
    ok, nis = scalar_update(x, p, h, 10.0, 1.0, 9.0, np.empty(n), np.empty(n))
    assert not ok and nis == pytest.approx(50.0)
    assert np.array_equal(p, np.eye(n)) and not x.any()


def test_no_positive_innovation_variance_marks_the_state() -> None:
    # An exact reading of an exact state: no division by zero, a non-finite state that
    # the filter's epoch check turns into a divergence error naming the epoch.
    n = 4
    p = np.zeros((n, n))
    h = np.zeros(n)
    h[1] = 1.0
    x = np.ones(n)
    ok, nis = scalar_update(x, p, h, 0.5, 0.0, 0.0, np.empty(n), np.empty(n))
    assert not ok and np.isnan(nis) and np.isnan(x[0])
    assert not p.any()
