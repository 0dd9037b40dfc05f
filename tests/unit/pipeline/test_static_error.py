"""The transducers' own calibration from their local lines, against a dense joint solve."""

from __future__ import annotations

import numpy as np

from cevkf.estimators.batch import Prior
from cevkf.pipeline.models.static_error import (
    ShapeTerm,
    local_prior,
    nominal_calibration,
    outer_sum,
    perturbed_readings,
)


def _problem(seed: int):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    n2 = 6  # three taps: (s1, s2, s3, b1, b2, b3)
    mu = rng.normal(size=n2)
    gam = np.diag(rng.uniform(0.5, 2.0, n2) ** 2)
    s = np.zeros((n2, n2))
    for j in range(3):  # the shift couples each tap's scale and bias
        a = rng.normal(size=(2, 2)) * 0.4
        idx = np.array([j, 3 + j])
        s[np.ix_(idx, idx)] = a @ a.T
    h = rng.normal(size=(20, n2))
    r = np.eye(20) * 0.3
    z = rng.normal(size=20)
    return mu, gam, s, h, r, z


def test_nominal_calibration_equals_the_joint_gaussian_posterior() -> None:
    """The path production runs: the estimators' prior from local_prior (G + S, with the
    shift's correlations), their posterior of the local lines, nominal_calibration."""
    mu, gam, s, h, r, z = _problem(3)
    n2 = mu.shape[0]
    prior = local_prior(Prior(np.zeros((1, 3)), np.full(3, np.inf), mu, np.sqrt(np.diag(gam))), s)
    # The estimator: local lines g' = g + d with the prior local_prior gives, z = H g' + v.
    info = prior.g_information()
    pp = np.linalg.solve(info + h.T @ np.linalg.solve(r, h), np.eye(n2))
    gp = mu + pp @ h.T @ np.linalg.solve(r, z - h @ mu)
    g, cov = nominal_calibration(gp, pp, prior, s, np.ones(n2, dtype=bool))
    # Dense: the joint (g, d) with prior blockdiag(G, S) and z = H (g + d) + v.
    big_h = np.hstack([h, h])
    p0 = np.block([[gam, np.zeros((n2, n2))], [np.zeros((n2, n2)), s]])
    m0 = np.concatenate([mu, np.zeros(n2)])
    cov_j = p0 - p0 @ big_h.T @ np.linalg.solve(big_h @ p0 @ big_h.T + r, big_h @ p0)
    mean_j = m0 + p0 @ big_h.T @ np.linalg.solve(big_h @ p0 @ big_h.T + r, z - big_h @ m0)
    assert np.allclose(g, mean_j[:n2], atol=1e-10)
    assert np.allclose(cov, cov_j[:n2, :n2], atol=1e-10)


def test_parameters_held_at_the_prior_keep_the_transducers_own_variance() -> None:
    mu, gam, s, *_ = _problem(4)
    n2 = mu.shape[0]
    prior = Prior(np.zeros((1, 3)), np.full(3, np.inf), mu, np.sqrt(np.diag(gam + s)))
    g, cov = nominal_calibration(mu, np.diag(np.diag(gam + s)), prior, s, np.zeros(n2, bool))
    assert np.allclose(g, mu)
    assert np.allclose(np.diag(cov), np.diag(gam))


def test_perturbation_touches_only_its_tap_and_outer_sum_adds_outer_products() -> None:
    values = np.linspace(1e5, 3e5, 12)
    tap = np.arange(12) % 3
    term = ShapeTerm(1, 2e5, 1e5, np.array([30.0, -8.0]))
    out = perturbed_readings(values, tap, term)
    u = (values - 2e5) / 1e5
    # Legendre P2 = (3u^2 - 1)/2 and P3 = (5u^3 - 3u)/2, written out.
    shape = 30.0 * (3 * u**2 - 1) / 2 - 8.0 * (5 * u**3 - 3 * u) / 2
    assert np.allclose(out - values, np.where(tap == 1, shape, 0.0))
    d = [np.array([[1.0, 2.0]]), np.array([[0.0, -1.0]])]
    assert np.allclose(outer_sum(d)[0], np.array([[1.0, 2.0], [2.0, 5.0]]))
