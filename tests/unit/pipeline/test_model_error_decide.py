"""What the smoothing job reports about the model parameters, against hand-computed tests."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2 as chi2_dist

from cevkf.pipeline.models.model_error import (
    OUTCOME_CALIBRATED,
    OUTCOME_ESTIMATED,
    OUTCOME_NOT_SIGNIFICANT,
    ModelErrorOptions,
    decide,
)

# The rule of earlier versions: hold what the test does not find (act_on_test).
ACT = ModelErrorOptions(act_on_test=True)

pytestmark = pytest.mark.unit

NAMES = ("fads_epsilon_0", "fads_epsilon_1", "stagnation_shift")
MACH = np.array([0.8, 1.1, np.nan])
PRIOR_SIGMA = np.array([0.05, 0.05, 0.05])
# A diagonal posterior: every parameter well informed (information 1 - P/P0 >= 0.5).
POST = np.diag([0.004, 0.003, 0.02]) ** 2


def _spread(k: int) -> float:
    """Variance of the estimate when the truth is zero: P - P^2 / P0 (scalar)."""
    p, p0 = POST[k, k], PRIOR_SIGMA[k] ** 2
    return float(p - p * p / p0)


def test_a_significant_epsilon_with_an_insignificant_shift_holds_the_shift_at_zero() -> None:
    est = np.array([0.06, 0.07, 0.01])  # epsilon far out, the shift at half its sigma
    d = decide(NAMES, MACH, est, POST, PRIOR_SIGMA, ACT)
    cal = d.calibration
    assert cal.outcome == OUTCOME_CALIBRATED
    # The joint test, by hand (a diagonal case: the chi-square is a sum).
    expected = sum(est[k] ** 2 / _spread(k) for k in range(3))
    assert cal.chi2 == pytest.approx(expected, rel=1e-9)
    assert cal.dof == 3
    # The shift alone: z^2 = 0.25 / (1 - 0.16) < chi2_1(0.99) = 6.63, so it is held.
    assert est[2] ** 2 / _spread(2) < chi2_dist.ppf(0.99, 1)
    assert list(d.held) == [2]
    np.testing.assert_array_equal(d.value, [0.0])
    # Held at zero, the error of the held value is kappa - 0: posterior plus estimate squared.
    np.testing.assert_allclose(d.cov, [[POST[2, 2] + est[2] ** 2]])
    np.testing.assert_allclose(cal.reported, [0.06, 0.07, 0.0])


@pytest.mark.parametrize("est", [[0.06, 0.07, 0.01], [0.001, -0.001, 0.01], [0.06, 0.07, 0.1]])
def test_by_default_the_parameters_are_averaged_over_the_models(est: list) -> None:
    """Held at the models' average (every one of them), the test reported as it is."""
    est_a = np.array(est)
    d = decide(NAMES, MACH, est_a, POST, PRIOR_SIGMA, ModelErrorOptions())
    cal = d.calibration
    assert list(d.held) == [0, 1, 2]
    np.testing.assert_allclose(cal.reported, d.value)
    expected = sum(est_a[k] ** 2 / _spread(k) for k in range(3))
    assert cal.chi2 == pytest.approx(expected, rel=1e-9)
    significant = cal.p_value < 0.01
    assert cal.outcome == (OUTCOME_CALIBRATED if significant else OUTCOME_ESTIMATED)
    assert cal.groups == ("epsilon", "stagnation_shift") and len(cal.inclusion) == 2
    z_shift = est_a[2] / np.sqrt(POST[2, 2])
    if z_shift >= 5:  # a shift at 5 sigma: the full model has all the weight
        assert cal.inclusion[1] > 0.999
        np.testing.assert_allclose(d.value, est_a, rtol=1e-3)
        np.testing.assert_allclose(d.cov, POST, rtol=1e-2, atol=1e-12)
    if z_shift <= 0.5:  # within noise: the shift shrinks towards the table
        assert cal.inclusion[1] < 0.5 and abs(d.value[2]) < abs(est_a[2])
    if abs(est_a[0]) / np.sqrt(POST[0, 0]) > 10:
        assert cal.inclusion[0] > 0.999
    else:
        assert cal.inclusion[0] < 0.5
    # Held at the average, the error is theta - value with theta ~ N(est, POST) given the
    # data: its second moment POST + (est - value)(est - value)^T, never below the full
    # model's posterior (the models without a group take it as exactly zero, which the
    # a priori does not say).
    off = est_a - d.value
    np.testing.assert_allclose(d.cov, POST + np.outer(off, off), rtol=1e-12, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(d.cov - POST) > -1e-15)
    np.testing.assert_allclose(cal.sigma, np.sqrt(np.diag(POST) + off**2), rtol=1e-12)


