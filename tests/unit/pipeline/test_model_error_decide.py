"""What the smoothing job reports about the model parameters, against hand-computed tests."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2 as chi2_dist

from cevkf.pipeline.model_error import (
    OUTCOME_CALIBRATED,
    OUTCOME_NOT_SIGNIFICANT,
    ModelErrorOptions,
    decide,
)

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
    d = decide(NAMES, MACH, est, POST, PRIOR_SIGMA, ModelErrorOptions())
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
    np.testing.assert_allclose(d.cov, [[POST[2, 2]]])
    np.testing.assert_allclose(cal.reported, [0.06, 0.07, 0.0])


def test_a_significant_shift_is_kept() -> None:
    est = np.array([0.06, 0.07, 0.1])  # the shift at 5 sigma
    d = decide(NAMES, MACH, est, POST, PRIOR_SIGMA, ModelErrorOptions())
    assert d.calibration.outcome == OUTCOME_CALIBRATED
    assert d.held.size == 0
    np.testing.assert_allclose(d.calibration.reported, est)


def test_without_consider_the_shift_stays_at_its_estimate() -> None:
    est = np.array([0.06, 0.07, 0.01])
    d = decide(NAMES, MACH, est, POST, PRIOR_SIGMA, ModelErrorOptions(consider=False))
    np.testing.assert_allclose(d.calibration.reported, est)
    np.testing.assert_allclose(d.value, est)  # everything held at its estimate, no spread
    assert np.all(d.cov == 0.0)


def test_nothing_significant_holds_everything_at_the_table() -> None:
    est = np.array([0.001, -0.001, 0.01])
    d = decide(NAMES, MACH, est, POST, PRIOR_SIGMA, ModelErrorOptions())
    assert d.calibration.outcome == OUTCOME_NOT_SIGNIFICANT
    assert list(d.held) == [0, 1, 2]
    np.testing.assert_allclose(d.cov, POST)
