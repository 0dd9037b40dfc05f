"""Preprocessing steps against closed forms (parabolas, boxcar response, known gaps)."""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.core import preprocess as pp


def test_running_mean_keeps_lines_and_attenuates_a_sinusoid_as_a_boxcar() -> None:
    t = np.arange(2000) / 1000.0
    line = 3.0 + 2.0 * t
    np.testing.assert_allclose(pp.running_mean(line, 7), line, atol=1e-12)  # ends shrink, centred
    f, fs, n = 40.0, 1000.0, 9
    out = pp.running_mean(np.sin(2 * np.pi * f * t), n)
    gain = abs(np.sin(np.pi * f * n / fs) / (n * np.sin(np.pi * f / fs)))
    np.testing.assert_allclose(out[n:-n], gain * np.sin(2 * np.pi * f * t[n:-n]), atol=1e-12)


def test_clipped_parabola_is_restored_exactly() -> None:
    t = np.linspace(0.0, 1.0, 401)
    truth = 10.0 - 80.0 * (t - 0.43) ** 2
    rail = 8.0
    clipped = np.minimum(truth, rail)
    sat = clipped >= rail
    rep, spans, left = pp.repair_saturation(t, clipped, sat, n_fit=5)
    assert len(spans) == 1 and left == 0
    np.testing.assert_allclose(rep, truth, atol=1e-9)


def test_asymmetric_span_passes_through_both_ends_and_matches_slopes_in_least_squares() -> None:
    t = np.linspace(0.0, 1.0, 201)
    y = np.where(t < 0.3, 1.0 + 2.0 * t, 0.0)
    y[(t >= 0.3) & (t <= 0.6)] = 99.0  # the clipped span
    y[t > 0.6] = 5.0 + 1.0 * (t[t > 0.6] - 0.6)
    first = int(np.flatnonzero(t >= 0.3)[0])
    stop = int(np.flatnonzero(t > 0.6)[0])
    rep = pp.repair_span_parabola(t, y, first, stop, n_fit=5)
    assert rep is not None
    t0, t1 = t[first - 1], t[stop]
    y0, y1 = y[first - 1], y[stop]
    span = t1 - t0
    m = (y1 - y0) / span
    c = (1.0 - 2.0) / (2 * span)
    np.testing.assert_allclose(
        rep,
        y0 + m * (t[first:stop] - t0) + c * (t[first:stop] - t0) * (t[first:stop] - t1),
        atol=1e-9,
    )


def test_span_at_the_record_end_is_left_alone() -> None:
    t = np.linspace(0.0, 1.0, 11)
    y = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 8, 8], dtype=float)
    rep, spans, left = pp.repair_saturation(t, y, y >= 8)
    assert spans == [] and left == 3
    np.testing.assert_array_equal(rep, y)


def test_gap_mask_marks_only_instants_inside_long_gaps() -> None:
    t = np.array([0.0, 1.0, 2.0, 5.0, 6.0])
    grid = np.arange(0.0, 6.01, 0.5)
    mask = pp.gap_mask(t, grid, 1.5)
    expected = (grid > 2.0) & (grid < 5.0)
    np.testing.assert_array_equal(mask, expected)


def test_outliers_found_and_smooth_signal_untouched() -> None:
    rng = np.random.default_rng(4)
    t = np.linspace(0, 1, 3000)
    v = np.sin(2 * np.pi * 3 * t) + rng.normal(0, 0.01, t.shape)
    bad = np.array([100, 1500, 2999])
    v[bad] += np.array([1.0, -0.8, 0.7])
    mask = pp.outlier_mask(v, 8.0)
    np.testing.assert_array_equal(np.flatnonzero(mask), bad)
    assert not pp.outlier_mask(v, 0.0).any()


def test_runs_and_decimate() -> None:
    assert pp.runs(np.array([0, 1, 1, 0, 1], dtype=bool)) == [(1, 3), (4, 5)]
    np.testing.assert_array_equal(pp.decimate(np.arange(10.0), 3), [0.0, 3.0, 6.0, 9.0])
    with pytest.raises(ValueError):
        pp.decimate(np.arange(3.0), 0)
