"""How far from white an ADC's quantisation error is, from the readings themselves.

A reading quantised in steps of ``q`` with a white noise floor ``sigma_w``
well below the step is not a reading plus white noise of variance
``q^2/12 + sigma_w^2``: its error ``Q(p) - p`` is a fixed saw-tooth of the
pressure. A slowly varying or oscillating pressure visits the same part of the
saw-tooth for many samples in a row, so the error's spectrum at low frequency
is several times the white level (a pitching tap: 8-9 times), and everything
estimated from long averages (the pressure model's parameters, the
calibration) is known that much less well than the white-noise model says.

With the prediction of each reading by an estimator (accurate to far less than
a step), the saw-tooth error of every sample is computed, and its spectral
density at low frequency is measured by the variance of block means
(:func:`low_frequency_excess`). When the floor is at least half a step the
quantisation is dithered (white) and the ratio is 1.
"""

from __future__ import annotations

import numpy as np

from cevkf.core.types import FloatArray

# A noise floor of this many steps or more dithers the quantiser: its error is white.
DITHERED_FLOOR_STEPS = 0.5
# Readings lie on a grid when their phase against it concentrates this much (1: exactly).
GRID_CONCENTRATION = 0.9


def grid_phase(values: FloatArray, step: float) -> tuple[float, float]:
    """Where a grid of spacing ``step`` lies under ``values``, and how closely they sit on it.

    Returns ``(offset, concentration)``: the grid is ``offset + k step``
    (``offset`` in [0, step)), and ``concentration`` is the mean resultant length
    of the values' phases against it, 1 when every value is on the grid and
    near 0 when they are spread evenly (not quantised with that step).
    """
    v = np.asarray(values, dtype=float)
    if v.size == 0 or not step > 0.0:
        return 0.0, 0.0
    ang = 2.0 * np.pi * np.mod(v / step, 1.0)
    c, s = float(np.mean(np.cos(ang))), float(np.mean(np.sin(ang)))
    phase = np.mod(np.arctan2(s, c) / (2.0 * np.pi), 1.0)
    return float(phase * step), float(np.hypot(c, s))


def low_frequency_excess(
    values: FloatArray, predicted: FloatArray, step: float, noise_sigma: float, block: int
) -> float:
    """Low-frequency spectral density of a quantised reading's error over the white level.

    Parameters
    ----------
    values : ndarray (m,)
        One channel's readings in time order (Pa), on a grid of spacing ``step``.
    predicted : ndarray (m,)
        An estimator's prediction of each reading (Pa), the error of which is
        well below a step.
    step : float
        The quantisation step (Pa).
    noise_sigma : float
        The reading's noise per sample, quantisation included (Pa): the white
        level the estimators assume; its floor is what it leaves beyond
        ``step / sqrt(12)``.
    block : int
        Samples per block (about the shortest time scale of interest).

    Returns
    -------
    float
        ``(block Var(block means of e) + sigma_w^2) / noise_sigma^2`` with ``e``
        the saw-tooth error at the predicted readings; 1 when the readings are not
        on the grid, the floor dithers the quantiser, or there are fewer than four
        blocks.
    """
    v = np.asarray(values, dtype=float)
    p = np.asarray(predicted, dtype=float)
    nb = v.shape[0] // max(block, 1)
    if nb < 4 or not step > 0.0 or not noise_sigma > 0.0:
        return 1.0
    floor2 = max(noise_sigma**2 - step * step / 12.0, 0.0)
    if floor2 >= (DITHERED_FLOOR_STEPS * step) ** 2:
        return 1.0
    offset, conc = grid_phase(v, step)
    if conc < GRID_CONCENTRATION:
        return 1.0
    e = offset + step * np.round((p - offset) / step) - p
    means = e[: nb * block].reshape(nb, block).mean(axis=1)
    low = block * float(np.var(means))
    return float((low + floor2) / noise_sigma**2)
