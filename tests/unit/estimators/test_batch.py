"""Batch estimators against dense solves, closed forms and simulated truth."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from cevkf.estimators.batch import (
    BatchOptions,
    EstimationWarning,
    ModelParameters,
    PressureData,
    Prior,
    arrow_step,
    linear_responses,
    solve_batch,
)
from cevkf.estimators.batch.model import _linearise
from cevkf.pressure import tap_pressures
from tests.helpers import default_series


def _dense(p, b, w, r, x, g, xi, xm, gi, gm):  # type: ignore[no-untyped-def]
    """The full normal equations, dense, from the explicit Jacobian."""
    n_inst, n = p.shape
    npar = 2 * n + 3 * n_inst
    jac = np.zeros((n_inst * n, npar))
    for t in range(n_inst):
        for i in range(n):
            row = t * n + i
            jac[row, i] = p[t, i]
            jac[row, n + i] = 1.0
            jac[row, 2 * n + 3 * t : 2 * n + 3 * t + 3] = b[t, i]
    wd = np.diag(w.reshape(-1))
    info = np.diag(np.concatenate([np.zeros(2 * n), xi.reshape(-1)]))
    info[: 2 * n, : 2 * n] = gi if gi.ndim == 2 else np.diag(gi)
    h = jac.T @ wd @ jac + info
    rhs = jac.T @ wd @ r.reshape(-1) + info @ np.concatenate([gm - g, (xm - x).reshape(-1)])
    return np.linalg.solve(h, rhs), np.linalg.inv(h)


@pytest.mark.parametrize("with_prior", [True, False, "correlated"])
def test_back_substitution_equals_dense_solve(with_prior: bool | str) -> None:
    """With no prior, a diagonal one, and each tap's scale and bias correlated a priori (the
    transducers' static error: the production prior, ``Prior.g_cov``)."""
    rng = np.random.default_rng(1 if with_prior else 2)
    n_inst, n = 8, 5
    p = rng.uniform(1e5, 2e5, (n_inst, n))
    b = rng.normal(size=(n_inst, n, 3)) * 1e4
    w = rng.uniform(0.5, 2.0, (n_inst, n)) * 1e-6
    r = rng.normal(size=(n_inst, n)) * 1e3
    x = rng.normal(size=(n_inst, 3))
    g = np.concatenate([1 + 0.01 * rng.normal(size=n), 100 * rng.normal(size=n)])
    if with_prior:
        xi = rng.uniform(0.1, 2.0, (n_inst, 3))
        gi = np.concatenate([np.full(n, 1e4), np.full(n, 1e-6)]) * rng.uniform(0.5, 2, 2 * n)
    else:
        xi = np.zeros((n_inst, 3))
        gi = np.zeros(2 * n)
    if with_prior == "correlated":
        sd = 1.0 / np.sqrt(gi)
        cov = np.diag(sd**2)
        for j in range(n):
            cov[j, n + j] = cov[n + j, j] = -0.88 * sd[j] * sd[n + j]
        gi = Prior(np.zeros((1, 3)), np.ones(3), g, sd, g_cov=cov).g_information()
        assert np.allclose(gi @ cov, np.eye(2 * n), atol=1e-9)
    xm = rng.normal(size=(n_inst, 3))
    gm = g + 0.01
    step = arrow_step(p, b, w, r, x, g, xi, xm, gi, gm, np.ones(2 * n, dtype=bool))
    d, cov = _dense(p, b, w, r, x, g, xi, xm, gi, gm)

    def rel(a: np.ndarray, e: np.ndarray) -> float:
        return float(np.max(np.abs(a - e)) / np.max(np.abs(e)))

    assert rel(step.dg, d[: 2 * n]) <= 1e-9
    assert rel(step.dx, d[2 * n :].reshape(n_inst, 3)) <= 1e-9
    assert rel(step.cov_g, cov[: 2 * n, : 2 * n]) <= 1e-9
    cx = np.array(
        [
            cov[2 * n + 3 * t : 2 * n + 3 * t + 3, 2 * n + 3 * t : 2 * n + 3 * t + 3]
            for t in range(n_inst)
        ]
    )
    assert rel(step.cov_x, cx) <= 1e-9


def test_back_substitution_with_model_parameters_equals_dense_solve() -> None:
    # Three model parameters as further (dense) globals: the dense normal equations with
    # their columns, some instants without data and one tap's calibration held.
    rng = np.random.default_rng(9)
    n_inst, n, mt = 9, 4, 3
    p = rng.uniform(1e5, 2e5, (n_inst, n))
    b = rng.normal(size=(n_inst, n, 3)) * 1e4
    e = rng.normal(size=(n_inst, n, mt)) * 2e3
    w = rng.uniform(0.5, 2.0, (n_inst, n)) * 1e-6
    w[2] = 0.0
    r = rng.normal(size=(n_inst, n)) * 1e3
    x = rng.normal(size=(n_inst, 3))
    g = np.concatenate([1 + 0.01 * rng.normal(size=n), 100 * rng.normal(size=n)])
    theta = 0.01 * rng.normal(size=mt)
    xi = rng.uniform(0.1, 2.0, (n_inst, 3))
    gi = np.concatenate([np.full(n, 1e4), np.full(n, 1e-6)]) * rng.uniform(0.5, 2, 2 * n)
    ti = np.full(mt, 400.0)
    xm = rng.normal(size=(n_inst, 3))
    gm = g + 0.01
    free = np.ones(2 * n, dtype=bool)
    free[[1, n + 1]] = False
    step = arrow_step(p, b, w, r, x, g, xi, xm, gi, gm, free, lin_e=e, theta=theta, theta_info=ti)
    # Dense: parameters (free g, theta, x_1..x_N).
    fi = np.flatnonzero(free)
    nf = fi.size
    npar = nf + mt + 3 * n_inst
    jac = np.zeros((n_inst * n, npar))
    for t in range(n_inst):
        for i in range(n):
            row = t * n + i
            cols = np.concatenate([p[t, i] * (np.arange(n) == i), 1.0 * (np.arange(n) == i)])
            jac[row, :nf] = cols[fi]
            jac[row, nf : nf + mt] = e[t, i]
            jac[row, nf + mt + 3 * t : nf + mt + 3 * t + 3] = b[t, i]
    info = np.diag(np.concatenate([gi[fi], ti, xi.reshape(-1)]))
    h = jac.T @ np.diag(w.reshape(-1)) @ jac + info
    dev = np.concatenate([(gm - g)[fi], -theta, (xm - x).reshape(-1)])
    rhs = jac.T @ (w.reshape(-1) * r.reshape(-1)) + info @ dev
    d = np.linalg.solve(h, rhs)
    cov = np.linalg.solve(h, np.eye(npar))

    def rel(a: np.ndarray, ex: np.ndarray) -> float:
        return float(np.max(np.abs(a - ex)) / np.max(np.abs(ex)))

    assert rel(step.dg[fi], d[:nf]) <= 1e-9 and np.all(step.dg[~free] == 0.0)
    assert rel(step.dtheta, d[nf : nf + mt]) <= 1e-9
    assert rel(step.dx, d[nf + mt :].reshape(n_inst, 3)) <= 1e-9
    assert rel(step.cov_t, cov[nf : nf + mt, nf : nf + mt]) <= 1e-9
    assert rel(step.cov_gt[fi], cov[:nf, nf : nf + mt]) <= 1e-9
    xs = [slice(nf + mt + 3 * t, nf + mt + 3 * t + 3) for t in range(n_inst)]
    assert rel(step.cov_x, np.array([cov[q, q] for q in xs])) <= 1e-9
    assert rel(step.cov_xt, np.array([cov[q, nf : nf + mt] for q in xs])) <= 1e-9


