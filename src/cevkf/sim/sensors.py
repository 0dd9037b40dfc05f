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
        values: FloatArray = self.low + codes.astype(float) * self.lsb
        return values

    def saturated(self, codes: np.ndarray) -> np.ndarray:
        """Mask of codes at either rail (a saturated or clipped sample)."""
        mask: np.ndarray = (codes == 0) | (codes == 2**self.bits - 1)
        return mask


# Legendre degrees of the static-error curve: from 2 (orthogonal to a straight line over
# the calibrated range, so the curve is a deviation from the best-fit straight line) to 5.
STATIC_ERROR_DEGREES = (2, 3, 4, 5)


@dataclass(frozen=True)
class StaticErrorCurve:
    """A transducer's fixed static error: a smooth function of the pressure it reads.

    ``e(p) = sum_k c_k P_k(x)``, ``x = 2 p / full_scale - 1``, with Legendre
    polynomials ``P_k`` of degrees :data:`STATIC_ERROR_DEGREES`. Degrees 0 and 1 are
    absent, so the least-squares straight line through ``e`` over ``[0, full_scale]``
    is zero: ``e`` is the deviation from the best-fit straight line (BFSL) that a
    data sheet's combined non-linearity, hysteresis and repeatability figure bounds.

    Attributes
    ----------
    full_scale_pa : float
        Calibrated range ``[0, full_scale_pa]`` (Pa).
    coefficients_pa : ndarray, shape (len(STATIC_ERROR_DEGREES),)
        ``c_k`` (Pa) for the degrees of :data:`STATIC_ERROR_DEGREES`.
    """

    full_scale_pa: float
    coefficients_pa: FloatArray

    def __call__(self, p_pa: FloatArray) -> FloatArray:
        """Static error (Pa) at pressures ``p_pa`` (Pa)."""
        c = np.zeros(max(STATIC_ERROR_DEGREES) + 1)
        c[list(STATIC_ERROR_DEGREES)] = self.coefficients_pa
        x = 2.0 * np.asarray(p_pa, dtype=float) / self.full_scale_pa - 1.0
        out: FloatArray = np.asarray(np.polynomial.legendre.legval(x, c), dtype=float)
        return out


def draw_static_error(
    full_scale_pa: float, bound_pct_fso: float, rng: np.random.Generator
) -> StaticErrorCurve:
    """One transducer's static-error curve, drawn once per shot.

    Shape: coefficients ``c_k ~ N(0, 1) / k`` (smoother terms dominate). Size: the
    peak ``max |e|`` over ``[0, full_scale]`` is ``u * bound``, ``u ~ U(0.5, 1)``, with
    ``bound = bound_pct_fso / 100 * full_scale``, so every curve stays within the
    data sheet's typical band and none is negligible.

    Parameters
    ----------
    full_scale_pa : float
        Full-scale pressure (Pa); the data sheet's FSO corresponds to it.
    bound_pct_fso : float
        Combined non-linearity, hysteresis and repeatability (% FSO).
    rng : numpy.random.Generator
        Source of the shape (4 normals) and the size (1 uniform), in that order.
    """
    degrees = np.asarray(STATIC_ERROR_DEGREES, dtype=float)
    shape = rng.standard_normal(degrees.shape[0]) / degrees
    size = rng.uniform(0.5, 1.0)
    unit = StaticErrorCurve(full_scale_pa, shape)
    grid = np.linspace(0.0, full_scale_pa, 2001)
    peak = float(np.max(np.abs(unit(grid))))
    bound = bound_pct_fso / 100.0 * full_scale_pa
    return StaticErrorCurve(full_scale_pa, shape * (size * bound / peak))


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
