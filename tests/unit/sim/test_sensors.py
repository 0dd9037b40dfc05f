from __future__ import annotations

import numpy as np
import pytest

from cevkf.sim.config import TelemetryConfig
from cevkf.sim.sensors import (
    Adc,
    bias_random_walk,
    draw_static_error,
    first_order_lag,
    measure,
    white_noise_sigma,
)
from cevkf.sim.telemetry import (
    channel_times,
    dropped_frames,
    flip_bits,
    frame_layout,
    frame_times,
)


def test_adc_quantises_and_saturates() -> None:
    adc = Adc(0.0, 4096.0, 12)
    assert adc.lsb == 1.0
    codes = adc.to_codes(np.array([-5.0, 0.4, 0.6, 100.49, 5000.0]))
    np.testing.assert_array_equal(codes, [0, 0, 1, 100, 4095])
    np.testing.assert_array_equal(adc.saturated(codes), [True, True, False, False, True])
    bip = Adc(-2000.0, 2000.0, 12)
    assert bip.to_values(bip.to_codes(np.array([0.0])))[0] == 0.0
    # Quantisation error is within half a step inside the range.
    x = np.linspace(-1999.0, 1999.0, 10001)
    assert np.max(np.abs(bip.to_values(bip.to_codes(x)) - x)) <= bip.lsb / 2 + 1e-12


def test_noise_density_gives_expected_sigma() -> None:
    rng = np.random.default_rng(11)
    sigma = white_noise_sigma(0.05, 11500.0)
    assert sigma == pytest.approx(0.05 * np.sqrt(5750.0))
    adc = Adc(-1e6, 1e6, 30)  # fine enough not to matter
    t = np.arange(200000) / 11500.0
    codes = measure(np.zeros_like(t), t, scale=1.0, bias=0.0, noise_sigma=sigma, adc=adc, rng=rng)
    y = adc.to_values(codes)
    assert np.std(y) == pytest.approx(sigma, rel=0.01)
    assert abs(np.mean(y)) < 4 * sigma / np.sqrt(t.shape[0])


def test_random_walk_variance_grows_linearly() -> None:
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 4.0, 401)
    ends = np.array([bias_random_walk(t, 0.3, rng)[-1] for _ in range(4000)])
    assert np.var(ends) == pytest.approx(0.3**2 * 4.0, rel=0.08)


def test_first_order_lag_step_response() -> None:
    t = np.arange(2000) * 1e-5
    x = np.where(t >= 1e-3, 1.0, 0.0)
    y = first_order_lag(t, x, 2e-4)
    # ZOH-exact discretisation: y(t_k) = 1 - exp(-(t_k - t_step)/tau) after the step
    # (delayed one sample because the held input changes at the sample).
    k = np.flatnonzero(t >= 1e-3)
    expect = 1.0 - np.exp(-(t[k] - t[k[0]]) / 2e-4)
    np.testing.assert_allclose(y[k], expect, atol=1e-12)
    np.testing.assert_array_equal(first_order_lag(t, x, 0.0), x)
    # Non-uniform sampling takes the general path and agrees with the same formula.
    tn = np.sort(np.concatenate([t, t[:-1] + 3e-6]))
    xn = np.where(tn >= 1e-3, 1.0, 0.0)
    yn = first_order_lag(tn, xn, 2e-4)
    kn = np.flatnonzero(tn >= 1e-3)
    np.testing.assert_allclose(yn[kn], 1.0 - np.exp(-(tn[kn] - tn[kn[0]]) / 2e-4), atol=1e-12)


def test_frame_layout_and_channel_times() -> None:
    cfg = TelemetryConfig(frame_rate_hz=1000.0, duration_s=0.01, record_start_s=0.1)
    names = ["P0", "P1", "ax", "gx"]
    fl = frame_layout(names, cfg)
    assert fl.n_words == 3 + 6
    words = [w for v in fl.slots.values() for w in v]
    assert sorted(words) == list(range(fl.n_words))
    tf = frame_times(cfg)
    assert tf.shape == (10,) and tf[0] == pytest.approx(0.1)
    ax = channel_times(fl, tf, "ax")
    assert ax.shape == (60,) and np.all(np.diff(ax) > 0)
    p1 = channel_times(fl, tf, "P1")
    assert np.all(np.diff(p1) == pytest.approx(1e-3))
    # Two channels of one frame are never sampled at the same instant.
    assert not np.intersect1d(channel_times(fl, tf, "P0"), p1).size


def test_dropouts_and_bit_errors() -> None:
    cfg = TelemetryConfig(
        frame_rate_hz=10000.0, duration_s=10.0, dropout_rate_per_s=5.0, dropout_mean_frames=10.0
    )
    lost = dropped_frames(100000, cfg, np.random.default_rng(1))
    # ~50 events x ~10 frames: between 0.2 % and 1 % of frames.
    assert 0.002 < lost.mean() < 0.01
    rng = np.random.default_rng(2)
    codes = rng.integers(0, 4096, 100000)
    flipped, hit = flip_bits(codes, 12, 0.01, rng)
    assert 0.008 < hit.mean() < 0.012
    diff = codes[hit] ^ flipped[hit]
    assert np.all((diff & (diff - 1)) == 0) and np.all(diff > 0)  # exactly one bit each
    np.testing.assert_array_equal(codes[~hit], flipped[~hit])


def test_static_error_curve_is_a_deviation_from_the_best_fit_straight_line() -> None:
    fs = 1378951.0
    p = np.linspace(0.0, fs, 20001)
    peaks = []
    for seed in range(50):
        curve = draw_static_error(fs, 0.1, np.random.default_rng(seed))
        e = curve(p)
        # BFSL: the least-squares line through the error over the calibrated range is
        # zero (a straight-line part would be a scale or bias error, modelled apart).
        slope, intercept = np.polyfit(p / fs, e, 1)
        assert abs(slope) < 1e-6 * fs and abs(intercept) < 1e-6 * fs
        # Within the data sheet's +-0.1 % FSO band, and at least half of it.
        peak = np.max(np.abs(e))
        assert 0.5e-3 * fs * 0.999 <= peak <= 1e-3 * fs * 1.0001
        peaks.append(peak)
        # Smooth: a polynomial of degree 5 (the sixth difference vanishes).
        assert np.max(np.abs(np.diff(curve(np.linspace(0, fs, 12)), 6))) < 1e-6 * peak
    assert np.std(peaks) > 0.05e-3 * fs  # the sizes differ from unit to unit
    # Drawn from the generator only: the same stream gives the same curve.
    a = draw_static_error(fs, 0.1, np.random.default_rng(3))
    b = draw_static_error(fs, 0.1, np.random.default_rng(3))
    np.testing.assert_array_equal(a.coefficients_pa, b.coefficients_pa)
    assert not np.array_equal(
        a.coefficients_pa, draw_static_error(fs, 0.1, np.random.default_rng(4)).coefficients_pa
    )