def _synthetic(n_inst: int, seed: int, layout: str = "9tap"):  # type: ignore[no-untyped-def]
    """Measurements made with the estimator's own model: a test of the machinery."""
    rng = np.random.default_rng(seed)
    model = default_series(layout)
    n = model.layout.n_taps
    t = np.linspace(0.0, 1.0, n_inst)
    mach = 1.3 - 0.8 * t
    alpha = np.radians(15.0 + 10.0 * np.sin(2 * np.pi * 3.0 * t))
    beta = np.radians(8.0 * np.cos(2 * np.pi * 3.0 * t))
    p_inf = np.full(n_inst, 1.0e5)
    s_true = 1.0 + 0.01 * rng.standard_normal(n)
    b_true = 5000.0 * rng.standard_normal(n)
    sigma = model.layout.noise_sigma_pa
    p = tap_pressures(model, mach, alpha, beta, p_inf).p_pa
    y = s_true * p + b_true + sigma * rng.standard_normal((n_inst, n))
    w = np.broadcast_to(1.0 / sigma**2, (n_inst, n)).copy()
    data = PressureData(t, y, w, p_inf)
    truth = (np.column_stack([mach, alpha, beta]), np.concatenate([s_true, b_true]))
    prior = Prior(
        np.column_stack(
            [mach + 0.01 * rng.standard_normal(n_inst), np.zeros(n_inst), np.zeros(n_inst)]
        ),
        np.array([0.01 * np.sqrt(20.0), np.inf, np.inf]),
        np.concatenate([np.ones(n), np.zeros(n)]),
        np.concatenate([np.full(n, 0.01), np.full(n, 5000.0)]),
    )
    return model, data, truth, prior


def test_model_parameters_are_recovered_and_cover_the_truth() -> None:
    # Pressures from the table plus a known FADS epsilon through three knots: estimated
    # with the calibration, epsilon comes back within its sigma and the flight within 3 sigma.
    from cevkf.estimators.batch import ModelParameters
    from cevkf.pressure import EpsilonCorrectedModel

    rng = np.random.default_rng(12)
    base = default_series("9tap")
    n, n_inst = base.layout.n_taps, 400
    t = np.linspace(0.0, 1.0, n_inst)
    mach = 2.2 - 1.2 * t
    alpha = np.radians(12.0 + 9.0 * np.sin(2 * np.pi * 4.0 * t))
    beta = np.radians(7.0 * np.cos(2 * np.pi * 4.0 * t))
    knots = np.array([1.0, 1.6, 2.2])
    eps_true = np.array([0.07, 0.04, 0.02])
    truth = EpsilonCorrectedModel(base, knots, eps_true)
    p_inf = np.full(n_inst, 5.0e4)
    s_true = 1.0 + 0.01 * rng.standard_normal(n)
    b_true = 3000.0 * rng.standard_normal(n)
    sigma = base.layout.noise_sigma_pa
    y = s_true * tap_pressures(truth, mach, alpha, beta, p_inf).p_pa + b_true
    y += sigma * rng.standard_normal((n_inst, n))
    data = PressureData(t, y, np.broadcast_to(1.0 / sigma**2, (n_inst, n)).copy(), p_inf)
    prior = Prior(
        np.column_stack([mach, np.zeros(n_inst), np.zeros(n_inst)]),
        np.array([0.02, np.inf, np.inf]),
        np.concatenate([np.ones(n), np.zeros(n)]),
        np.concatenate([np.full(n, 0.01), np.full(n, 5000.0)]),
    )
    opt = BatchOptions(outlier_sigma=0.0)
    mp = ModelParameters(knots, np.full(3, 0.05))
    x_true = np.column_stack([mach, alpha, beta])
    # Pressures alone hardly tell epsilon from the calibration and Mach (the a priori
    # stays nearly whole), but what is reported covers the truth.
    weak = solve_batch(base, data, method="minvar", prior=prior, options=opt, model_params=mp)
    sig = np.sqrt(np.diag(weak.theta_cov))
    assert weak.converged and np.all(sig < 0.05)
    assert np.all(np.abs(weak.theta - eps_true) <= 3 * sig)
    assert np.mean(np.abs(weak.x - x_true) <= 3 * weak.x_sigma) >= 0.99
    # With the flight known well (an independent reference, as the IMU-aided kinematics
    # give the filter) epsilon is determined and the flight loses the model error's bias.
    x_ref = x_true + np.array([0.002, 0.003, 0.003]) * rng.standard_normal((n_inst, 3))
    known = dataclasses.replace(prior, x_mean=x_ref, x_sigma=np.array([0.002, 0.003, 0.003]))
    sol = solve_batch(base, data, method="minvar", prior=known, options=opt, model_params=mp)
    sig = np.sqrt(np.diag(sol.theta_cov))
    assert np.all(np.abs(sol.theta - eps_true) <= 3 * sig) and np.all(sig < 0.3 * 0.05)
    assert np.mean(np.abs(sol.x - x_true) <= 3 * sol.x_sigma) >= 0.99
    assert sol.x_theta_cov.shape == (n_inst, 3, 3) and sol.g_theta_cov.shape == (2 * n, 3)


