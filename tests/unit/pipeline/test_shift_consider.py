"""The batch method's stagnation-shift consider covariance against a least-squares refit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from cevkf.aerodb import bind, load_database
from cevkf.layouts import load_layout
from cevkf.pipeline.offline.batch_job import shift_consider
from cevkf.pressure import ShiftedPressureModel, tap_pressures

pytestmark = pytest.mark.unit


@pytest.mark.parametrize("x", [(1.3, 0.12, -0.05), (0.8, -0.2, 0.15), (2.0, 0.03, 0.25)])
def test_shift_moves_the_fitted_flow_angles_as_considered(x: tuple[float, float, float]) -> None:
    """Fit (M, alpha, beta) to the pressures of a shifted model; the fit's move per unit
    kappa, by central difference, gives the rank-one covariance ``shift_consider`` reports."""
    base = bind(load_database("default"), load_layout("9tap"))
    p_inf = 60_000.0

    def fitted(kappa: float) -> np.ndarray:
        target = tap_pressures(ShiftedPressureModel(base, kappa), *x, p_inf).p_pa

        def res(z: np.ndarray) -> np.ndarray:
            out: np.ndarray = tap_pressures(base, z[0], z[1], z[2], p_inf).p_pa - target
            return out

        sol = least_squares(res, np.array(x), xtol=1e-15, ftol=1e-15, gtol=1e-15)
        return np.asarray(sol.x)

    h = 1e-4
    dxdk = (fitted(h) - fitted(-h)) / (2 * h)
    sigma = 0.05
    expected = sigma**2 * np.outer(dxdk, dxdk)
    got = shift_consider(np.array([x]), sigma)[0]
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-12)
    # Mach does not move: the shift is a flow-angle scale only.
    assert abs(dxdk[0]) < 1e-8


def test_instants_not_estimated_get_no_consider() -> None:
    x = np.array([[1.0, np.nan, np.nan], [1.0, 0.1, 0.2]])
    out = shift_consider(x, 0.1)
    assert np.all(out[0] == 0.0)
    np.testing.assert_allclose(out[1, 1:, 1:], 0.01 * np.outer([0.1, 0.2], [0.1, 0.2]))
