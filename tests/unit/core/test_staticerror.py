"""Static error of a transducer against its in-flight calibration: Monte Carlo checks."""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.core.staticerror import (
    curvature_basis,
    curvature_sigma,
    local_line_covariance,
    shape_basis,
    shape_components,
    static_error_kernel,
)

FS = 1378951.0
BOUND = 1e-3 * FS


def _draws(p: np.ndarray, n: int, seed: int) -> np.ndarray:
    """Curves drawn from the documented Gaussian process, by an eigen-decomposition."""
    k = static_error_kernel(p, BOUND, FS)
    w, v = np.linalg.eigh(k)
    root = v * np.sqrt(np.clip(w, 0.0, None))
    rng = np.random.default_rng(seed)
    out: np.ndarray = rng.standard_normal((n, p.shape[0])) @ root.T
    return out


@pytest.mark.parametrize("lo, hi", [(110e3, 285e3), (20e3, 60e3), (0.0, FS)])
def test_line_covariance_matches_least_squares_lines_of_drawn_curves(lo: float, hi: float) -> None:
    p = np.linspace(lo, hi, 41)
    e = _draws(p, 20000, 1)
    # np.polyfit: slope (per Pa) and intercept at p = 0 of each curve.
    coef = np.polyfit(p, e.T, 1)
    mc = np.cov(coef)
    cov = local_line_covariance(p, BOUND, FS)
    sd_mc, sd = np.sqrt(np.diag(mc)), np.sqrt(np.diag(cov))
    assert np.allclose(sd, sd_mc, rtol=0.03)
    corr_mc = mc[0, 1] / (sd_mc[0] * sd_mc[1])
    assert cov[0, 1] / (sd[0] * sd[1]) == pytest.approx(corr_mc, abs=0.02)


def test_curvature_sigma_matches_quadratic_fits_of_drawn_curves() -> None:
    p = np.linspace(110e3, 285e3, 41)
    e = _draws(p, 20000, 2)
    sig, mid, half = curvature_sigma(p, BOUND, FS)
    assert mid == pytest.approx(197.5e3) and half == pytest.approx(87.5e3)
    u = (p - mid) / half
    # u^2 - 1/3 = (2/3) P2(u): the quadratic coefficient of polyfit times 1.
    c2 = np.polyfit(u, e.T, 2)[0]
    assert sig == pytest.approx(float(np.std(c2)), rel=0.03)
    assert np.allclose(curvature_basis(p, mid, half), u * u - 1.0 / 3.0)


def test_no_bound_or_no_range_gives_nothing() -> None:
    p = np.linspace(1e5, 2e5, 9)
    assert not np.any(local_line_covariance(p, 0.0, FS))
    assert not np.any(local_line_covariance(np.full(9, 1e5), BOUND, FS))
    assert curvature_sigma(p, 0.0, FS)[0] == 0.0


def test_line_covariance_scales_with_the_bound_squared() -> None:
    p = np.linspace(1e5, 3e5, 17)
    one = local_line_covariance(p, BOUND, FS)
    assert np.allclose(local_line_covariance(p, 2 * BOUND, FS), 4 * one)


@pytest.mark.parametrize("lo, hi", [(110e3, 285e3), (20e3, 300e3)])
def test_shape_components_carry_the_covariance_of_legendre_fits_of_drawn_curves(
    lo: float, hi: float
) -> None:
    p = np.linspace(lo, hi, 41)
    e = _draws(p, 20000, 5)
    mid, half, comps = shape_components(p, BOUND, FS, max_degree=5, share=1.0, max_terms=4)
    assert comps.shape == (4, 4)
    u = (p - mid) / half
    # numpy's own Legendre fit of every drawn curve, degrees 0..5; the shape is 2..5.
    coef = np.polynomial.legendre.legfit(u, e.T, 5)[2:]
    mc = np.cov(coef)
    cov = comps.T @ comps
    sd_mc, sd = np.sqrt(np.diag(mc)), np.sqrt(np.diag(cov))
    assert np.allclose(sd, sd_mc, rtol=0.03)
    # Independent components: orthogonal coefficient vectors, largest first.
    gram = comps @ comps.T
    assert np.allclose(gram - np.diag(np.diag(gram)), 0.0, atol=1e-9 * gram.max())
    assert np.all(np.diff(np.diag(gram)) <= 0.0)


def test_shape_components_keep_the_share_asked_and_the_first_is_nearly_the_quadratic() -> None:
    p = np.linspace(110e3, 285e3, 65)
    mid, half, comps = shape_components(p, BOUND, FS, share=0.999)
    _, _, every = shape_components(p, BOUND, FS, share=1.0, max_terms=99)
    total = float(np.sum(every**2))
    kept = float(np.sum(comps**2))
    assert kept / total >= 0.999 and comps.shape[0] < every.shape[0]
    # The largest component is mostly Legendre P2, and its sigma is the curvature's.
    first = comps[0]
    assert first[0] ** 2 / float(np.sum(first**2)) > 0.95
    sig, _, _ = curvature_sigma(p, BOUND, FS)
    # u^2 - 1/3 = (2/3) P2: the P2 coefficient is 2/3 of the curvature coefficient.
    assert abs(first[0]) == pytest.approx(2.0 / 3.0 * sig, rel=0.05)
    u = (p - mid) / half
    assert np.allclose(shape_basis(p, mid, half, np.array([1.0])), (3 * u**2 - 1) / 2)


def test_no_bound_gives_no_shape() -> None:
    p = np.linspace(1e5, 2e5, 65)
    assert shape_components(p, 0.0, FS)[2].shape[0] == 0
    assert shape_components(np.full(65, 1e5), BOUND, FS)[2].shape[0] == 0


def test_shape_line_covariance_by_monte_carlo() -> None:
    """The shapes' covariance with the local line, against curves drawn from the process."""
    from cevkf.core.staticerror import (
        shape_components,
        shape_line_covariance,
        static_error_kernel,
    )

    rng = np.random.default_rng(0)
    p = np.quantile(rng.uniform(2e5, 6e5, 2000), np.linspace(0.0, 1.0, 65))
    mid, half, comps = shape_components(p, 1400.0, 1.4e6)
    cross = shape_line_covariance(p, 1400.0, 1.4e6, comps)
    w, v = np.linalg.eigh(static_error_kernel(p, 1400.0, 1.4e6))
    curves = (v * np.sqrt(np.clip(w, 0.0, None))) @ rng.standard_normal((p.shape[0], 100_000))
    u = (p - mid) / half
    line = np.linalg.lstsq(np.column_stack([u, np.ones_like(u)]), curves, rcond=None)[0]
    d = np.array([[1.0 / half, 0.0], [-mid / half, 1.0]]) @ line  # (slope/Pa, intercept)
    coef = np.linalg.lstsq(np.polynomial.legendre.legvander(u, 6), curves, rcond=None)[0][2:]
    z = (comps @ coef) / np.sum(comps**2, axis=1)[:, None]
    mc = (d @ z.T / curves.shape[1]).T
    scale = np.sqrt(np.var(d, axis=1))  # relative to each line parameter's own sigma
    assert np.all(np.abs(mc - cross) <= 0.02 * scale)
    assert np.max(np.abs(cross) / scale) > 0.3  # correlated, as the issue measured