def test_a_warm_start_reaches_the_cold_start_optimum_in_fewer_iterations() -> None:
    # The static error's consider runs re-solve a slightly perturbed problem from the
    # solution: only the starting point changes.
    model, data, _, prior = _synthetic(12, 3)
    opt = BatchOptions(tol=1e-10, outlier_sigma=0)
    sol = solve_batch(model, data, method="minvar", prior=prior, options=opt)
    nudged = dataclasses.replace(data, y_pa=data.y_pa + 30.0 * np.sin(data.y_pa / 7e3))
    cold = solve_batch(model, nudged, method="minvar", prior=prior, options=opt)
    warm = solve_batch(model, nudged, method="minvar", prior=prior, options=opt, start=sol)
    _assert_same_solution(warm, cold)
    assert warm.iterations < cold.iterations


@pytest.mark.parametrize("with_model", [False, True])
def test_linear_responses_are_the_derivative_of_the_solution(with_model: bool) -> None:
    # The consider covariances' map against central differences of the nonlinear solver's
    # converged solutions of the perturbed problem (an independent route). Noise-free
    # readings and priors centred on the truth put the solution where every residual is
    # zero, so that Gauss-Newton's normal matrix is the cost's exact Hessian and the two
    # must agree to the solver's tolerance. Lost samples and an instant with too few taps.
    model, data, (x_true, g_true), prior = _synthetic(60, 5)
    n = model.layout.n_taps
    pressures = tap_pressures(model, x_true[:, 0], x_true[:, 1], x_true[:, 2], data.p_inf_pa)
    w = data.weight.copy()
    w[7, 2:] = 0.0  # two taps left: not estimated
    w[11, 4] = w[30, 0] = 0.0
    data = dataclasses.replace(data, y_pa=g_true[:n] * pressures.p_pa + g_true[n:], weight=w)
    prior = dataclasses.replace(prior, x_mean=x_true.copy(), g_mean=g_true.copy())
    mp = (
        ModelParameters(np.array([0.5, 0.9, 1.3]), np.full(3, 0.05), np.array([0.5, 1.3]), 4)
        if with_model
        else None
    )
    opt = BatchOptions(tol=1e-11, outlier_sigma=0, cost_rtol=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EstimationWarning)
        sol = solve_batch(model, data, prior=prior, options=opt, model_params=mp)
        assert sol.converged and not sol.valid[7]
        rng = np.random.default_rng(8)
        deltas = [40.0 * np.sin(data.y_pa / 7e3 + rng.uniform(0, 6)) for _ in range(2)]
        deltas[1][:, 3] = 0.0  # one tap untouched, as a static-error component leaves them
        got = linear_responses(model, data, sol, deltas, prior=prior, model_params=mp)
        h = 1e-2
        for delta, lin in zip(deltas, got, strict=True):
            moved = [
                solve_batch(model, dataclasses.replace(data, y_pa=data.y_pa + sgn * h * delta),
                            prior=prior, options=opt, model_params=mp, start=sol)
                for sgn in (1.0, -1.0)
            ]  # fmt: skip
            sigmas = [("x", sol.x_sigma), ("g", sol.g_sigma)]
            if with_model:
                sigmas.append(("theta", np.sqrt(np.diag(sol.theta_cov))))
            for key, sig in sigmas:
                want = (getattr(moved[0], key) - getattr(moved[1], key)) / (2 * h)
                have = getattr(lin, key) - getattr(sol, key)
                assert np.all(np.isnan(have) == np.isnan(want))
                ok = np.isfinite(want)
                assert np.nanmax(np.abs(want / sig)) > 1e-2  # responses of some 0.05 sigma
                np.testing.assert_allclose(have[ok] / sig[ok], want[ok] / sig[ok], rtol=0,
                                           atol=1e-7)  # fmt: skip


def test_response_steps_reach_the_perturbed_solution() -> None:
    # With noisy readings the normal matrix leaves out the cost's curvature: the first
    # step (the linear map) misses the perturbed problem's solution, and further
    # Gauss-Newton steps of that problem converge to it (the nonlinear solver's answer).
    model, data, _, prior = _synthetic(60, 5)
    mp = ModelParameters(np.array([0.5, 0.9, 1.3]), np.full(3, 0.05), np.array([0.5, 1.3]), 4)
    opt = BatchOptions(tol=1e-11, outlier_sigma=0, cost_rtol=0.0)
    sol = solve_batch(model, data, prior=prior, options=opt, model_params=mp)
    delta = 400.0 * np.sin(data.y_pa / 7e3 + 1.0)
    full = solve_batch(model, dataclasses.replace(data, y_pa=data.y_pa + delta), prior=prior,
                       options=opt, model_params=mp, start=sol)  # fmt: skip
    assert np.max(np.abs(full.x - sol.x) / sol.x_sigma) > 0.2
    miss = []
    for steps in (1, 2, 3, 12):
        r = linear_responses(model, data, sol, [delta], prior=prior, model_params=mp,
                             steps=steps)[0]  # fmt: skip
        miss.append(max(np.max(np.abs(r.x - full.x) / sol.x_sigma),
                        np.max(np.abs(r.g - full.g) / sol.g_sigma)))  # fmt: skip
    assert miss[0] > 0.01 and miss[0] > miss[1] > miss[2] and miss[3] < 1e-6, miss