def test_a_significant_shift_is_kept() -> None:
    est = np.array([0.06, 0.07, 0.1])  # the shift at 5 sigma
    d = decide(NAMES, MACH, est, POST, PRIOR_SIGMA, ACT)
    assert d.calibration.outcome == OUTCOME_CALIBRATED
    assert d.held.size == 0
    np.testing.assert_allclose(d.calibration.reported, est)


def test_without_consider_the_shift_stays_at_its_estimate() -> None:
    est = np.array([0.06, 0.07, 0.01])
    d = decide(
        NAMES, MACH, est, POST, PRIOR_SIGMA, ModelErrorOptions(consider=False, act_on_test=True)
    )
    np.testing.assert_allclose(d.calibration.reported, est)
    np.testing.assert_allclose(d.value, est)  # everything held at its estimate, no spread
    assert np.all(d.cov == 0.0)


def test_nothing_significant_holds_everything_at_the_table() -> None:
    est = np.array([0.001, -0.001, 0.01])
    d = decide(NAMES, MACH, est, POST, PRIOR_SIGMA, ACT)
    assert d.calibration.outcome == OUTCOME_NOT_SIGNIFICANT
    assert list(d.held) == [0, 1, 2]
    np.testing.assert_allclose(d.cov, POST + np.outer(est, est))


def test_a_noise_factor_scales_the_spread_from_noise_but_not_the_static_errors() -> None:
    est = np.array([0.012, -0.009, 0.03])
    extra = np.diag([0.002, 0.001, 0.0]) ** 2
    f = 4.0
    cal = decide(NAMES, MACH, est, POST, PRIOR_SIGMA, ModelErrorOptions(), extra, f).calibration
    expected = sum(est[k] ** 2 / (f * _spread(k) + extra[k, k]) for k in range(3))
    assert cal.chi2 == pytest.approx(expected, rel=1e-9)
    assert cal.noise_factor == f
    assert "correction chi2" in cal.headline() and "noise spread x4.00" in cal.headline()
    # The same estimate is significant with white noise and not with the factor.
    white = decide(NAMES, MACH, est, POST, PRIOR_SIGMA, ModelErrorOptions(), extra).calibration
    assert white.outcome == OUTCOME_CALIBRATED and cal.outcome == OUTCOME_ESTIMATED


def test_quantisation_factor_weights_the_taps_by_their_samples_and_never_goes_below_one() -> None:
    from cevkf.pipeline.models.model_error import quantisation_factor

    rng = np.random.default_rng(7)
    step = 300.0
    n = 4000
    t = np.arange(n) / 10000.0
    # Tap 0 pitches slowly over a few steps (a coloured error), tap 1 sweeps fast (whiter).
    p0 = 2e5 + 900.0 * np.sin(2 * np.pi * 7.0 * t)
    p1 = 1e5 + 4e6 * t + 5000.0 * np.sin(2 * np.pi * 300.0 * t)
    vals = np.concatenate([np.round(p0 / step) * step, np.round(p1 / step) * step])
    pred = np.concatenate([p0, p1]) + rng.normal(0.0, 2.0, 2 * n)
    tap = np.repeat([0, 1], n)
    ts = np.concatenate([t, t])
    ok = np.ones(2 * n, dtype=bool)
    sig = np.full(2, step / np.sqrt(12.0))
    f = quantisation_factor(np.full(2, step), sig, ts, tap, vals, pred, ok)
    f0 = quantisation_factor(np.array([step, np.nan]), sig, ts, tap, vals, pred, ok)
    assert f0 > 2.0  # the slow tap alone: its error repeats for many samples
    assert f == pytest.approx((f0 + 1.0) / 2.0, rel=0.05)  # the fast one counts as white
    assert quantisation_factor(np.full(2, np.nan), sig, ts, tap, vals, pred, ok) == 1.0


