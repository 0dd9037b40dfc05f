"""The quantisation error's low-frequency level, against the true error of simulated readings."""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.core.quantisation import grid_phase, low_frequency_excess

pytestmark = pytest.mark.unit

STEP = 1378951.0 / 4096  # a 12-bit transducer over 200 psi


def _readings(amp: float, floor: float, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(11500) / 11500.0
    p = 128e3 + 152e3 * np.exp(-2.0 * t) + amp * np.sin(2 * np.pi * 9.0 * t) * np.exp(-t)
    v = 17.0 + STEP * np.round((p + rng.normal(0.0, floor, p.shape) - 17.0) / STEP)
    return t, p, v


def test_grid_phase_finds_the_offset_and_tells_quantised_from_continuous_values() -> None:
    _, p, v = _readings(5e3, 10.0, 1)
    offset, conc = grid_phase(v, STEP)
    assert offset == pytest.approx(17.0, abs=1e-6)
    assert conc == pytest.approx(1.0, abs=1e-9)
    assert grid_phase(p, STEP)[1] < 0.1


@pytest.mark.parametrize("amp", [5e3, 0.0])
@pytest.mark.parametrize("block", [100, 575])
def test_excess_matches_the_block_means_of_the_true_error(amp: float, block: int) -> None:
    floor = 10.0
    _, p, v = _readings(amp, floor, 2)
    sigma = float(np.sqrt(STEP**2 / 12.0 + floor**2))
    # What it estimates, from the true error of every reading (independent of the saw-tooth
    # the function rebuilds from the predictions).
    e = v - p
    nb = e.shape[0] // block
    true = block * float(np.var(e[: nb * block].reshape(nb, block).mean(axis=1))) / sigma**2
    pred = p + np.random.default_rng(3).normal(0.0, 3.0, p.shape)
    got = low_frequency_excess(v, pred, STEP, sigma, block)
    assert got == pytest.approx(true, rel=0.25, abs=0.15)
    if amp > 0:
        assert got > 4.0  # a pitching tap: far from white


def test_a_dithering_floor_or_readings_off_the_grid_count_as_white() -> None:
    _, p, v = _readings(5e3, 200.0, 4)
    sigma = float(np.sqrt(STEP**2 / 12.0 + 200.0**2))
    assert low_frequency_excess(v, p, STEP, sigma, 100) == 1.0
    _, p, v = _readings(5e3, 10.0, 5)
    off_grid = v + (0.37 * STEP * np.arange(v.size)) % STEP
    assert low_frequency_excess(off_grid, p, STEP, 97.0, 100) == 1.0
    assert low_frequency_excess(v[:300], p[:300], STEP, 97.0, 100) == 1.0
