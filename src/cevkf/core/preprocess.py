"""Preprocessing of sampled channels (thesis ch. 3): pure functions on arrays.

The thesis, before its IMU/radar analysis: "interpolating the data to the same
timestamp and applying a running mean to remove noise ... identifying a
saturated section of data, then fitting a parabolic curve over this region
that had slopes at the endpoints equivalent to the slopes of the data at the
endpoints ... the sensor data was decimated". Each step here is one function;
:mod:`cevkf.pipeline.recorded.preprocess` applies them to a shot and records what it did.

Times are in seconds, values in whatever unit the caller holds them in; no
function keeps state or draws random numbers.
"""

from __future__ import annotations

import numpy as np

from cevkf.core.types import FloatArray

# 1.4826 MAD is the sigma of a normal sample.
_MAD_TO_SIGMA = 1.4826


def uniform_grid(t_start_s: float, t_end_s: float, rate_hz: float) -> FloatArray:
    """Instants ``t_start_s + k / rate_hz`` not beyond ``t_end_s`` (s)."""
    if not rate_hz > 0 or not t_end_s >= t_start_s:
        raise ValueError(f"need rate > 0 and end >= start, got {rate_hz}, {t_start_s}, {t_end_s}")
    n = int(np.floor((t_end_s - t_start_s) * rate_hz + 1e-9)) + 1
    out: FloatArray = t_start_s + np.arange(n) / rate_hz
    return out


def resample(t_s: FloatArray, values: FloatArray, t_new_s: FloatArray) -> FloatArray:
    """Linear interpolation of ``values`` sampled at ``t_s`` onto ``t_new_s`` (held at the ends)."""
    out: FloatArray = np.interp(t_new_s, t_s, values)
    return out


def gap_mask(t_s: FloatArray, t_new_s: FloatArray, max_gap_s: float) -> np.ndarray:
    """Instants of ``t_new_s`` that fall inside a gap of ``t_s`` longer than ``max_gap_s``.

    A lost telemetry frame is an absent row; an instant interpolated across a
    gap is marked so that a result can say it was bridged, not measured.
    Instants before the first or after the last sample are marked too.
    """
    idx = np.searchsorted(t_s, t_new_s, side="right")
    out = np.ones(t_new_s.shape, dtype=bool)
    inside = (idx > 0) & (idx < t_s.shape[0])
    lo = t_s[np.clip(idx - 1, 0, t_s.shape[0] - 1)]
    hi = t_s[np.clip(idx, 0, t_s.shape[0] - 1)]
    out[inside] = (hi - lo)[inside] > max_gap_s
    exact = np.isin(t_new_s, t_s)
    out[exact] = False
    return out


def running_mean(values: FloatArray, window: int) -> FloatArray:
    """Centred running mean over ``window`` samples (odd; symmetric, narrower near the ends).

    ``window <= 1`` returns a copy. A centred boxcar of ``n`` samples at rate
    ``fs`` attenuates a sinusoid of frequency ``f`` by
    ``|sin(pi f n / fs) / (n sin(pi f / fs))|`` and adds no delay.
    """
    v = np.asarray(values, dtype=float)
    if window <= 1 or v.shape[0] == 0:
        return v.copy()
    half = window // 2
    c = np.concatenate(([0.0], np.cumsum(v)))
    i = np.arange(v.shape[0])
    h = np.minimum(np.minimum(i, v.shape[0] - 1 - i), half)  # symmetric near the ends
    lo = i - h
    hi = i + h + 1
    out: FloatArray = (c[hi] - c[lo]) / (hi - lo)
    return out


