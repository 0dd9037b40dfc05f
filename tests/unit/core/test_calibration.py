"""Static calibration fits against closed forms on synthetic vessel records."""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.core.calibration import fit_transducer, plateaus, quantisation_step


def _record(seed: int, noise: float, lsb: float = 0.0):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    levels = np.array([1e5, 2e5, 3e5, 4e5, 5e5, 4e5, 3e5, 2e5, 1e5])
    rate, dwell = 200.0, 3.0
    t = np.arange(int(levels.size * dwell * rate)) / rate
    k = (t // dwell).astype(int)
    prev = levels[np.maximum(k - 1, 0)]
    p = levels[k] + (prev - levels[k]) * np.exp(-(t - k * dwell) / 0.1)
    y = 1.02 * p - 3000.0 + rng.normal(0, noise, t.size)
    if lsb:
        y = np.round(y / lsb) * lsb
    return t, p + rng.normal(0, 5.0, t.size), y, levels


def test_plateaus_are_the_settled_levels() -> None:
    t, p, _, levels = _record(1, 50.0)
    spans = plateaus(t, p)
    assert len(spans) == levels.size
    for (a, b), lv in zip(spans, levels, strict=True):
        assert abs(np.mean(p[a:b]) - lv) < 10.0


def test_line_and_noise_recovered_within_their_sigma() -> None:
    hits = 0
    for seed in range(20):
        t, p, y, _ = _record(seed, 300.0)
        f = fit_transducer(t, p, y, plateaus(t, p), degree=3)
        assert f.white_sigma_pa == pytest.approx(300.0, rel=0.08)  # MAD: ~2.5 % sigma
        hits += (
            abs(f.scale - 1.02) < 2 * f.scale_sigma and abs(f.bias_pa + 3000) < 2 * f.bias_sigma_pa
        )
        assert f.nonlinearity_pa < 100.0  # a straight line: only noise bends the cubic
    assert hits >= 14  # ~95 % of 20 within two sigma, jointly ~90 %


def test_quantised_readings_report_the_step_and_its_noise() -> None:
    t, p, y, _ = _record(3, 200.0, lsb=100.0)
    assert quantisation_step(y) == pytest.approx(100.0)
    f = fit_transducer(t, p, y, plateaus(t, p))
    assert f.lsb_pa == pytest.approx(100.0)
    assert f.white_sigma_pa == pytest.approx(200.0, rel=0.08)
    assert f.noise_sigma_pa == pytest.approx(np.hypot(200.0, 100.0 / np.sqrt(12)), rel=0.08)


def test_too_few_plateaus_is_an_error() -> None:
    t = np.arange(100) / 10.0
    with pytest.raises(ValueError, match="three plateaus"):
        fit_transducer(t, t, t, [(0, 50)])