def test_converged_solution_is_a_fixed_point_of_dense_gauss_newton() -> None:
    model, data, _, prior = _synthetic(12, 3)
    sol = solve_batch(
        model, data, method="minvar", prior=prior, options=BatchOptions(tol=1e-10, outlier_sigma=0)
    )
    assert sol.converged
    lin = _linearise(model, data, sol.x, sol.g)
    r = data.y_pa - lin.h
    d, cov = _dense(
        lin.p,
        lin.b,
        data.weight,
        r,
        sol.x,
        sol.g,
        prior.x_info(12),
        prior.x_mean,
        prior.g_info(),
        prior.g_mean,
    )
    sd = np.sqrt(np.diag(cov))
    assert np.max(np.abs(d) / sd) < 1e-5  # the dense step from there is nil
    n = model.layout.n_taps
    np.testing.assert_allclose(sol.g_sigma, sd[: 2 * n], rtol=1e-9)


def test_minvar_errors_are_consistent_with_sigmas() -> None:
    from scipy.stats import chi2

    n_inst = 400
    model, data, (x_true, g_true), prior = _synthetic(n_inst, 4)
    sol = solve_batch(model, data, method="minvar", prior=prior)
    assert sol.converged
    z = np.abs(sol.x - x_true) / sol.x_sigma
    assert np.all(np.mean(z < 3.0, axis=0) > 0.98)
    zg = np.abs(sol.g - g_true) / sol.g_sigma
    assert np.all(zg < 4.5)
    assert 0.9 < sol.chi2 / sol.dof < 1.1
    # Joint NEES of the calibration with its full covariance: chi-square, 2n dof.
    n = model.layout.n_taps
    eg = sol.g - g_true
    nees_g = float(eg @ np.linalg.solve(sol.g_cov, eg))
    assert nees_g < chi2.ppf(0.999, 2 * n), nees_g
    # Joint NEES over every parameter (3N locals and 2n globals): e^T H e with H the
    # information matrix of the linearised problem (the inverse of the joint
    # covariance, cross terms included), built here from the Jacobian blocks rather
    # than from the solver's covariances: chi-square with 3N + 2n dof.
    lin = _linearise(model, data, sol.x, sol.g)
    ex = sol.x - x_true
    je = lin.p * eg[None, :n] + eg[None, n:] + np.einsum("tik,tk->ti", lin.b, ex)
    nees = (
        float(np.sum(data.weight * je * je))
        + float(np.sum(prior.x_info(n_inst) * ex * ex))
        + float(np.sum(prior.g_info() * eg * eg))
    )
    dof = 3 * n_inst + 2 * n
    lo, hi = chi2.ppf([0.001, 0.999], dof)
    assert lo < nees < hi, (nees, dof)


def test_fixed_calibration_is_per_instant_least_squares() -> None:
    model, data, (x_true, g_true), prior = _synthetic(50, 5)
    n = model.layout.n_taps
    exact = Prior(prior.x_mean, prior.x_sigma, g_true, prior.g_sigma)
    sol = solve_batch(
        model, data, method="ls", prior=exact, options=BatchOptions(estimate_global=False)
    )
    np.testing.assert_array_equal(sol.g, g_true)
    # Held at the prior, the calibration reports the prior's sigma, uncorrelated (the
    # variance the consider covariance below carries), never a false zero.
    np.testing.assert_array_equal(sol.g_sigma, prior.g_sigma)
    assert np.count_nonzero(sol.g_cov - np.diag(np.diag(sol.g_cov))) == 0
    assert not sol.g_estimated.any()
    z = np.abs(sol.x - x_true) / sol.x_sigma
    assert np.mean(z < 3.0) > 0.97
    # Each instant's covariance is the inverse of its own Fisher information plus
    # the calibration prior's uncertainty carried through (a consider covariance),
    # computed here densely per instant.
    lin = _linearise(model, data, sol.x, g_true)
    for t in (0, 17, 49):
        a_t = np.hstack([np.diag(lin.p[t]), np.eye(n)])
        wt = np.diag(data.weight[t])
        fisher = lin.b[t].T @ wt @ lin.b[t]
        k_t = np.linalg.solve(fisher, lin.b[t].T @ wt @ a_t)
        expect = np.linalg.inv(fisher) + k_t @ np.diag(prior.g_sigma**2) @ k_t.T
        np.testing.assert_allclose(sol.x_cov[t], expect, rtol=1e-8)


def test_degenerate_inputs() -> None:
    model, data, _, prior = _synthetic(60, 6)
    w = data.weight.copy()
    w[10, 2:] = 0.0  # instant 10 keeps two taps only
    w[:, 4] = 0.0  # tap 4 is dead
    bad = PressureData(data.t_s, data.y_pa, w, data.p_inf_pa)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", EstimationWarning)
        sol = solve_batch(model, bad, method="minvar", prior=prior)
    messages = " | ".join(str(c.message) for c in caught)
    # Taps are named by their layout name.
    assert "fewer than 3 usable taps" in messages and "tap P4 has no usable sample" in messages
    assert not sol.valid[10] and np.isnan(sol.x[10]).all()
    assert sol.valid.sum() == 59
    # A dead tap's calibration stays at the prior, and so does its reported sigma.
    assert sol.g[4] == prior.g_mean[4] and sol.g_sigma[4] == prior.g_sigma[4]
    assert not sol.g_estimated[4] and sol.g_estimated[3]
    assert sol.converged


def test_outliers_are_rejected() -> None:
    model, data, (x_true, _), prior = _synthetic(200, 7)
    y = data.y_pa.copy()
    y[[20, 80, 150], [1, 5, 7]] += 4.0e5  # bit-error spikes
    spiky = PressureData(data.t_s, y, data.weight, data.p_inf_pa)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EstimationWarning)
        sol = solve_batch(model, spiky, method="minvar", prior=prior)
    assert sol.n_outliers >= 3
    assert np.isnan(sol.residual_pa[20, 1]) and np.isnan(sol.residual_pa[150, 7])
    z = np.abs(sol.x - x_true) / sol.x_sigma
    assert np.mean(z < 3.0) > 0.97