def _linear_gaussian(seed: int, theta: np.ndarray, noise: float = 1.0):  # type: ignore[no-untyped-def]
    """y = H theta + e, e ~ N(0, R), theta ~ N(0, P0): the data and the dense posterior."""
    rng = np.random.default_rng(seed)
    n, m = 40, theta.shape[0]
    h = rng.normal(size=(n, m))
    r = noise**2 * np.eye(n)
    p0 = np.diag(PRIOR_SIGMA[:m] ** 2) * 400.0
    y = h @ theta + rng.normal(scale=noise, size=n)
    info = h.T @ np.linalg.solve(r, h)
    post = np.linalg.inv(np.linalg.inv(p0) + info)
    est = post @ h.T @ np.linalg.solve(r, y)
    return h, r, p0, y, est, post


def _log_evidence(y: np.ndarray, h: np.ndarray, r: np.ndarray, p0: np.ndarray, sel: list) -> float:
    from scipy.stats import multivariate_normal

    c = r + h[:, sel] @ p0[np.ix_(sel, sel)] @ h[:, sel].T if sel else r
    return float(multivariate_normal(np.zeros(y.shape[0]), c).logpdf(y))


@pytest.mark.parametrize(
    ("seed", "theta"),
    [(1, [0.0, 0.0, 0.0]), (2, [0.3, -0.2, 0.0]), (3, [0.0, 0.0, 0.4]), (4, [0.05, 0.1, 0.2])],
)
def test_model_weights_are_the_evidence_of_the_data_under_each_model(seed: int, theta) -> None:  # type: ignore[no-untyped-def]
    """Against the dense marginal likelihood of y under each model (theta_hat is sufficient)."""
    from cevkf.pipeline.models.model_average import _models, averaged_parameters, model_weights

    h, r, p0, y, est, post = _linear_gaussian(seed, np.array(theta))
    groups = [np.array([0, 1]), np.array([2])]
    w = model_weights(est, post, p0, np.zeros((3, 3)), 1.0, groups)
    logs = []
    for inc in _models(2):
        sel = [int(i) for g, on in zip(groups, inc, strict=True) if on for i in g]
        logs.append(_log_evidence(y, h, r, p0, sel))
    dense = np.exp(np.array(logs) - max(logs))
    np.testing.assert_allclose(w, dense / dense.sum(), rtol=1e-8, atol=1e-12)
    # Each model's posterior is the dense regression on its own columns.
    mean, cov = averaged_parameters(est, post, groups, w)
    means, covs = [], []
    for inc in _models(2):
        sel = [int(i) for g, on in zip(groups, inc, strict=True) if on for i in g]
        mu, sig = np.zeros(3), np.zeros((3, 3))
        if sel:
            hs = h[:, sel]
            ps = np.linalg.inv(np.linalg.inv(p0[np.ix_(sel, sel)]) + hs.T @ np.linalg.solve(r, hs))
            mu[sel] = ps @ hs.T @ np.linalg.solve(r, y)
            sig[np.ix_(sel, sel)] = ps
        means.append(mu)
        covs.append(sig)
    m_dense = sum(wi * mu for wi, mu in zip(w, means, strict=True))
    c_dense = sum(
        wi * (s + np.outer(mu - m_dense, mu - m_dense))
        for wi, mu, s in zip(w, means, covs, strict=True)
    )
    np.testing.assert_allclose(mean, m_dense, atol=1e-10)
    np.testing.assert_allclose(cov, c_dense, atol=1e-12)


