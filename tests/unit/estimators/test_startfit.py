"""The filters' start: the compiled multi-start fit against scipy's least squares."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from cevkf.aerodb import bind, default_database
from cevkf.estimators.startfit import fit_starts
from cevkf.layouts import load_layout
from cevkf.pressure import tap_pressures


@pytest.mark.parametrize("seed", range(4))
def test_each_start_reaches_scipy_least_squares(seed: int) -> None:
    rng = np.random.default_rng(seed)
    model = bind(default_database(), load_layout("9tap"))
    n = model.layout.n_taps
    taps = np.arange(n)
    truth = np.array([rng.uniform(0.6, 1.6), rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2)])
    p_inf = 80e3
    sig = np.full(n, 40.0)
    p_true = tap_pressures(model, truth[0], truth[1], truth[2], p_inf).p_pa.reshape(-1)
    y = p_true + rng.normal(size=n) * sig
    starts = np.array([[truth[0] * 0.9, 0.0, 0.0], [truth[0] * 1.1, 0.2, -0.1], [1.0, -0.3, 0.2]])

    def fun(z: np.ndarray) -> np.ndarray:
        return (tap_pressures(model, z[0], z[1], z[2], p_inf).p_pa.reshape(-1) - y) / sig

    phi = model.layout.clock_rad
    z, cost = fit_starts(
        starts, model.splines.knots, model.splines.poly, np.cos(phi), np.sin(phi),
        float(model.gamma), taps, y, sig, p_inf,
    )  # fmt: skip
    for s in range(starts.shape[0]):
        ref = least_squares(fun, starts[s], method="lm", xtol=1e-14, ftol=1e-14, gtol=1e-14)
        assert cost[s] == pytest.approx(float(np.sum(ref.fun**2)), rel=1e-8, abs=1e-10)
        if cost[s] < 2.0 * n:  # a start in the truth's basin: the same minimum
            np.testing.assert_allclose(z[s], ref.x, rtol=0, atol=1e-7)
    best = int(np.argmin(cost))
    assert np.all(np.abs(z[best] - truth) < np.array([0.01, 0.01, 0.01]))