def test_flat_pressure_history_warns() -> None:
    model, data, _, prior = _synthetic(100, 8)
    # Freeze the flight: constant condition, so scale and bias cannot separate.
    y = np.broadcast_to(data.y_pa[50], data.y_pa.shape).copy()
    y += model.layout.noise_sigma_pa * np.random.default_rng(0).standard_normal(y.shape)
    flat = PressureData(data.t_s, y, data.weight, data.p_inf_pa)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", EstimationWarning)
        solve_batch(model, flat, method="minvar", prior=prior)
    assert any("separated mostly by the prior" in str(c.message) for c in caught)


def test_through_zero_total_angle_of_attack() -> None:
    from cevkf.core.angles import total_angle_of_attack

    model = default_series("9tap")
    n_inst = 161
    t = np.linspace(0, 1, n_inst)
    # Both angles vanish together at t = 0.5, a sampled instant (index 80): the path
    # passes exactly through alpha_t = 0, approached along a curve (the wind's clock
    # angle turns through it), with neighbours at a few hundredths of a degree.
    s = t - 0.5
    alpha = np.radians(6.0 * s + 20.0 * s**2)
    beta = np.radians(4.0 * np.sin(2 * np.pi * s))
    at = np.degrees(total_angle_of_attack(alpha, beta))
    assert at[80] == 0.0 and 0.0 < at[79] < 0.2 and 0.0 < at[81] < 0.2
    mach = np.full(n_inst, 0.9)
    p = tap_pressures(model, mach, alpha, beta, 1e5).p_pa
    rng = np.random.default_rng(9)
    y = p + 200.0 * rng.standard_normal(p.shape)
    data = PressureData(t, y, np.full(p.shape, 1 / 200.0**2), np.full(n_inst, 1e5))
    n = 9
    prior = Prior(
        np.column_stack([mach, 0 * t, 0 * t]),
        np.array([np.inf, np.inf, np.inf]),
        np.concatenate([np.ones(n), np.zeros(n)]),
        np.full(2 * n, 1.0),
    )
    sol = solve_batch(
        model, data, method="ls", prior=prior, options=BatchOptions(estimate_global=False)
    )
    assert sol.converged and sol.valid.all()
    truth = np.column_stack([mach, alpha, beta])
    err = np.abs(sol.x - truth)
    assert np.all(err < 5 * sol.x_sigma)
    # Nothing singular at alpha_t = 0: the sigmas there are finite and like their
    # neighbours' (the model is smooth in the cross-flow), and so are the estimates.
    sig = sol.x_sigma
    assert np.all(np.isfinite(sig))
    assert np.all(np.abs(sig[80] / sig[[79, 81]].mean(axis=0) - 1.0) < 0.05)
    assert np.all(err[78:83] < 5 * sig[78:83])


class _WrongSlopes:
    """The estimator's model with its partial derivatives negated: every Gauss-Newton
    step then points uphill, so no fraction of it can lower the cost."""

    def __init__(self, model) -> None:  # type: ignore[no-untyped-def]
        self._m = model
        self.layout = model.layout
        self.gamma = model.gamma

    def cp(self, mach, alpha, beta):  # type: ignore[no-untyped-def]
        cp, dm, da, db = self._m.cp(mach, alpha, beta)
        return cp, -dm, -da, -db


def test_a_step_that_never_lowers_the_cost_is_rejected() -> None:
    model, data, _, prior = _synthetic(40, 11)
    wrong = _WrongSlopes(model)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EstimationWarning)
        sol = solve_batch(
            wrong, data, method="minvar", prior=prior, options=BatchOptions(outlier_sigma=0)
        )
    assert not sol.converged
    assert "line search failed" in sol.criterion
    # The rejected step left the point where it was: the cost never went up.
    assert np.all(np.diff(sol.history) <= 1e-9 * sol.history[0])
    lin = _linearise(model, data, sol.x, sol.g)
    r = data.y_pa - lin.h
    cost_end = float(
        np.sum(data.weight * r * r)
        + np.sum(prior.x_info(40) * (sol.x - prior.x_mean) ** 2)
        + np.sum(prior.g_info() * (sol.g - prior.g_mean) ** 2)
    )
    assert cost_end <= sol.history[0] * (1 + 1e-9)


# --- the compiled kernels against independent dense computations -----------------------------


def test_lm_step_kernel_is_the_damped_normal_equations() -> None:
    from cevkf.estimators.batch.localfit import _lm_step_kernel

    rng = np.random.default_rng(21)
    m, n = 30, 9
    jac = rng.normal(size=(m, n, 3)) * 1e4
    w = rng.uniform(0.5, 2.0, (m, n)) * 1e-6
    w[3, :4] = 0.0  # unusable samples carry no weight
    r = rng.normal(size=(m, n)) * 1e3
    x_info = rng.uniform(0.0, 2.0, (m, 3))
    x_dev = rng.normal(size=(m, 3))
    lam = 10.0 ** rng.uniform(-9, 1, m)
    step, sig, ok = np.empty((m, 3)), np.empty((m, 3)), np.empty(m, dtype=bool)
    _lm_step_kernel(jac, w, r, x_info, x_dev, lam, step, sig, ok)
    assert ok.all()
    for t in range(m):
        nmat = jac[t].T @ np.diag(w[t]) @ jac[t] + np.diag(x_info[t])
        grad = jac[t].T @ (w[t] * r[t]) + x_info[t] * x_dev[t]
        damped = nmat + lam[t] * np.diag(np.diag(nmat))
        np.testing.assert_allclose(step[t], np.linalg.solve(damped, grad), rtol=1e-10)
        cov = np.linalg.solve(nmat, np.eye(3))
        np.testing.assert_allclose(sig[t], np.sqrt(np.diag(cov)), rtol=1e-10)
    # A singular block gives no step and says so.
    jac[5] = 0.0
    x_info[5] = 0.0
    _lm_step_kernel(jac, w, r, x_info, x_dev, lam, step, sig, ok)
    assert not ok[5] and np.all(step[5] == 0.0) and np.all(np.isinf(sig[5]))
    assert ok[np.arange(m) != 5].all()


