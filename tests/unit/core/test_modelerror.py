"""The in-flight pressure-model corrections' Mach interpolation (core.modelerror)."""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.core.modelerror import band_weight, band_weights

KNOTS = np.array([0.8, 1.0, 1.2, 1.45, 2.1])


def _eps(values: np.ndarray, m: float) -> tuple[float, float]:
    ws = [band_weight(KNOTS, b, m) for b in range(KNOTS.shape[0])]
    return float(sum(v * w for v, (w, _) in zip(values, ws, strict=True))), float(
        sum(v * d for v, (_, d) in zip(values, ws, strict=True))
    )


def test_passes_through_the_knot_values_and_is_constant_beyond() -> None:
    vals = np.array([0.03, -0.02, 0.05, 0.01, -0.04])
    for b, m in enumerate(KNOTS):
        assert _eps(vals, float(m))[0] == pytest.approx(vals[b], abs=1e-15)
    assert _eps(vals, 0.3) == (pytest.approx(vals[0]), 0.0)
    assert _eps(vals, 3.0) == (pytest.approx(vals[-1]), 0.0)
    # A partition of unity: a constant epsilon is reproduced everywhere.
    for m in np.linspace(0.5, 2.5, 41):
        assert _eps(np.ones(5), float(m)) == (pytest.approx(1.0), pytest.approx(0.0, abs=1e-12))


def test_continuously_differentiable_and_slope_by_differences() -> None:
    """No kink anywhere, the knots included (a kink stalls Gauss-Newton; issue 19)."""
    rng = np.random.default_rng(0)
    vals = rng.normal(0.0, 0.05, 5)
    for m in [*KNOTS.tolist(), *rng.uniform(0.6, 2.3, 30).tolist()]:
        h = 1e-7
        left = (_eps(vals, m)[0] - _eps(vals, m - h)[0]) / h
        right = (_eps(vals, m + h)[0] - _eps(vals, m)[0]) / h
        slope = _eps(vals, m)[1]
        assert left == pytest.approx(right, abs=2e-5), m
        assert slope == pytest.approx(0.5 * (left + right), abs=2e-5), m


def test_catmull_rom_against_scipy() -> None:
    """A cubic Hermite interpolant with central-difference tangents (zero at the ends)."""
    from scipy.interpolate import CubicHermiteSpline

    vals = np.array([0.03, -0.02, 0.05, 0.01, -0.04])
    tangents = np.zeros(5)
    tangents[1:-1] = (vals[2:] - vals[:-2]) / (KNOTS[2:] - KNOTS[:-2])
    ref = CubicHermiteSpline(KNOTS, vals, tangents)
    for m in np.linspace(0.81, 2.09, 50):
        value, slope = _eps(vals, float(m))
        assert value == pytest.approx(float(ref(m)), abs=1e-14)
        assert slope == pytest.approx(float(ref(m, 1)), abs=1e-12)
    # A linear epsilon is reproduced between interior knots (equal spacing there).
    knots = np.linspace(0.8, 2.0, 7)
    lin = 0.1 * (knots - 1.3)
    ws = [band_weight(knots, b, 1.45) for b in range(7)]
    assert sum(v * w for v, (w, _) in zip(lin, ws, strict=True)) == pytest.approx(0.1 * 0.15)


def test_vectorised_equals_scalar() -> None:
    m = np.linspace(0.5, 2.5, 97)
    w, dw = band_weights(KNOTS, m)
    for i, mi in enumerate(m):
        for b in range(KNOTS.shape[0]):
            assert (w[i, b], dw[i, b]) == pytest.approx(band_weight(KNOTS, b, float(mi)), abs=1e-14)
