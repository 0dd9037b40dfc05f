"""Outlier screening and the notes on weakly determined directions of a batch solution."""

from __future__ import annotations

import numpy as np

from cevkf.core.types import FloatArray

# Instants of a tap's running median in the outlier screen: a spike stands out of its
# neighbours; a residual that follows a slowly varying model or static error does not.
SCREEN_WINDOW = 15


def _common_tap_set(w: FloatArray, valid: np.ndarray) -> np.ndarray:
    """Valid instants whose set of used taps is the shot's most common one.

    Before the calibration is solved a per-instant fit's residuals are the
    calibration's error (thousands of Pa, smooth in time), and an instant that
    lacks a tap (a sample out of range, a lost one) fits the rest differently:
    its residuals jump against its neighbours' without any reading being bad.
    The first screen compares only instants fitted to the same taps.
    """
    used = w > 0
    if not valid.any():
        return valid
    _, inverse, counts = np.unique(used[valid], axis=0, return_inverse=True, return_counts=True)
    rows = np.zeros_like(valid)
    rows[np.flatnonzero(valid)] = inverse.ravel() == int(np.argmax(counts))
    return rows


def _reject_outliers(
    r: FloatArray, w: FloatArray, valid: np.ndarray, k: float, rows: np.ndarray | None = None
) -> tuple[FloatArray, np.ndarray, int]:
    """Zero the weight of residuals beyond ``k`` robust sigmas; instants left with < 3 taps drop.

    Each tap's normalised residuals are compared with their running median over
    :data:`SCREEN_WINDOW` of its instants and the deviations scaled by their MAD
    (never below the nominal sigma): a bit-flip spike stands out of its
    neighbours, while the residuals of a tap whose readings carry the pressure
    model's or the transducer's static error -- largest where the pressures are,
    at the nose early in the flight -- follow that error smoothly and are kept.
    ``rows`` (default: every instant) limits the screen to those instants.
    """
    from scipy.ndimage import median_filter

    z = r * np.sqrt(np.where(w > 0, w, 0.0))
    used = w > 0
    if rows is not None:
        used = used & rows[:, None]
    out = np.zeros_like(used)
    for j in np.flatnonzero(used.any(axis=0)):  # a dead tap has nothing to screen
        rows = np.flatnonzero(used[:, j])
        zj = z[rows, j]
        dev = zj - median_filter(zj, size=min(SCREEN_WINDOW, zj.shape[0]), mode="nearest")
        spread = max(1.4826 * float(np.median(np.abs(dev - np.median(dev)))), 1.0)
        out[rows, j] = np.abs(dev) > k * spread
    if not out.any():
        return w, valid, 0
    w = np.where(out, 0.0, w)
    valid = valid & (np.sum(w > 0, axis=1) >= 3)
    w[~valid] = 0.0
    return w, valid, int(out.sum())


def _weak_direction_notes(
    cov_g: FloatArray,
    p: FloatArray,
    w: FloatArray,
    free_g: np.ndarray,
    n: int,
    with_prior: bool,
    names: tuple[str, ...],
) -> list[str]:
    """Warn where scale and bias of a tap are nearly indistinguishable."""
    notes = []
    for j in range(n):
        if not (free_g[j] and free_g[n + j]):
            continue
        used = w[:, j] > 0
        if used.sum() < 2:
            continue
        spread = float(np.ptp(p[used, j]) / max(float(np.mean(p[used, j])), 1.0))
        sd = np.sqrt(cov_g[j, j] * cov_g[n + j, n + j])
        corr = abs(cov_g[j, n + j] / sd) if sd > 0 else 0.0
        if spread < 0.05 or corr > 0.999:
            tail = (
                "scale and bias are separated mostly by the prior"
                if with_prior
                else "scale and bias are not separable from these data without a prior "
                "(use --method minvar)"
            )
            notes.append(
                f"tap {names[j]}: pressure varies by {100 * spread:.1f} % over the record "
                f"(scale-bias correlation {corr:.4f}); {tail}"
            )
    return notes