def test_arrow_step_summed_over_many_chunks_equals_dense_solve(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import cevkf.estimators.batch.arrow as batch_mod

    rng = np.random.default_rng(22)
    n_inst, n = 37, 4
    p = rng.uniform(1e5, 2e5, (n_inst, n))
    b = rng.normal(size=(n_inst, n, 3)) * 1e4
    w = rng.uniform(0.5, 2.0, (n_inst, n)) * 1e-6
    w[[2, 20], [1, 3]] = 0.0
    r = rng.normal(size=(n_inst, n)) * 1e3
    x = rng.normal(size=(n_inst, 3))
    g = np.concatenate([1 + 0.01 * rng.normal(size=n), 100 * rng.normal(size=n)])
    xi = rng.uniform(0.1, 2.0, (n_inst, 3))
    gi = np.concatenate([np.full(n, 1e4), np.full(n, 1e-6)])
    xm = rng.normal(size=(n_inst, 3))
    gm = g + 0.01
    free = np.ones(2 * n, dtype=bool)
    one = arrow_step(p, b, w, r, x, g, xi, xm, gi, gm, free)
    monkeypatch.setattr(batch_mod, "_CHUNK", 5)  # 7 chunks, summed in a fixed order
    assert batch_mod._n_chunks(n_inst) == 7
    many = arrow_step(p, b, w, r, x, g, xi, xm, gi, gm, free)
    d, cov = _dense(p, b, w, r, x, g, xi, xm, gi, gm)
    np.testing.assert_allclose(many.dg, d[: 2 * n], rtol=1e-9, atol=1e-9 * np.abs(d).max())
    np.testing.assert_allclose(many.dx, d[2 * n :].reshape(n_inst, 3), rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(many.cov_g, cov[: 2 * n, : 2 * n], rtol=1e-8, atol=1e-20)
    for t in (0, 20, 36):
        blk = slice(2 * n + 3 * t, 2 * n + 3 * t + 3)
        np.testing.assert_allclose(many.cov_x[t], cov[blk, blk], rtol=1e-8)
        assert np.array_equal(many.cov_x[t], many.cov_x[t].T)
    # The chunking only regroups the same sums.
    np.testing.assert_allclose(many.dg, one.dg, rtol=1e-12, atol=1e-12 * np.abs(one.dg).max())
    np.testing.assert_allclose(many.cov_x, one.cov_x, rtol=1e-12)


# --- per-instant starts: seeds, warm starts and their safety nets -----------------------------


def test_runs_break_at_gaps_and_skipped_instants_and_seeds_bracket_them() -> None:
    from cevkf.estimators.batch.localfit import _run_ids, _seed_positions

    t = np.arange(100) / 11500.0
    t[60:] += 0.01  # a dropout of about 115 frames before instant 60
    idx = np.flatnonzero(np.arange(100) != 30)  # instant 30 is not estimated
    run = _run_ids(t, idx)
    pos_of = {int(k): i for i, k in enumerate(idx)}
    assert run[pos_of[29]] == 0 and run[pos_of[31]] == 1 and run[pos_of[59]] == 1
    assert run[pos_of[61]] == run[pos_of[60]] == 2 and run.max() == 2
    seeds = idx[_seed_positions(run, 16)]
    # Every run's first and last instant, and every 16th within a run.
    expect = {0, 16, 29, 31, 47, 59, 60, 76, 92, 99}
    assert set(seeds.tolist()) == expect


def _fast_flight(gap_s: tuple[float, float] | None, seed: int):  # type: ignore[no-untyped-def]
    """A full-rate (11.5 kHz) record of a quickly moving flight, optionally with a dropout."""
    rng = np.random.default_rng(seed)
    model = default_series("9tap")
    n = model.layout.n_taps
    t = np.arange(1200) / 11500.0
    if gap_s is not None:
        t = t[(t < gap_s[0]) | (t >= gap_s[1])]
    mach = 1.3 - 8.0 * t
    alpha = np.radians(15.0 + 12.0 * np.sin(2 * np.pi * 25.0 * t))
    beta = np.radians(8.0 * np.cos(2 * np.pi * 25.0 * t))
    p_inf = np.full(t.size, 1.0e5)
    s_true = 1.0 + 0.01 * rng.standard_normal(n)
    b_true = 3000.0 * rng.standard_normal(n)
    sigma = model.layout.noise_sigma_pa
    p = tap_pressures(model, mach, alpha, beta, p_inf).p_pa
    y = s_true * p + b_true + sigma * rng.standard_normal(p.shape)
    w = np.broadcast_to(1.0 / sigma**2, y.shape).copy()
    prior = Prior(
        np.column_stack([mach + 0.01 * rng.standard_normal(t.size), 0 * t, 0 * t]),
        np.array([0.05, np.inf, np.inf]),
        np.concatenate([np.ones(n), np.zeros(n)]),
        np.concatenate([np.full(n, 0.01), np.full(n, 3000.0)]),
    )
    return model, PressureData(t, y, w, p_inf), np.column_stack([mach, alpha, beta]), prior


def _assert_same_solution(a, b) -> None:  # type: ignore[no-untyped-def]
    """Two solves reached the same optimum: far below the estimates' own sigmas."""
    assert a.converged and b.converged
    np.testing.assert_array_equal(a.valid, b.valid)
    np.testing.assert_array_equal(np.isnan(a.residual_pa), np.isnan(b.residual_pa))
    v = a.valid
    assert np.max(np.abs(a.x[v] - b.x[v]) / b.x_sigma[v]) < 1e-6
    assert np.max(np.abs(a.g - b.g) / b.g_sigma) < 1e-6


class _Spy:
    """Records the size and iteration cap of every per-instant Levenberg-Marquardt call."""

    def __init__(self, fn) -> None:  # type: ignore[no-untyped-def]
        self.fn = fn
        self.calls: list[tuple[int, int, int]] = []

    def __call__(self, prob, idx, x0, iters):  # type: ignore[no-untyped-def]
        out = self.fn(prob, idx, x0, iters)
        self.calls.append((int(idx.size), int(iters), int(out[3].sum())))
        return out


def test_warm_starts_across_a_gap_and_corrupted_frames_match_cold_fits(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import cevkf.estimators.batch.localfit as batch_mod
    from cevkf.estimators.batch.localfit import _run_ids

    model, data, truth, prior = _fast_flight((0.03, 0.05), 31)
    run = _run_ids(data.t_s, np.arange(data.n_instants))
    after_gap = int(np.flatnonzero(np.diff(run))[0]) + 1
    # Over the 20 ms dropout the angles move by half a period: nothing may carry over.
    assert np.degrees(np.abs(truth[after_gap, 1] - truth[after_gap - 1, 1])) > 10.0
    y = data.y_pa.copy()
    corrupt = [after_gap, after_gap + 32, 64, 100]  # two run starts / seeds among them
    y[corrupt[0], [1, 2, 5]] = 0.0  # zeroed words
    y[corrupt[1], [3, 7]] *= 1.6
    y[corrupt[2], [0, 4, 8]] += 5.0e4
    y[corrupt[3]] = y[corrupt[3], ::-1]  # a frame read out of order
    bad = PressureData(data.t_s, y, data.weight, data.p_inf_pa)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EstimationWarning)
        spy = _Spy(batch_mod._local_lm)
        monkeypatch.setattr(batch_mod, "_local_lm", spy)
        warm = solve_batch(model, bad, method="minvar", prior=prior)
        # Most instants were warm-started: seeds, then a few iterations for the rest.
        n_seeds, cap_seeds, _ = spy.calls[0]
        n_warm = [c[0] for c in spy.calls if c[1] == batch_mod.WARM_ITER]
        assert n_seeds < data.n_instants / 20 and cap_seeds == BatchOptions().local_iter
        assert n_warm == [data.n_instants - n_seeds]
        # Reference: every instant fitted from the cold start (the method before warm starts).
        monkeypatch.setattr(batch_mod, "SEED_STRIDE", 1)
        cold = solve_batch(model, bad, method="minvar", prior=prior)
    _assert_same_solution(warm, cold)
    assert warm.n_outliers == cold.n_outliers >= 9
    clean = np.setdiff1d(np.flatnonzero(warm.valid), corrupt)
    z = np.abs(warm.x[clean] - truth[clean]) / warm.x_sigma[clean]
    assert np.all(np.mean(z < 3.0, axis=0) > 0.98)
    # Every corrupted sample was rejected (its instant may have gone with it).
    assert np.isnan(warm.residual_pa[corrupt[0], [1, 2, 5]]).all()
    assert np.isnan(warm.residual_pa[corrupt[2], [0, 4, 8]]).all()


def test_wrong_warm_starts_are_caught_by_the_cold_refit(monkeypatch: pytest.MonkeyPatch) -> None:
    import cevkf.estimators.batch.localfit as batch_mod

    model, data, _, prior = _fast_flight(None, 32)
    opt = BatchOptions(outlier_sigma=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EstimationWarning)
        monkeypatch.setattr(batch_mod, "SEED_STRIDE", 1)
        cold = solve_batch(model, data, method="minvar", prior=prior, options=opt)
        monkeypatch.setattr(batch_mod, "SEED_STRIDE", 32)
        real = batch_mod._bracketed_starts

        def mirrored(*args):  # type: ignore[no-untyped-def]
            # Angles of the wrong sign and Mach 50 % high: the other side of the taps.
            s = real(*args).copy()
            s[:, 1:] *= -1.0
            s[:, 0] *= 1.5
            return s

        monkeypatch.setattr(batch_mod, "_bracketed_starts", mirrored)
        spy = _Spy(batch_mod._local_lm)
        monkeypatch.setattr(batch_mod, "_local_lm", spy)
        wrong = solve_batch(model, data, method="minvar", prior=prior, options=opt)
    # The warm fits that did not converge or ended poor were refitted from the cold start...
    k = next(i for i, c in enumerate(spy.calls) if c[1] == batch_mod.WARM_ITER)
    n_warm, _, n_conv = spy.calls[k]
    n_refit, cap, _ = spy.calls[k + 1]
    assert n_refit >= n_warm - n_conv > 0 and cap == BatchOptions().local_iter
    # ... and the solution is the cold-start one.
    _assert_same_solution(wrong, cold)


def test_simulated_shot_with_dropouts_and_bit_errors_matches_cold_fits(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # The whole batch job on a full-rate shot whose telemetry lost bursts of frames
    # and took bit errors: the warm-started per-instant fits end where fitting every
    # instant from the cold start ends.
    import dataclasses

    import cevkf.estimators.batch.localfit as batch_mod
    from cevkf.layouts import load_layout
    from cevkf.pipeline.offline.batch_job import run_batch
    from cevkf.sim.config import SimConfig
    from cevkf.sim.simulate import simulate_shot

    cfg = SimConfig()
    tel = dataclasses.replace(
        cfg.telemetry,
        duration_s=0.2,
        dropout_rate_per_s=30.0,
        dropout_mean_frames=150.0,
        bit_error_probability=1e-3,
    )
    shot = simulate_shot(load_layout("9tap"), dataclasses.replace(cfg, telemetry=tel), 4).shot
    warm = run_batch(shot)
    t = warm.data.t_s
    assert np.sum(np.diff(t) > 10 * np.median(np.diff(t))) >= 2  # dropouts
    assert warm.solution.n_outliers >= 10  # bit errors
    monkeypatch.setattr(batch_mod, "SEED_STRIDE", 1)
    cold = run_batch(shot)
    _assert_same_solution(warm.solution, cold.solution)


class _NaNSlopes:
    """The estimator's model with a NaN slope of one tap at some instants (a broken table)."""

    def __init__(self, model) -> None:  # type: ignore[no-untyped-def]
        self._m = model
        self.layout = model.layout
        self.gamma = model.gamma

    def cp(self, mach, alpha, beta):  # type: ignore[no-untyped-def]
        cp, dm, da, db = self._m.cp(mach, alpha, beta)
        da[np.asarray(mach) < 0.8, 3] = np.nan
        return cp, dm, da, db


def test_a_nan_in_the_model_stops_the_solve_instead_of_leaving_nan() -> None:
    model, data, _, prior = _synthetic(60, 12)  # Mach 1.3 -> 0.5: some instants below 0.8
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EstimationWarning)
        with pytest.raises(np.linalg.LinAlgError, match="singular"):
            solve_batch(_NaNSlopes(model), data, method="minvar", prior=prior)


def test_a_non_finite_covariance_is_an_error_not_an_output(monkeypatch: pytest.MonkeyPatch) -> None:
    import dataclasses

    import cevkf.estimators.batch.solve as batch_mod

    model, data, _, prior = _synthetic(30, 13)
    real = batch_mod.arrow_step

    def broken(*args, **kwargs):  # type: ignore[no-untyped-def]
        step = real(*args, **kwargs)
        cov_x = step.cov_x.copy()
        cov_x[5] = np.nan
        return dataclasses.replace(step, cov_x=cov_x)

    monkeypatch.setattr(batch_mod, "arrow_step", broken)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EstimationWarning)
        with pytest.raises(np.linalg.LinAlgError, match=r"non-finite .* at 1 instants"):
            solve_batch(model, data, method="minvar", prior=prior, options=BatchOptions(max_iter=5))


def test_angle_aliases_map_to_the_canonical_range_with_the_same_pressures() -> None:
    from cevkf.estimators.batch.localfit import _canonical_angles

    model = default_series("9tap")
    x = np.array(
        [
            [0.9, 0.3, -0.2],  # in range: left exactly as it is
            [0.9, 0.3 + np.pi, np.pi + 0.2],  # the alias (a + pi, pi - b) of the first
            [1.2, -2.0, 2.5],  # beta beyond 90 deg
            [1.2, 4.0, 0.1],  # alpha beyond 180 deg
        ]
    )
    before = x.copy()
    out = _canonical_angles(x.copy())
    assert np.array_equal(out[0], before[0])
    np.testing.assert_allclose(out[1], before[0], atol=1e-12)
    assert np.all(np.abs(out[:, 1]) <= np.pi) and np.all(np.abs(out[:, 2]) <= np.pi / 2)
    # Same wind direction, so the same pressure at every tap.
    p0 = tap_pressures(model, before[:, 0], before[:, 1], before[:, 2], 1e5).p_pa
    p1 = tap_pressures(model, out[:, 0], out[:, 1], out[:, 2], 1e5).p_pa
    np.testing.assert_allclose(p1, p0, rtol=1e-12)


def test_an_instant_its_taps_leave_undetermined_is_left_out() -> None:
    # Instant 77 keeps the nose and the two taps of one meridian plane, and its flight has
    # no angle across that plane: the pressures there are even in that angle, so its
    # derivative vanishes and the three readings do not determine it (sigma unbounded).
    # The solve leaves the instant out, says so, and reaches the solution of the problem
    # without it.
    model, data, (xt, gt), prior = _synthetic(200, 3)
    n, k = model.layout.n_taps, 77
    x = xt.copy()
    x[k, 1] = 0.0
    p = tap_pressures(model, x[:, 0], x[:, 1], x[:, 2], data.p_inf_pa).p_pa
    rng = np.random.default_rng(5)
    y = gt[:n] * p + gt[n:] + model.layout.noise_sigma_pa * rng.standard_normal(p.shape)
    w = data.weight.copy()
    w[k, :] = 0.0
    w[k, [0, 1, 3]] = data.weight[k, [0, 1, 3]]
    without = w.copy()
    without[k, :] = 0.0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", EstimationWarning)
        sol = solve_batch(model, PressureData(data.t_s, y, w, data.p_inf_pa), method="minvar",
                          prior=prior)  # fmt: skip
        ref = solve_batch(model, PressureData(data.t_s, y, without, data.p_inf_pa),
                          method="minvar", prior=prior)  # fmt: skip
    assert sol.converged and ref.converged
    assert any("1 instants not estimated: their taps leave" in str(c.message) for c in caught)
    assert not sol.valid[k] and np.isnan(sol.x[k]).all()
    np.testing.assert_array_equal(sol.valid, ref.valid)
    ok = ref.valid
    assert np.max(np.abs(sol.x[ok] - ref.x[ok]) / ref.x_sigma[ok]) < 1e-3
    assert np.max(np.abs(sol.g - ref.g) / ref.g_sigma) < 1e-3


@pytest.mark.slow
def test_least_squares_leaves_out_an_instant_bit_errors_leave_undetermined() -> None:
    """3 % of the frames lost in bursts and a bit flipped in 0.05 % of the words (the grid
    of ``tools/variant_matrix.py --faults``, its 2300-Hz seed 2): an instant is left with
    taps that do not determine its flight, and without an a priori its local block is
    singular. ``ls`` leaves it out before the step, says so, and converges (before: "1
    instants have a singular local block", nothing estimated); every instant it keeps
    is within 3 sigma of the truth in the flow angles."""
    from cevkf.layouts import load_layout
    from cevkf.pipeline.evaluation.scoring import score_batch
    from cevkf.pipeline.offline.batch_job import run_batch
    from cevkf.sim.config import SimConfig
    from cevkf.sim.simulate import simulate_shot

    cfg = SimConfig()
    tel = dataclasses.replace(cfg.telemetry, duration_s=0.3, frame_rate_hz=2300.0,
                              dropout_rate_per_s=0.03 * 2300.0 / 50.0, dropout_mean_frames=50.0,
                              bit_error_probability=5e-4)  # fmt: skip
    shot = simulate_shot(load_layout("9tap"), dataclasses.replace(cfg, telemetry=tel), 2,
                         pressure_truth="fads").shot  # fmt: skip
    run = run_batch(shot, method="ls")
    assert run.solution.converged
    assert any("instants not estimated: their taps leave" in n for n in run.notes), run.notes
    assert (~run.solution.valid).sum() >= 1
    sc = score_batch(run, shot).flight
    assert np.all(sc.within_3sigma[1:] >= 0.95), sc.within_3sigma
