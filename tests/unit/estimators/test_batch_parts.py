"""The named parts of the batch solver (cevkf.estimators.batch.solve) on their own.

The problem's cost against the cost written out (weighted residuals plus each
prior's quadratic term), the line-search trial against the problem evaluated
at the trial point, and the verdict on a rejected step in each of its three
branches.
"""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.estimators.batch import Prior
from cevkf.estimators.batch.solve import _Problem, _trial_cost, rejected_step_verdict
from tests.unit.estimators.test_batch import _synthetic


def _problem(use_prior: bool):  # type: ignore[no-untyped-def]
    model, data, truth, prior = _synthetic(40, 5)
    n_inst, n = data.n_instants, data.n_taps
    x_info = prior.x_info(n_inst) if use_prior else np.zeros((n_inst, 3))
    g_info = prior.g_information() if use_prior else np.zeros((2 * n, 2 * n))
    prob = _Problem(model, data, None, data.weight.copy(), x_info, g_info, np.zeros(0), prior,
                    prior if use_prior else None, use_prior, np.ones(2 * n, dtype=bool),
                    prior.x_mean if use_prior else None)  # fmt: skip
    return prob, data, truth, prior


@pytest.mark.parametrize("use_prior", [True, False])
def test_the_cost_is_the_weighted_residuals_and_the_priors(use_prior: bool) -> None:
    prob, data, truth, prior = _problem(use_prior)
    rng = np.random.default_rng(1)
    x = truth[0] + np.array([0.01, 0.01, -0.01]) * rng.standard_normal(truth[0].shape)
    g = truth[1] * (1 + 1e-3 * rng.standard_normal(truth[1].shape))
    theta = np.zeros(0)
    lin = prob.linearise(x, g, theta)
    r = data.y_pa - lin.h
    expect = float(np.sum(data.weight * r * r))
    if use_prior:
        sig = np.broadcast_to(np.asarray(prior.x_sigma, dtype=float), x.shape)
        fin = np.isfinite(sig)
        expect += float(np.sum(((x - prior.x_mean)[fin] / sig[fin]) ** 2))
        expect += float(np.sum(((g - prior.g_mean) / prior.g_sigma) ** 2))
    assert prob.cost(r, x, g, theta) == pytest.approx(expect, rel=1e-12)


def test_a_trial_is_the_problem_at_the_trial_point() -> None:
    prob, data, truth, prior = _problem(True)
    x, g, theta = truth[0].copy(), truth[1].copy(), np.zeros(0)
    lin = prob.linearise(x, g, theta)
    step = prob.step(lin, data.y_pa - lin.h, x, g, theta)
    trials: dict = {}
    c = _trial_cost(prob, step, x, g, theta, trials, 0.5)
    x_t = x + 0.5 * step.dx
    g_t = g + 0.5 * step.dg
    lin_t = prob.linearise(x_t, g_t, theta)
    assert c == prob.cost(data.y_pa - lin_t.h, x_t, g_t, theta)
    assert trials[0.5].cost == c
    np.testing.assert_array_equal(trials[0.5].x, x_t)
    assert isinstance(prior, Prior)


def test_the_verdict_on_a_rejected_step() -> None:
    ok, why = rejected_step_verdict(True, 5.0, 1.0, 100.0, 1e-4)
    assert ok and "sigma for every parameter" in why
    ok, why = rejected_step_verdict(False, 0.5, 1.0, 100.0, 1e-4)
    assert ok and "minimum to rounding" in why
    ok, why = rejected_step_verdict(False, 5.0, 1.0, 100.0, 1e-4)
    assert not ok and "line search failed" in why and "100" in why
