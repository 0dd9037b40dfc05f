"""Static transducer calibration (thesis §4.2): plateaus, best-fit straight line, noise.

Pure functions on arrays. A static calibration steps a pressure vessel
through levels and records a reference gauge and every transducer; on each
settled plateau the transducer's mean reading against the reference gives
one point of its calibration curve, and the scatter about the plateau its
noise (thesis figure 4.4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cevkf.core.preprocess import running_mean, runs
from cevkf.core.types import FloatArray

_MAD_TO_SIGMA = 1.4826


def white_sigma_of_differences(values: FloatArray) -> float:
    """White-noise sigma of a mostly constant signal from its first differences (MAD)."""
    d = np.diff(np.asarray(values, dtype=float))
    return float(_MAD_TO_SIGMA * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


def plateaus(
    t_s: FloatArray, p_ref_pa: FloatArray, window_s: float = 0.5, min_s: float = 1.0
) -> list[tuple[int, int]]:
    """Settled plateaus of the reference pressure as ``(first, stop)`` index pairs.

    A sample is settled when the reference, averaged over ``window_s``, has
    moved by less than six sigmas of that average over the preceding
    ``window_s`` (sigma from the reference's own first differences); runs of
    settled samples at least ``min_s`` long are plateaus.
    """
    p = np.asarray(p_ref_pa, dtype=float)
    dt = float(np.median(np.diff(t_s)))
    w = max(3, round(window_s / dt)) | 1
    smooth = running_mean(p, w)
    sigma = white_sigma_of_differences(p) / np.sqrt(w)
    tol = 6.0 * np.sqrt(2.0) * sigma + 1e-7 * float(np.max(np.abs(p)))
    moved = np.full(p.shape, np.inf)
    moved[w:] = np.abs(smooth[w:] - smooth[:-w])
    settled = moved < tol
    n_min = round(min_s / dt)
    return [(a, b) for a, b in runs(settled) if b - a >= n_min]


@dataclass(frozen=True)
class TransducerFit:
    """One transducer's static calibration.

    Attributes
    ----------
    scale, bias_pa : float
        Best-fit straight line ``reading = scale p + bias`` through the plateau means.
    scale_sigma, bias_sigma_pa : float
        Their one-sigma uncertainty (least squares, the residual scatter about the line).
    white_sigma_pa : float
        White noise of one sample at the record's rate, from the first differences
        within the plateaus (robust: 1.4826 MAD / sqrt 2), less the rounding when the
        noise dithers the converter; the scatter itself when the codes hardly move.
    lsb_pa : float
        Smallest step between readings (quantisation), 0 when not quantised.
    nonlinearity_pa : float
        Peak deviation of a degree-``degree`` polynomial through the plateau means
        from the line, over the calibrated range (a measured static error).
    residual_rms_pa : float
        RMS of the plateau means about the line.
    plateau_p_pa, plateau_reading_pa : ndarray
        The calibration points.
    """

    scale: float
    scale_sigma: float
    bias_pa: float
    bias_sigma_pa: float
    white_sigma_pa: float
    lsb_pa: float
    nonlinearity_pa: float
    residual_rms_pa: float
    plateau_p_pa: FloatArray
    plateau_reading_pa: FloatArray

    @property
    def noise_sigma_pa(self) -> float:
        """White noise with the quantisation, ``sqrt(white^2 + lsb^2 / 12)`` (the shot format's)."""
        return float(np.hypot(self.white_sigma_pa, self.lsb_pa / np.sqrt(12.0)))


def quantisation_step(values: FloatArray) -> float:
    """Smallest positive difference between distinct readings (0 for fewer than two)."""
    u = np.unique(np.asarray(values, dtype=float))
    if u.shape[0] < 2:
        return 0.0
    d = np.diff(u)
    step = float(np.min(d))
    # a quantised channel has every difference a multiple of the step
    return step if np.allclose(d / step, np.round(d / step), atol=1e-6) else 0.0


def fit_transducer(
    t_s: FloatArray,
    p_ref_pa: FloatArray,
    reading_pa: FloatArray,
    spans: list[tuple[int, int]],
    degree: int = 3,
) -> TransducerFit:
    """Best-fit straight line, its uncertainty, noise and non-linearity over the plateaus.

    Raises
    ------
    ValueError
        Fewer than three plateaus, or fewer distinct levels than ``degree + 1``.
    """
    if len(spans) < 3:
        raise ValueError(f"need at least three plateaus, found {len(spans)}")
    pm = np.array([np.mean(p_ref_pa[a:b]) for a, b in spans])
    ym = np.array([np.mean(reading_pa[a:b]) for a, b in spans])
    # white noise: first differences within the plateaus (robust to the vessel's slow
    # settling and to the odd code step it causes), 1.4826 MAD / sqrt 2
    diffs = np.concatenate([np.diff(reading_pa[a:b]) for a, b in spans])
    white = float(_MAD_TO_SIGMA * np.median(np.abs(diffs - np.median(diffs))) / np.sqrt(2.0))
    lsb = quantisation_step(reading_pa)
    if lsb > 0 and white > 0.9 * lsb / np.sqrt(12.0):
        # dithered: the scatter includes the rounding; what is left is the white part
        white = float(np.sqrt(max(white**2 - lsb**2 / 12.0, 0.0)))
    # (below that the codes hardly move: the scatter is what the converter lets through)
    # straight line through the plateau means, by QR
    scale_p = float(np.max(np.abs(pm)))
    design = np.stack([pm / scale_p, np.ones_like(pm)], axis=-1)
    q, r = np.linalg.qr(design)
    coef = np.linalg.solve(r, q.T @ ym)
    res = ym - design @ coef
    s2 = float(res @ res) / max(pm.shape[0] - 2, 1)
    # the means themselves carry the white noise (negligible on long plateaus)
    n_j = np.array([b - a for a, b in spans], dtype=float)
    s2 = max(s2, float(np.mean(white**2 / n_j)))
    rinv = np.linalg.solve(r, np.eye(2))
    # a level visited twice (up and down) repeats its curve error and its rounding:
    # the points are as many independent ones as there are distinct levels
    levels = np.unique(np.round(pm, -2)).shape[0]
    cov = s2 * (pm.shape[0] / levels) * (rinv @ rinv.T)
    deg = min(degree, levels - 1)
    poly = np.polynomial.Polynomial.fit(pm, ym, deg) if deg >= 2 else None
    grid = np.linspace(pm.min(), pm.max(), 200)
    line = coef[0] * grid / scale_p + coef[1]
    nonlin = float(np.max(np.abs(poly(grid) - line))) if poly is not None else 0.0
    return TransducerFit(
        scale=float(coef[0] / scale_p),
        scale_sigma=float(np.sqrt(cov[0, 0]) / scale_p),
        bias_pa=float(coef[1]),
        bias_sigma_pa=float(np.sqrt(cov[1, 1])),
        white_sigma_pa=white,
        lsb_pa=lsb,
        nonlinearity_pa=nonlin,
        residual_rms_pa=float(np.sqrt(np.mean(res**2))),
        plateau_p_pa=pm,
        plateau_reading_pa=ym,
    )
