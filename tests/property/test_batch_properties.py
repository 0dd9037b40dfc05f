"""Properties the batch solution must have whatever the data."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cevkf.estimators.batch import BatchOptions, PressureData, Prior, solve_batch
from cevkf.pressure import tap_pressures
from tests.helpers import default_series

MODEL = default_series("9tap")


def _problem(
    seed: int, noise_pa: float, cal_sigma: float
) -> tuple[PressureData, Prior, np.ndarray]:
    rng = np.random.default_rng(seed)
    n_inst, n = 30, 9
    mach = rng.uniform(0.6, 1.3, n_inst)
    alpha = np.radians(rng.uniform(-25, 25, n_inst))
    beta = np.radians(rng.uniform(-20, 20, n_inst))
    p = tap_pressures(MODEL, mach, alpha, beta, 1e5).p_pa
    y = p + noise_pa * rng.standard_normal(p.shape)
    data = PressureData(
        np.arange(n_inst, dtype=float), y, np.full(p.shape, 1.0 / noise_pa**2), np.full(n_inst, 1e5)
    )
    prior = Prior(
        np.column_stack([mach, 0 * mach, 0 * mach]),
        np.array([np.inf] * 3),
        np.concatenate([np.ones(n), np.zeros(n)]),
        np.full(2 * n, cal_sigma),
    )
    return data, prior, np.column_stack([mach, alpha, beta])


OPT = BatchOptions(estimate_global=False, outlier_sigma=0.0, tol=1e-9)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 10_000), st.floats(min_value=0.3, max_value=3.0))
def test_weights_scale_sigmas_not_estimates(seed: int, k: float) -> None:
    # Multiplying every measurement's sigma by k leaves the least-squares
    # estimate unchanged and multiplies every standard deviation by k (with an
    # exactly known calibration, so that only the data's uncertainty counts).
    data, prior, _ = _problem(seed, 500.0, 1e-12)
    a = solve_batch(MODEL, data, method="ls", prior=prior, options=OPT)
    scaled = PressureData(data.t_s, data.y_pa, data.weight / k**2, data.p_inf_pa)
    b = solve_batch(MODEL, scaled, method="ls", prior=prior, options=OPT)
    np.testing.assert_allclose(b.x, a.x, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(b.x_sigma, k * a.x_sigma, rtol=1e-6)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 10_000))
def test_noise_free_data_recover_the_flight(seed: int) -> None:
    data, prior, truth = _problem(seed, 1e-3, 1e-12)
    sol = solve_batch(MODEL, data, method="ls", prior=prior, options=OPT)
    assert sol.converged
    assert np.nanmax(np.abs(sol.residual_pa)) < 0.02
    np.testing.assert_allclose(sol.x, truth, atol=1e-6)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 40), st.booleans())
def test_solution_does_not_depend_on_the_per_instant_starts(
    seed: int, stride: int, arbitrary: bool
) -> None:
    # Whatever the seed stride, and even when the warm starts are arbitrary points of
    # the envelope, the safety nets (cold refit of unconverged or poor fits, then the
    # neighbour's fit) bring every instant to the optimum that fitting each instant
    # from the cold start reaches.
    from unittest import mock

    import cevkf.estimators.batch.localfit as batch_mod

    data, prior, _ = _problem(seed, 500.0, 1e-12)
    rng = np.random.default_rng(seed + 1)

    def anywhere(*args: np.ndarray) -> np.ndarray:
        m = args[4].shape[0]
        return np.column_stack([rng.uniform(0.3, 3.0, m), np.radians(rng.uniform(-60, 60, (m, 2)))])

    with mock.patch.object(batch_mod, "SEED_STRIDE", 1):
        cold = solve_batch(MODEL, data, method="ls", prior=prior, options=OPT)
    with (
        mock.patch.object(batch_mod, "SEED_STRIDE", stride),
        mock.patch.object(
            batch_mod, "_bracketed_starts", anywhere if arbitrary else batch_mod._bracketed_starts
        ),
    ):
        warm = solve_batch(MODEL, data, method="ls", prior=prior, options=OPT)
    assert cold.converged and warm.converged
    np.testing.assert_array_equal(warm.valid, cold.valid)
    assert np.max(np.abs(warm.x - cold.x) / cold.x_sigma) < 1e-6
