"""The pressure readings' quantisation: each tap's step and the low-frequency excess of
its noise over white, which widens the noise part of the calibration's covariance.
"""

from __future__ import annotations

import numpy as np

from cevkf.core.quantisation import low_frequency_excess
from cevkf.core.types import FloatArray
from cevkf.shot.model import Shot

# Blocks of this length (s) measure the quantisation error's low-frequency level: a few
# cycles of the pitching motion and far shorter than a Mach band of the epsilon knots.
QUANTISATION_BLOCK_S = 0.05


def quantisation_factor(
    step_pa: FloatArray,
    noise_sigma_pa: FloatArray,
    t_s: FloatArray,
    tap: np.ndarray,
    values_pa: FloatArray,
    predicted_pa: FloatArray,
    usable: np.ndarray,
) -> float:
    """How much more noise slow parameters see than white noise, from the quantisation.

    Every tap's :func:`cevkf.core.quantisation.low_frequency_excess` over blocks
    of :data:`QUANTISATION_BLOCK_S`, weighted by its usable samples; at least 1
    (a quantisation error that averages out faster than white noise is not
    taken as extra information).

    Parameters
    ----------
    step_pa, noise_sigma_pa : ndarray (n_taps,)
        Each tap's quantisation step (NaN: unknown) and noise per sample (Pa).
    t_s, tap, values_pa, predicted_pa, usable : ndarray (Ns,)
        The samples (time order within each tap), their taps, readings, an
        estimator's prediction of them, and which were usable.
    """
    num = den = 0.0
    for j in range(step_pa.shape[0]):
        m = (tap == j) & usable & np.isfinite(predicted_pa)
        n = int(np.count_nonzero(m))
        if n < 2 or not np.isfinite(step_pa[j]):
            continue
        span = float(t_s[m][-1] - t_s[m][0])
        block = max(round(QUANTISATION_BLOCK_S * (n - 1) / span) if span > 0 else 0, 2)
        f = low_frequency_excess(values_pa[m], predicted_pa[m], float(step_pa[j]),
                                 float(noise_sigma_pa[j]), block)  # fmt: skip
        num += n * max(f, 1.0)
        den += n
    return num / den if den > 0 else 1.0


def tap_steps(shot: Shot) -> FloatArray:
    """Each tap's quantisation step (Pa) from its channel's ``resolution``; NaN if unknown."""
    layout = shot.meta.layout
    out = np.full(layout.n_taps, np.nan)
    for ch in shot.channels_of("pressure"):
        if ch.tap is not None and ch.tap in layout.tap_ids:
            out[layout.index(ch.tap)] = ch.resolution
    return out
