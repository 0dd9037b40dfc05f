"""Layout bounds against an independent finite-difference Fisher information."""

from __future__ import annotations

import numpy as np

from cevkf.estimators.crb import layout_bound
from cevkf.pipeline.evaluation.layout_study import ring_layout
from cevkf.pressure import tap_pressures
from tests.helpers import default_series


def _fd_fisher(model, m: float, a: float, b: float, p: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    h = 1e-6
    cols = []
    for d in np.eye(3) * h:
        hi = tap_pressures(model, m + d[0], a + d[1], b + d[2], p).p_pa
        lo = tap_pressures(model, m - d[0], a - d[1], b - d[2], p).p_pa
        cols.append((hi - lo) / (2 * h))
    jac = np.column_stack(cols)
    w = np.diag(1.0 / model.layout.noise_sigma_pa**2)
    return jac.T @ w @ jac


def test_known_calibration_bound_is_inverse_fisher() -> None:
    model = default_series("9tap")
    m = np.array([1.1, 0.8, 0.6])
    a = np.radians([20.0, -5.0, 12.0])
    b = np.radians([3.0, 8.0, -15.0])
    p = np.array([1.0e5, 0.99e5, 0.98e5])
    bound = layout_bound(
        model, m, a, b, p, instants_per_point=100.0, scale_sigma=0.01, bias_sigma_pa=6895.0
    )
    for k in range(3):
        cov = np.linalg.inv(_fd_fisher(model, m[k], a[k], b[k], p[k]))
        np.testing.assert_allclose(bound.known_calibration[k], np.sqrt(np.diag(cov)), rtol=1e-5)
    assert np.all(bound.joint_calibration >= bound.known_calibration)


def test_joint_bound_tends_to_known_with_a_long_record_or_exact_calibration() -> None:
    model = default_series("5tap")
    rng = np.random.default_rng(0)
    n = 50
    m = rng.uniform(0.6, 1.2, n)
    a = np.radians(rng.uniform(-20, 25, n))
    b = np.radians(rng.uniform(-15, 15, n))
    p = np.full(n, 1e5)
    tight = layout_bound(
        model, m, a, b, p, instants_per_point=10.0, scale_sigma=1e-9, bias_sigma_pa=1e-6
    )
    np.testing.assert_allclose(tight.joint_calibration, tight.known_calibration, rtol=1e-6)
    loose = layout_bound(
        model, m, a, b, p, instants_per_point=10.0, scale_sigma=0.01, bias_sigma_pa=6895.0
    )
    longer = layout_bound(
        model, m, a, b, p, instants_per_point=1e4, scale_sigma=0.01, bias_sigma_pa=6895.0
    )
    assert np.all(longer.joint_calibration <= loose.joint_calibration * (1 + 1e-12))


def test_ring_layout_moves_one_ring() -> None:
    base = default_series("9tap").layout
    moved = ring_layout(base, 22.0, 2, "x")
    np.testing.assert_allclose(np.degrees(moved.cone_rad[5:]), 22.0)
    np.testing.assert_allclose(moved.cone_rad[:5], base.cone_rad[:5])
