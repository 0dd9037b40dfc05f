"""Ambient conditions at altitude: a standard atmosphere or the test-day sounding.

Both models answer :meth:`at` with an :class:`Ambient` of arrays, so that the
simulator and estimators cannot tell them apart. The standard atmosphere is
the ICAO 1993 model (identical to the U.S. Standard Atmosphere 1976 below
32 km) from the maintained ``ambiance`` package. A sounding file is a CSV with
columns ``altitude_m, p_pa, t_k``; pressure is interpolated log-linearly and
temperature linearly between levels (the hydrostatic profile of a layer of
constant lapse rate is close to both).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from cevkf.core.flow import GAMMA_AIR
from cevkf.core.types import FloatArray
from cevkf.errors import InputError
from cevkf.tables import read_csv_table

R_AIR = 287.05287  # J/(kg K), specific gas constant of dry air (ICAO)
SOUNDING_COLUMNS = ("altitude_m", "p_pa", "t_k")


@dataclass(frozen=True)
class Ambient:
    """Free-stream static conditions (arrays broadcast to the altitude's shape)."""

    p_pa: FloatArray
    t_k: FloatArray
    rho_kg_m3: FloatArray
    a_m_s: FloatArray
    gamma: FloatArray


class AtmosphereModel(Protocol):
    """Anything that gives ambient conditions at geometric altitude."""

    def at(self, altitude_m: ArrayLike) -> Ambient:
        """Ambient conditions at ``altitude_m`` (m above mean sea level)."""
        ...


def _ambient_from_pt(p: FloatArray, t: FloatArray, gamma: float) -> Ambient:
    g = np.full_like(p, gamma)
    return Ambient(p, t, p / (R_AIR * t), np.sqrt(gamma * R_AIR * t), g)


@dataclass(frozen=True)
class StandardAtmosphere:
    """ICAO standard atmosphere (via ``ambiance``), optionally offset in temperature.

    Attributes
    ----------
    delta_t_k : float
        Temperature offset from standard (K), as for a hot or cold day; the
        pressure profile is kept standard.
    gamma : float
        Ratio of specific heats.
    """

    delta_t_k: float = 0.0
    gamma: float = GAMMA_AIR

    def at(self, altitude_m: ArrayLike) -> Ambient:
        """Ambient conditions at ``altitude_m``; valid from -5 km to 81 km."""
        from ambiance import Atmosphere

        h = np.asarray(altitude_m, dtype=float)
        if np.any(~np.isfinite(h)) or np.any((h < -5000.0) | (h > 81000.0)):
            raise ValueError("standard atmosphere is defined from -5000 m to 81000 m")
        atm = Atmosphere(h.reshape(-1))
        p = np.asarray(atm.pressure, dtype=float).reshape(h.shape)
        t = np.asarray(atm.temperature, dtype=float).reshape(h.shape) + self.delta_t_k
        return _ambient_from_pt(p, t, self.gamma)


@dataclass(frozen=True)
class SoundingProfile:
    """Tabulated test-day profile (meteorological sounding).

    Attributes
    ----------
    altitude_m, p_pa, t_k : ndarray
        Levels (strictly increasing altitude), pressure and temperature.
    gamma : float
        Ratio of specific heats.
    """

    altitude_m: FloatArray
    p_pa: FloatArray
    t_k: FloatArray
    gamma: float = GAMMA_AIR

    def at(self, altitude_m: ArrayLike) -> Ambient:
        """Interpolated conditions; altitudes outside the sounding raise ``ValueError``."""
        h = np.asarray(altitude_m, dtype=float)
        lo, hi = self.altitude_m[0], self.altitude_m[-1]
        if np.any(~np.isfinite(h)) or np.any((h < lo) | (h > hi)):
            raise ValueError(f"altitude outside the sounding's [{lo:g}, {hi:g}] m")
        p = np.exp(np.interp(h, self.altitude_m, np.log(self.p_pa)))
        t = np.interp(h, self.altitude_m, self.t_k)
        return _ambient_from_pt(np.asarray(p, dtype=float), np.asarray(t, dtype=float), self.gamma)


def read_sounding(path: str | Path, gamma: float = GAMMA_AIR) -> SoundingProfile:
    """Read and validate a sounding CSV (``altitude_m, p_pa, t_k``)."""
    p = Path(path)
    df = read_csv_table(p, required=SOUNDING_COLUMNS, numeric=SOUNDING_COLUMNS, what="sounding")
    h = df["altitude_m"].to_numpy(dtype=float)
    steps = np.diff(h)
    if np.any(steps <= 0):
        i = int(np.flatnonzero(steps <= 0)[0]) + 2
        raise InputError("altitude must be strictly increasing", path=p, column="altitude_m", row=i)
    if h.shape[0] < 2:
        raise InputError("a sounding needs at least two levels", path=p, column="altitude_m")
    for col in ("p_pa", "t_k"):
        vals = df[col].to_numpy(dtype=float)
        if np.any(vals <= 0):
            i = int(np.flatnonzero(vals <= 0)[0]) + 1
            raise InputError(f"{col} must be positive", path=p, column=col, row=i)
    return SoundingProfile(
        h, df["p_pa"].to_numpy(dtype=float), df["t_k"].to_numpy(dtype=float), gamma
    )
