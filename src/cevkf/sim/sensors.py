"""Sensor error models (RocketPy's vocabulary): scale, bias, bias random walk, white
noise from a noise density, saturation and quantisation to ADC codes.

Pure functions on arrays; every random draw comes from an explicit
``numpy.random.Generator``. Values are converted to integer ADC codes so that
telemetry bit errors can act on the codes, as they do on a radio link.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cevkf.core.types import FloatArray


@dataclass(frozen=True)
class Adc:
    """An ADC: ``bits`` over ``[low, high]``; codes ``0 .. 2**bits - 1``."""

    low: float
    high: float
    bits: int = 12

    @property
    def lsb(self) -> float:
        """Value of one code step."""
        return float((self.high - self.low) / (2**self.bits))

    def to_codes(self, values: FloatArray) -> np.ndarray:
        """Saturate and quantise (mid-tread) to integer codes."""
        codes = np.round((values - self.low) / self.lsb)
        out: np.ndarray = np.clip(codes, 0, 2**self.bits - 1).astype(np.int64)
        return out

    def to_values(self, codes: np.ndarray) -> FloatArray:
        """Physical values of codes."""
        return self.low + codes.astype(float) * self.lsb

    def saturated(self, codes: np.ndarray) -> np.ndarray:
        """Mask of codes at either rail (a saturated or clipped sample)."""
        mask: np.ndarray = (codes == 0) | (codes == 2**self.bits - 1)
        return mask


def white_noise_sigma(noise_density_per_rthz: float, rate_hz: float) -> float:
    """One-sample standard deviation of white noise of density ``ND`` sampled at ``rate``.

    ``sigma = ND sqrt(rate / 2)``: the noise in the Nyquist band of an
    anti-aliased sampler.
    """
    return float(noise_density_per_rthz * np.sqrt(rate_hz / 2.0))


def bias_random_walk(t_s: FloatArray, walk_per_rts: float, rng: np.random.Generator) -> FloatArray:
    """A random walk ``b(t)`` with ``Var[b(t) - b(0)] = walk^2 t``, zero at the first sample."""
    if walk_per_rts == 0.0 or t_s.shape[0] == 0:
        return np.zeros_like(t_s)
    dt = np.diff(t_s, prepend=t_s[0])
    return np.cumsum(rng.normal(0.0, 1.0, t_s.shape[0]) * walk_per_rts * np.sqrt(dt))


def first_order_lag(t_s: FloatArray, x: FloatArray, tau_s: float) -> FloatArray:
    """Output of ``tau dy/dt + y = x`` sampled at ``t_s`` (input held between samples).

    Starts in equilibrium with the first input. ``tau_s = 0`` returns ``x``.
    """
    if tau_s <= 0.0 or x.shape[0] == 0:
        return x.copy()
    dt = np.diff(t_s, prepend=t_s[0])
    gain = 1.0 - np.exp(-dt / tau_s)
    if x.shape[0] > 2 and np.allclose(gain[1:], gain[1]):
        # Uniform sampling: y[k] = y[k-1] + g (x[k-1] - y[k-1]) as one IIR filter.
        from scipy.signal import lfilter, lfilter_zi

        b = np.array([0.0, gain[1]])
        a = np.array([1.0, -(1.0 - gain[1])])
        y, _ = lfilter(b, a, x, zi=lfilter_zi(b, a) * x[0])
        return np.asarray(y, dtype=float)
    y = np.empty_like(x)
    y[0] = x[0]
    for k in range(1, x.shape[0]):
        y[k] = y[k - 1] + gain[k] * (x[k - 1] - y[k - 1])
    return y


def measure(
    true_values: FloatArray,
    t_s: FloatArray,
    *,
    scale: float,
    bias: float,
    noise_sigma: float,
    adc: Adc,
    rng: np.random.Generator,
    bias_walk_per_rts: float = 0.0,
    extra: FloatArray | None = None,
) -> np.ndarray:
    """One channel: ``scale * true + bias + walk(t) + extra + noise``, to ADC codes.

    Parameters
    ----------
    true_values, t_s : ndarray
        Truth at the channel's own sample instants.
    scale, bias : float
        Constant scale factor and bias of this unit.
    noise_sigma : float
        White-noise standard deviation per sample.
    adc : Adc
        Range and resolution; values beyond it saturate (clip).
    rng : numpy.random.Generator
        Source of the noise and walk.
    bias_walk_per_rts : float
        Bias random walk density.
    extra : ndarray, optional
        Additive systematic error (e.g. acceleration sensitivity).
    """
    y = scale * true_values + bias
    y = y + bias_random_walk(t_s, bias_walk_per_rts, rng)
    if extra is not None:
        y = y + extra
    y = y + rng.normal(0.0, noise_sigma, true_values.shape[0])
    return adc.to_codes(y)