def decimate(values: FloatArray, factor: int, offset: int = 0) -> FloatArray:
    """Every ``factor``-th sample from ``offset`` (filter first: :func:`running_mean`)."""
    if factor < 1:
        raise ValueError(f"decimation factor must be >= 1, got {factor}")
    out: FloatArray = np.asarray(values, dtype=float)[offset::factor]
    return out


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous runs of ``True`` in ``mask`` as ``(first, last + 1)`` index pairs."""
    m = np.asarray(mask, dtype=bool).astype(np.int8)
    d = np.diff(np.concatenate(([0], m, [0])))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def end_fit(
    t_s: FloatArray, values: FloatArray, index: int, side: int, n_fit: int
) -> tuple[float, float]:
    """Value and slope (unit/s) at sample ``index`` of a quadratic fit to ``n_fit`` samples.

    ``side = -1`` fits ``values[index - n_fit + 1 : index + 1]`` (the samples
    before a span), ``side = +1`` fits ``values[index : index + n_fit]``; the
    fit is evaluated at ``t_s[index]``, so a parabola's value and slope are
    exact and noise is averaged. Fewer than three samples: the straight line
    through them.
    """
    if side < 0:
        sl = slice(max(index - n_fit + 1, 0), index + 1)
    else:
        sl = slice(index, min(index + n_fit, t_s.shape[0]))
    t = t_s[sl] - t_s[index]
    y = values[sl]
    if t.shape[0] < 2:
        return float(values[index]), 0.0
    if t.shape[0] == 2:
        return float(values[index]), float((y[1] - y[0]) / (t[1] - t[0]))
    scale = float(np.max(np.abs(t)))
    x = t / scale
    design = np.stack([np.ones_like(x), x, x * x], axis=-1)
    coef = np.linalg.lstsq(design, y, rcond=None)[0]
    return float(coef[0]), float(coef[1] / scale)


def repair_span_parabola(
    t_s: FloatArray, values: FloatArray, first: int, stop: int, n_fit: int = 5
) -> FloatArray | None:
    """Replacement of the clipped samples ``values[first:stop]`` by the thesis's parabola.

    With ``(y0, s0)`` and ``(y1, s1)`` the value and slope of the data at the
    last good sample before the span (``t0``) and the first after it (``t1``),
    from :func:`end_fit` over ``n_fit`` good samples on each side, the
    parabola ``y(t) = y0 + m (t - t0) + c (t - t0)(t - t1)``,
    ``m = (y1 - y0)/(t1 - t0)``, passes through both ends; its end slopes are
    ``m -+ c T`` and ``c = (s1 - s0) / (2 T)`` matches ``s0, s1`` in least
    squares — exactly when ``s0 + s1 = 2 m`` (a span symmetric about its
    peak, the thesis's case).

    Returns
    -------
    ndarray or None
        The ``stop - first`` repaired values, or ``None`` when the span touches
        either end of the record (no slope to match there).
    """
    i0 = first - 1
    i1 = stop
    if i0 < 0 or i1 >= t_s.shape[0]:
        return None
    t0, t1 = float(t_s[i0]), float(t_s[i1])
    span = t1 - t0
    y0, s0 = end_fit(t_s, values, i0, -1, n_fit)
    y1, s1 = end_fit(t_s, values, i1, +1, n_fit)
    m = (y1 - y0) / span
    c = (s1 - s0) / (2.0 * span)
    t = t_s[first:stop]
    out: FloatArray = y0 + m * (t - t0) + c * (t - t0) * (t - t1)
    return out


def merge_runs(spans: list[tuple[int, int]], max_gap: int) -> list[tuple[int, int]]:
    """Runs closer than ``max_gap`` samples joined (noise dips below a rail between them)."""
    out: list[tuple[int, int]] = []
    for a, b in spans:
        if out and a - out[-1][1] <= max_gap:
            out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return out


def repair_saturation(
    t_s: FloatArray, values: FloatArray, saturated: np.ndarray, n_fit: int = 5
) -> tuple[FloatArray, list[tuple[int, int]], int]:
    """Every saturated span of a channel bridged by :func:`repair_span_parabola`.

    Spans separated by at most ``n_fit // 2`` samples (a noisy signal near the
    rail leaves it for a sample or two) are bridged as one.

    Returns
    -------
    repaired : ndarray
        A copy of ``values`` with the spans replaced.
    spans : list of (int, int)
        The repaired spans, ``(first, stop)`` indices.
    unrepaired : int
        Saturated samples left as they were (spans at the record's ends).
    """
    out = np.asarray(values, dtype=float).copy()
    done: list[tuple[int, int]] = []
    left = 0
    for a, b in merge_runs(runs(saturated), max(1, n_fit // 2)):
        rep = repair_span_parabola(t_s, out, a, b, n_fit)
        if rep is None:
            left += int(np.asarray(saturated[a:b]).sum())
            continue
        out[a:b] = rep
        done.append((a, b))
    return out, done, left


def outlier_mask(values: FloatArray, k_sigma: float, half_window: int = 2) -> np.ndarray:
    """Samples further than ``k_sigma`` robust sigmas from the median of their neighbours.

    The neighbours are the ``half_window`` samples on each side (the sample
    itself excluded); sigma is 1.4826 MAD of those deviations over the whole
    channel. ``k_sigma <= 0`` marks nothing.
    """
    v = np.asarray(values, dtype=float)
    n = v.shape[0]
    if k_sigma <= 0 or n < 2 * half_window + 1:
        return np.zeros(n, dtype=bool)
    pad = np.pad(v, half_window, mode="reflect")
    cols = [pad[j : j + n] for j in range(2 * half_window + 1) if j != half_window]
    med = np.median(np.stack(cols), axis=0)
    dev = v - med
    sigma = _MAD_TO_SIGMA * float(np.median(np.abs(dev - np.median(dev))))
    if sigma == 0.0:
        sigma = float(np.min(np.abs(np.diff(v))[np.abs(np.diff(v)) > 0], initial=np.inf))
        if not np.isfinite(sigma):
            return np.zeros(n, dtype=bool)
    out: np.ndarray = np.abs(dev) > k_sigma * sigma
    return out


def derivative(t_s: FloatArray, values: FloatArray) -> FloatArray:
    """Time derivative (unit/s) by central differences (one-sided at the ends)."""
    out: FloatArray = np.gradient(np.asarray(values, dtype=float), np.asarray(t_s, dtype=float))
    return out
