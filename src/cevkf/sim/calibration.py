"""Simulated static calibration records (thesis §4.2, figure 4.3): stepped pressures in a vessel.

The transducers are the ones the shot of the same seed flies: scale and bias
from the ``calibration`` stream and static-error curves from the
``static_error`` stream, drawn in the same order as
:func:`cevkf.sim.simulate.simulate_shot` draws them (taps in layout order,
then the blind transducer). The vessel's pressure steps from ambient to
``max_pa`` and back (``steps`` levels each way), dwelling ``dwell_s`` at each
and filling in between with a first-order time constant ``fill_tau_s``; a
reference gauge reads it with white noise ``reference_sigma_pa``. Every
transducer reads ``s p + b + e(p) + noise`` (the shot's white noise density at
the record's rate), quantised by the same 12-bit converter as in flight.

The record is a table ``t_s, p_ref_pa, <name>_pa ...`` (``docs/recorded.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from cevkf.core.types import FloatArray
from cevkf.layouts import TapLayout
from cevkf.sim.config import SimConfig
from cevkf.sim.sensors import Adc, draw_static_error, measure, white_noise_sigma
from cevkf.sim.simulate import _rng

# The thesis's vessel limit: "a maximum allowable pressure (supply air limitation) of
# 827,370 Pascals (120psi)".
VESSEL_MAX_PA = 827370.0


@dataclass(frozen=True)
class VesselProfile:
    """The stepped pressure of a static calibration."""

    ambient_pa: float = 101325.0
    max_pa: float = VESSEL_MAX_PA
    steps: int = 8
    dwell_s: float = 4.0
    fill_tau_s: float = 0.2
    rate_hz: float = 1000.0
    reference_sigma_pa: float = 20.0

    def levels(self) -> FloatArray:
        """Plateau pressures, up then down (Pa)."""
        up = self.ambient_pa + (self.max_pa - self.ambient_pa) * np.arange(self.steps + 1) / (
            self.steps
        )
        out: FloatArray = np.concatenate([up, up[-2::-1]])
        return out

    def pressure(self, t_s: FloatArray) -> FloatArray:
        """Vessel pressure (Pa) at instants ``t_s`` from 0."""
        lv = self.levels()
        k = np.minimum((t_s // self.dwell_s).astype(int), lv.shape[0] - 1)
        prev = lv[np.maximum(k - 1, 0)]
        since = t_s - k * self.dwell_s
        out: FloatArray = lv[k] + (prev - lv[k]) * np.exp(-since / self.fill_tau_s)
        return out


@dataclass(frozen=True)
class CalibrationRecord:
    """A simulated record and the truth behind it."""

    table: pd.DataFrame
    scale: dict[str, float]
    bias_pa: dict[str, float]
    static_error_coefficients_pa: dict[str, list[float]]
    white_sigma_pa: dict[str, float]
    lsb_pa: dict[str, float]
    full_scale_pa: dict[str, float]


def simulate_calibration(
    layout: TapLayout,
    cfg: SimConfig,
    seed: int,
    profile: VesselProfile | None = None,
) -> CalibrationRecord:
    """The static calibration record of the transducers of seed ``seed``'s shot."""
    prof = profile or VesselProfile()
    pc = cfg.pressure
    n = layout.n_taps
    cal_rng = _rng(seed, "calibration")
    scales = 1.0 + pc.scale_sigma * cal_rng.standard_normal(n)
    biases = pc.bias_sigma_pa * cal_rng.standard_normal(n)
    static_rng = _rng(seed, "static_error")
    names = list(layout.tap_ids)
    fss = [float(f) for f in layout.full_scale_pa]
    sc = [float(s) for s in scales]
    bs = [float(b) for b in biases]
    if pc.blind:
        names.append("blind")
        fss.append(float(np.max(layout.full_scale_pa)))
        sc.append(1.0)
        bs.append(float(pc.bias_sigma_pa * cal_rng.standard_normal()))
    duration = prof.dwell_s * prof.levels().shape[0]
    t = np.arange(round(duration * prof.rate_hz)) / prof.rate_hz
    p = prof.pressure(t)
    rec_rng = _rng(seed, "calibration_record")
    cols: dict[str, FloatArray] = {
        "t_s": t,
        "p_ref_pa": p + rec_rng.normal(0.0, prof.reference_sigma_pa, t.shape[0]),
    }
    coeffs: dict[str, list[float]] = {}
    white: dict[str, float] = {}
    lsb: dict[str, float] = {}
    for name, fs, s, b in zip(names, fss, sc, bs, strict=True):
        extra = None
        if pc.static_error:
            curve = draw_static_error(fs, pc.static_error_pct_fso, static_rng)
            coeffs[name] = [float(c) for c in curve.coefficients_pa]
            extra = curve(p)
            sigma = white_noise_sigma(pc.noise_density_pa_per_rthz, prof.rate_hz)
        else:
            coeffs[name] = []
            sigma = float(np.median(layout.noise_sigma_pa))
        adc = Adc(0.0, fs, pc.bits)
        codes = measure(p, t, scale=s, bias=b, noise_sigma=sigma, adc=adc, rng=rec_rng, extra=extra)
        cols[f"{name}_pa"] = adc.to_values(codes)
        white[name] = sigma
        lsb[name] = adc.lsb
    return CalibrationRecord(
        pd.DataFrame(cols),
        dict(zip(names, sc, strict=True)),
        dict(zip(names, bs, strict=True)),
        coeffs,
        white,
        lsb,
        dict(zip(names, fss, strict=True)),
    )