def test_the_full_model_alone_leaves_the_posterior_as_it_is() -> None:
    from cevkf.pipeline.models.model_error import averaged_parameters

    groups = [np.array([0, 1]), np.array([2])]
    mean, cov = averaged_parameters(
        np.array([0.1, 0.2, 0.3]), POST, groups, np.array([0.0, 0.0, 0.0, 1.0])
    )
    np.testing.assert_allclose(mean, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(cov, POST)


def test_widening_scales_the_noise_part_and_never_shrinks_a_covariance() -> None:
    from cevkf.pipeline.models.model_error import widened

    rng = np.random.default_rng(5)
    a = rng.normal(size=(4, 4))
    p0 = a @ a.T + 4 * np.eye(4)
    h = rng.normal(size=(30, 4))
    post = np.linalg.inv(np.linalg.inv(p0) + h.T @ h)  # a true posterior: P <= P0
    info = h.T @ h
    # The noise's part of a posterior is P I P (closed form); f scales it.
    np.testing.assert_allclose(widened(post, p0, 3.0), post + 2.0 * post @ info @ post, atol=1e-12)
    # Beyond the a priori (a held parameter's uncertainty considered in it) no part is removed.
    big = post + 10.0 * np.outer(a[0], a[0])
    out = widened(big, p0, 3.0)
    assert np.all(np.isfinite(out))
    assert np.linalg.eigvalsh(out - big).min() >= -1e-12


def test_the_averaged_values_move_with_the_estimate_as_a_finite_difference_says() -> None:
    from cevkf.pipeline.models.model_error import averaged_parameters, averaged_response

    groups = [np.array([0, 1]), np.array([2])]
    w = np.array([0.1, 0.2, 0.3, 0.4])
    est = np.array([0.01, -0.02, 0.03])
    m = averaged_response(POST, groups, w)
    h = 1e-6
    fd = np.column_stack([
        (averaged_parameters(est + h * e, POST, groups, w)[0]
         - averaged_parameters(est - h * e, POST, groups, w)[0]) / (2 * h)
        for e in np.eye(3)
    ])  # fmt: skip
    np.testing.assert_allclose(m, fd, atol=1e-8)
    # The full model alone: the values are the estimate itself, and move with it.
    np.testing.assert_allclose(averaged_response(POST, groups, np.array([0, 0, 0, 1.0])),
                               np.eye(3))  # fmt: skip


def test_the_nose_level_is_considered_as_a_dense_solve_with_it_fixed_says() -> None:
    """Held through the decision, the flight is the estimate made with the level fixed at
    zero, its covariance that estimate's own plus, through its sensitivity, the level's
    error held at zero: the level's posterior variance plus its estimate squared. All
    from dense generalised least-squares solves, independent of the posterior algebra
    (a linear-Gaussian problem: flight x (2), a shape s, the level l)."""
    from cevkf.estimators.consider import Hold, condition

    rng = np.random.default_rng(5)
    n_obs = 40
    h = rng.normal(size=(n_obs, 4))  # columns: x0, x1, shape, level
    r = 0.3**2
    prior_var = np.array([4.0, 4.0, 1.0, 0.02**2])
    truth = np.array([0.5, -1.0, 2.0, 0.01])  # the shape far out: its model has the weight
    y = h @ truth + rng.normal(scale=np.sqrt(r), size=n_obs)
    # The joint posterior of everything (zero-mean priors).
    info = h.T @ h / r + np.diag(1.0 / prior_var)
    post = np.linalg.inv(info)
    mean = post @ (h.T @ y / r)
    names = ("model_shape_1_0", "nose_level_0")
    sig = np.sqrt(prior_var[2:])
    d = decide(names, np.array([1.0, 1.0]), mean[2:], post[2:, 2:], sig, ModelErrorOptions())
    assert d.calibration.inclusion[0] > 1.0 - 1e-9  # the shape's model has all the weight
    hold = Hold(2 + d.held, d.value, d.cov)
    xc, pc = condition(mean[None], post[None], hold)

    # Independent: the level fixed at zero (its column dropped), then its sensitivity.
    def fixed(yy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = h[:, :3]
        inf3 = a.T @ a / r + np.diag(1.0 / prior_var[:3])
        cov3 = np.linalg.inv(inf3)
        return cov3 @ (a.T @ yy / r), cov3

    x_fixed, cov_fixed = fixed(y)
    sens = (fixed(y + h[:, 3] * 1e-3)[0] - x_fixed) / 1e-3
    # The level's error held at zero, from the joint solve: variance plus mean squared.
    level_err = post[3, 3] + mean[3] ** 2
    # Not the level's a priori, so the check below tells the two treatments apart.
    assert abs(level_err / prior_var[3] - 1.0) > 0.02
    expect_cov = cov_fixed + np.outer(sens, sens) * level_err
    np.testing.assert_allclose(xc[0, :2], x_fixed[:2], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(pc[0, :2, :2], expect_cov[:2, :2], rtol=1e-6)
    assert d.calibration.reported[1] == 0.0
    assert d.calibration.sigma[1] == pytest.approx(np.sqrt(level_err))


def test_flight_effect_is_the_rms_and_largest_change_in_degrees() -> None:
    from cevkf.pipeline.models.model_error import flight_effect

    table = np.zeros((4, 3))
    reported = np.array([[0.01, np.radians(0.1), 0.0], [-0.01, np.radians(-0.3), 0.0],
                         [0.0, 0.0, np.radians(0.2)], [np.nan, 0.0, 0.0]])  # fmt: skip
    fe = flight_effect(reported, table)
    # The NaN instant is left out: three instants.
    assert fe["mach_rms"] == pytest.approx(np.sqrt(2e-4 / 3))
    assert fe["alpha_rms_deg"] == pytest.approx(np.sqrt(0.1 / 3))
    assert fe["alpha_max_deg"] == pytest.approx(0.3)
    assert fe["beta_max_deg"] == pytest.approx(0.2)


def _conflict_draws(scale: float, n_draws: int, seed: int) -> float:
    """Share of draws whose decision warns of a prior-data conflict, for truths drawn at
    ``scale`` times the a priori in a dense linear-Gaussian problem of 17 parameters (the
    default count: epsilon, the shift, the level and the shapes), some weakly informed."""
    rng = np.random.default_rng(seed)
    names = (*(f"fads_epsilon_{i}" for i in range(4)), "stagnation_shift",
             *(f"nose_level_{b}" for b in range(3)),
             *(f"model_shape_{k}_{b}" for k in (1, 2, 3) for b in range(3)))  # fmt: skip
    m = len(names)
    mach = np.array([1.0, 1.3, 1.6, 1.9, np.nan, *([1.0, 1.6, 2.2] * 4)])
    sig0 = np.array([0.05] * 5 + [0.02] * 12)
    h = rng.normal(size=(60, m)) * np.geomspace(200.0, 5.0, m)  # strong to weak directions
    info = h.T @ h + np.diag(1.0 / sig0**2)
    post = np.linalg.inv(info)
    fired = 0
    for _ in range(n_draws):
        truth = scale * sig0 * rng.normal(size=m)
        y = h @ truth + rng.normal(size=60)
        mean = post @ (h.T @ y)
        d = decide(names, mach, mean, post, sig0, ModelErrorOptions())
        fired += bool(d.calibration.prior_conflict_notes())
    return fired / n_draws


def test_a_prior_data_conflict_is_rare_under_the_a_priori_and_told_far_beyond_it() -> None:
    """Drawn from the a priori, estimates lie within 5 sigmas of the spread it allows (a
    warning on none of 400 draws; its chance is below 1e-5 a draw); drawn at 10 times it,
    the warning comes on nearly every draw. An independent property of the statistic, not
    a value the code produced."""
    assert _conflict_draws(1.0, 400, 3) == 0.0
    assert _conflict_draws(10.0, 100, 4) > 0.9


def test_the_prior_data_conflict_names_the_farthest_estimate() -> None:
    est = np.array([0.01, -0.40, 0.02])  # epsilon_1 eight a priori sigmas out
    d = decide(NAMES, MACH, est, POST, PRIOR_SIGMA, ModelErrorOptions())
    name, z, count = d.calibration.prior_conflict()
    assert name == "fads_epsilon_1" and count == 1
    # The estimate's own sigma: its posterior's (no quantisation excess, no static error).
    assert z == pytest.approx(0.40 / np.sqrt(0.05**2 + POST[1, 1]))
    assert any("fads_epsilon_1" in n for n in d.calibration.notes())
    # Within 5 of them: no warning.
    d2 = decide(NAMES, MACH, est * 0.5, POST, PRIOR_SIGMA, ModelErrorOptions())
    assert d2.calibration.prior_conflict() is None and not d2.calibration.prior_conflict_notes()


def test_a_nose_level_far_beyond_its_a_priori_is_told() -> None:
    """The level is held at zero, so the sigma reported for it includes its own estimate;
    the conflict is judged on the estimate's own sigma, so a level ten a priori sigmas out
    is told (the reported sigma would hide it: 0.2 / sqrt(0.02^2 + 0.2^2) < 1)."""
    names = ("model_shape_1_0", "nose_level_0")
    post = np.diag([0.005, 0.006]) ** 2
    d = decide(names, np.array([1.0, 1.0]), np.array([0.001, 0.2]), post,
               np.array([0.02, 0.02]), ModelErrorOptions())  # fmt: skip
    assert d.calibration.reported[1] == 0.0 and d.calibration.sigma[1] > 0.2
    name, z, _count = d.calibration.prior_conflict()
    assert name == "nose_level_0"
    assert z == pytest.approx(0.2 / np.sqrt(0.02**2 + 0.006**2))
