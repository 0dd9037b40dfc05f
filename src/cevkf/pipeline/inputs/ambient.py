"""Ambient conditions along a shot's flight: its metadata's atmosphere at the radar altitude.

Shared by the batch and sequential estimators so that both see the same
static pressure (eq. 5.6 needs it) and speed of sound (the IMU-aided model
turns airspeed into Mach with it); and the radar's Mach, its speed over that
speed of sound (the batch method's Mach prior, the check of every estimate's
Mach in :mod:`cevkf.pipeline.quality.radar_check`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cevkf.atmosphere import Ambient, AtmosphereModel, StandardAtmosphere, read_sounding
from cevkf.core.types import FloatArray
from cevkf.errors import InputError, is_number
from cevkf.shot.model import Shot
from cevkf.shot.schema import MAX_DELTA_T_K


def shot_atmosphere(shot: Shot, base: Path | None = None) -> AtmosphereModel:
    """The atmosphere model a shot's metadata names (standard by default)."""
    a = shot.meta.atmosphere
    model = a.get("model", "standard")
    if model == "sounding" and a.get("sounding"):
        p = Path(str(a["sounding"]))
        return read_sounding(p if p.is_absolute() or base is None else base / p)
    if model not in ("standard", "sounding"):
        raise InputError(
            f"unknown atmosphere model {model!r} (standard, sounding)", field="atmosphere.model"
        )
    dt = a.get("delta_t_k", 0.0)
    if not is_number(dt) or not abs(dt) <= MAX_DELTA_T_K:
        raise InputError(
            f"expected a temperature offset within +-{MAX_DELTA_T_K:g} K, got {dt!r}",
            field="atmosphere.delta_t_k",
        )
    return StandardAtmosphere(delta_t_k=float(dt))


def ambient_at(atmosphere: AtmosphereModel, h: FloatArray, alt0: float) -> Ambient:
    """Ambient conditions along the flight, or an input error naming the altitude."""
    try:
        return atmosphere.at(h)
    except ValueError as exc:
        raise InputError(
            f"the flight's altitudes ({float(np.min(h)):.0f} to {float(np.max(h)):.0f} m: launch "
            f"altitude {alt0:g} m plus radar height) are outside the atmosphere: {exc}",
            field="launch.altitude_m",
        ) from None


def flight_altitude(shot: Shot, t_s: FloatArray) -> FloatArray:
    """Altitude (m) at instants ``t_s``: launch altitude plus radar height (or the launch's)."""
    alt0 = float(shot.meta.launch.get("altitude_m", 0.0))
    if shot.radar is not None and shot.radar.t_s.shape[0] >= 2:
        out: FloatArray = alt0 + np.interp(t_s, shot.radar.t_s, shot.radar.position_m[:, 1])
        return out
    return np.full(np.shape(t_s), alt0)


def flight_ambient(shot: Shot, atmosphere: AtmosphereModel, t_s: FloatArray) -> Ambient:
    """Ambient conditions along the flight at instants ``t_s`` (see :func:`flight_altitude`)."""
    alt0 = float(shot.meta.launch.get("altitude_m", 0.0))
    return ambient_at(atmosphere, flight_altitude(shot, t_s), alt0)


def radar_fix_mach(shot: Shot, atmosphere: AtmosphereModel) -> tuple[FloatArray, FloatArray] | None:
    """Times (s) and Mach of the radar's fixes: speed over the local speed of sound.

    None without radar (or with fewer than two fixes). Radar speed is ground
    speed: with no wind estimate it is taken as the airspeed.
    """
    if shot.radar is None or shot.radar.t_s.shape[0] < 2:
        return None
    r = shot.radar
    speed = np.linalg.norm(r.velocity_m_s, axis=1)
    alt0 = float(shot.meta.launch.get("altitude_m", 0.0))
    a = np.asarray(ambient_at(atmosphere, alt0 + r.position_m[:, 1], alt0).a_m_s, dtype=float)
    return np.asarray(r.t_s, dtype=float), speed / a


def radar_mach(shot: Shot, atmosphere: AtmosphereModel, t: FloatArray) -> FloatArray | None:
    """Radar Mach (:func:`radar_fix_mach`) interpolated to instants ``t`` (None without radar)."""
    fixes = radar_fix_mach(shot, atmosphere)
    if fixes is None:
        return None
    from scipy.interpolate import PchipInterpolator

    return np.asarray(PchipInterpolator(*fixes, extrapolate=True)(t), dtype=float)
