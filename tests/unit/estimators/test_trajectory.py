"""The whole-trajectory problem and its direct solution, against independent references.

- the Gauss-Newton gradient the solver assembles against finite differences of the
  cost (the factors' Jacobians are the models' own, the assembly is the solver's);
- the block-tridiagonal-arrow solve and the Takahashi selected inverse against a
  dense solve and a dense inverse of the same normal matrix;
- the iterated smoother's fixed point against the solution, in every process model
  with and without the pressure model's parameters: the smoother solves this
  problem, so both must land on the same point with the same marginal covariances.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cevkf.estimators.sequential import (
    converged_problem,
    initial_prior,
    run_filter,
    run_smoother,
    smooth,
    smooth_about,
    trajectory_problem,
)
from cevkf.estimators.trajectory import (
    _covariances,
    _normal,
    _solve_step,
    cost,
    dense_normal,
    solve_trajectory,
)
from tests.unit.estimators.test_sequential import _faulty, _model, _prior


@pytest.fixture(scope="module")
def white():  # type: ignore[no-untyped-def]
    return _faulty(white=True)


def _problem(kind: str, frames, epochs: int | None = None):  # type: ignore[no-untyped-def]
    shot, atm, sb = frames
    model = _model(kind, shot, sb, gate=0.0)
    prior = _prior(kind, shot, atm, sb)
    stream = sb.stream
    if epochs is not None:
        stream = stream.slice_epochs(0, epochs)
        prior = dataclasses.replace(prior, x_mean=prior.x_mean[:epochs])
    start = initial_prior(model, stream, prior)
    f = run_filter(model, stream, prior, start=start)
    s = run_smoother(model, stream, prior, f)
    f2, s2 = smooth_about(model, stream, prior, s.x, start)
    problem = trajectory_problem(model, stream, prior, start, stream.ok, f2.q)
    return model, stream, prior, start, problem, s2.x


@pytest.mark.parametrize("kind", ["reset", "ncr+eps+kappa", "imu+eps+kappa"])
def test_gradient_against_differences(white, kind: str) -> None:  # type: ignore[no-untyped-def]
    """``J^T r`` of half the cost, state by state, against central differences of the cost."""
    model, _, _, _, problem, x = _problem(kind, white, epochs=4)
    big, grad = dense_normal(problem, x)
    lead, kk = model.state.lead, x.shape[0]
    sig = 1.0 / np.sqrt(np.diag(big))  # a natural step for each unknown
    rng = np.random.default_rng(1)
    for idx in rng.choice(grad.shape[0], size=12, replace=False):
        h = 1e-4 * sig[idx]

        def at(step: float, idx: int = int(idx)) -> float:
            z = x.copy()
            if idx < kk * lead:
                z[idx // lead, idx % lead] += step
            else:
                z[:, lead + idx - kk * lead] += step
            return cost(problem, z).total

        num = (at(h) - at(-h)) / (2 * h) / 2.0
        assert num == pytest.approx(grad[idx], rel=1e-5, abs=1e-6 / sig[idx]), idx


@pytest.mark.parametrize("kind", ["ncr", "imu+eps+kappa"])
def test_sparse_solve_and_selected_inverse_against_dense(white, kind: str) -> None:  # type: ignore[no-untyped-def]
    model, _, _, _, problem, x = _problem(kind, white, epochs=6)
    lead, kk = model.state.lead, x.shape[0]
    big, grad = dense_normal(problem, x)
    d = np.sqrt(np.diag(big))  # equilibrated, as the solver works
    dense_step = np.linalg.solve(big / np.outer(d, d), -grad / d) / d
    dense_cov = np.linalg.solve(big / np.outer(d, d), np.eye(d.shape[0])) / np.outer(d, d)
    # Two correct solves differ by up to the equilibrated matrix's condition number times
    # the rounding unit (~1e11 for the pressure-only rates on 6 frames, ~1e6 IMU-aided).
    tol = max(1e-10, 20.0 * np.linalg.cond(big / np.outer(d, d)) * np.finfo(float).eps)
    nm = _normal(problem, x[:, :lead].copy(), x[0, lead:].copy())
    dx, dth, factor = _solve_step(nm, 0.0)
    sig = np.sqrt(np.diag(dense_cov))
    step = np.concatenate([dx.reshape(-1), dth])
    assert np.max(np.abs(step - dense_step) / sig) < tol
    cov_lead, cov_t, cross = _covariances(factor)
    for k in range(kk):
        s = slice(k * lead, (k + 1) * lead)
        ref = dense_cov[s, s]
        scale = np.outer(sig[s], sig[s])
        assert np.max(np.abs(cov_lead[k] - ref) / scale) < tol, k
        assert np.max(np.abs(cross[k] - dense_cov[s, kk * lead :])
                      / np.outer(sig[s], sig[kk * lead :])) < tol  # fmt: skip
    t = slice(kk * lead, None)
    assert np.max(np.abs(cov_t - dense_cov[t, t]) / np.outer(sig[t], sig[t])) < tol


@pytest.mark.parametrize(
    ("kind", "tol_state", "tol_sigma"),
    [
        ("reset", 1e-9, 1e-8),
        # Pressure-only on 4 ms: the rates are nearly free (a condition number ~1e11 after
        # equilibration), which limits both solutions to ~1e-5 of a sigma.
        ("ncr+eps+kappa", 1e-4, 1e-3),
        ("imu", 1e-6, 1e-4),
        ("imu+eps+kappa", 1e-6, 1e-4),
    ],
)
def test_iterated_smoother_reaches_the_trajectory_solution(  # type: ignore[no-untyped-def]
    white, kind: str, tol_state: float, tol_sigma: float
) -> None:
    """The smoother's fixed point is the problem's minimiser, with its marginal covariances.

    The solution starts from the first (not iterated) filter-smoother pass and finds
    its own way; both use the samples the smoother's gating kept.
    """
    shot, atm, sb = white
    model = _model(kind, shot, sb)
    prior = _prior(kind, shot, atm, sb)
    stream = sb.stream
    filt, sm = smooth(model, stream, prior, iterations=40, tol_sigma=1e-9)
    assert sm.converged, sm.criterion
    # No pass went uphill on its own cost (each pass's process noise is its own), beyond
    # the evaluation's rounding.
    assert all(h.cost_after <= h.cost * (1 + 1e-12) for h in sm.history)
    problem, first_x = converged_problem(model, stream, prior, filt)
    sol = solve_trajectory(problem, first_x, tol_sigma=1e-10)
    assert sol.converged, sol.criterion
    lead = model.state.lead
    sig = np.sqrt(np.einsum("kii->ki", sm.p_lead))
    sig_t = np.sqrt(np.diag(sm.p_first)[lead:])
    assert np.max(np.abs(sm.x[:, :lead] - sol.x[:, :lead]) / sig) < tol_state
    assert np.max(np.abs(sm.x[0, lead:] - sol.x[0, lead:]) / sig_t) < tol_state
    assert np.max(np.abs(np.sqrt(np.einsum("kii->ki", sol.cov_lead)) / sig - 1)) < tol_sigma
    assert np.max(np.abs(np.sqrt(np.diag(sol.cov_theta)) / sig_t - 1)) < tol_sigma
    assert cost(problem, sm.x).total == pytest.approx(sol.cost.total, rel=1e-10)
