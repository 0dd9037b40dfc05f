"""The in-memory shot: what a simulator produces and a reader returns, alike.

Values are held in SI units and radians (pressures in Pa, accelerations in
m/s^2, rates in rad/s, magnetic field in microtesla); files may use degrees,
and the reader and writer convert at that edge. Every channel carries its own
timestamps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from cevkf.core.types import FloatArray
from cevkf.layouts import TapLayout

# A sample beyond a rail by at most this many ADC steps is at the rail (saturated);
# further out it is bad data. Without a known resolution, this fraction of the
# range stands in (about 4 LSB of a 12-bit converter).
RANGE_TOLERANCE_LSB = 3.0
RANGE_TOLERANCE_OF_SPAN = 1e-3

# kind -> (unit in memory, unit in files, factor file -> memory, column suffix in files)
CHANNEL_KINDS: dict[str, tuple[str, str, float, str]] = {
    "pressure": ("Pa", "Pa", 1.0, "_pa"),
    "blind_pressure": ("Pa", "Pa", 1.0, "_pa"),
    "accel": ("m/s^2", "m/s^2", 1.0, "_m_s2"),
    "gyro": ("rad/s", "deg/s", float(np.pi / 180.0), "_deg_s"),
    "mag": ("uT", "uT", 1.0, "_ut"),
}

# Beyond these magnitudes (in-memory units) no sensor of a shot reports a value: a
# sample there is bad data (a corrupted word) even on a channel without rails.
PHYSICAL_LIMIT: dict[str, float] = {
    "pressure": 1e9,  # Pa: 10 kbar
    "blind_pressure": 1e9,
    "accel": 1e7,  # m/s^2: a million g
    "gyro": 1e5,  # rad/s
    "mag": 1e5,  # uT: 0.1 T
}


@dataclass(frozen=True)
class Channel:
    """One telemetry channel.

    Attributes
    ----------
    name : str
        Channel name (tap id for pressure taps, ``ax``, ``gy``, ``mz``, ``blind``).
    kind : str
        One of :data:`CHANNEL_KINDS`.
    t_s : ndarray
        Sample instants, strictly increasing (s since muzzle exit).
    values : ndarray
        Samples in the in-memory unit of the kind (SI, rad/s).
    axis : str or None
        ``x``, ``y`` or ``z`` for inertial sensors.
    tap : str or None
        Tap id for pressure channels.
    range_lo, range_hi : float
        Sensor range (in-memory unit): the rails, the lowest and highest value
        the sensor can report.
    table : str
        Table (file) the channel is stored in.
    resolution : float
        One ADC step (LSB, in-memory unit); NaN when unknown, and then
        :data:`RANGE_TOLERANCE_OF_SPAN` of the range stands in for a few LSB.

    Samples are **saturated** when at a rail (within :data:`RANGE_TOLERANCE_LSB`
    LSB of it, on either side: the sensor clipped) and **out of range** when
    beyond a rail by more than that, or beyond :data:`PHYSICAL_LIMIT` on any
    channel: a sensor cannot report such a value, so it is bad data (a
    corrupted word, a wrong unit), counted and warned about.
    Both are unusable for estimation.
    """

    name: str
    kind: str
    t_s: FloatArray
    values: FloatArray
    axis: str | None = None
    tap: str | None = None
    range_lo: float = -np.inf
    range_hi: float = np.inf
    table: str = "telemetry"
    resolution: float = float("nan")

    @property
    def unit(self) -> str:
        """In-memory unit."""
        return CHANNEL_KINDS[self.kind][0]

    @property
    def rate_hz(self) -> float:
        """Median sample rate."""
        if self.t_s.shape[0] < 2:
            return float("nan")
        return float(1.0 / np.median(np.diff(self.t_s)))

    @property
    def range_tolerance(self) -> float:
        """How far beyond a rail a sample may lie and still count as at the rail."""
        if np.isfinite(self.resolution) and self.resolution > 0:
            return RANGE_TOLERANCE_LSB * float(self.resolution)
        span = self.range_hi - self.range_lo
        return RANGE_TOLERANCE_OF_SPAN * float(span) if np.isfinite(span) else 0.0

    def _rail_eps(self) -> float:
        span = self.range_hi - self.range_lo
        # Rounding of the conversion to physical units may leave a rail sample a hair inside.
        return 1e-9 * float(span) if np.isfinite(span) else 0.0

    def saturated(self) -> np.ndarray:
        """Samples at a rail of the sensor's range (clipped), within a few LSB."""
        tol, eps = self.range_tolerance, self._rail_eps()
        v = self.values
        low = (v <= self.range_lo + eps) & (v >= self.range_lo - tol)
        high = (v >= self.range_hi - eps) & (v <= self.range_hi + tol)
        out: np.ndarray = low | high
        return out

    def out_of_range(self) -> np.ndarray:
        """Samples beyond the sensor's range by more than a few LSB: bad data."""
        tol = self.range_tolerance
        out: np.ndarray = (
            (self.values < self.range_lo - tol)
            | (self.values > self.range_hi + tol)
            | (np.abs(self.values) > PHYSICAL_LIMIT.get(self.kind, np.inf))
        )
        return out

    def unusable(self) -> np.ndarray:
        """Samples an estimator must not use: saturated or out of range."""
        out: np.ndarray = self.saturated() | self.out_of_range()
        return out


# The Kulite XCEL-100's typical combined non-linearity, hysteresis and repeatability
# (0.1 % FSO), assumed for a shot that does not give its transducers' figure.
DEFAULT_STATIC_ERROR_FSO = 1e-3


@dataclass(frozen=True)
class Calibration:
    """A priori transducer calibration: per-tap scale and bias with one-sigma uncertainty.

    ``static_error_pa`` is each transducer's data-sheet static error bound
    ``±E`` (combined non-linearity, hysteresis and repeatability, Pa): a fixed
    error curve that the in-flight calibration absorbs into a local line (see
    :mod:`cevkf.core.staticerror`). ``None`` means the default,
    :data:`DEFAULT_STATIC_ERROR_FSO` of each tap's full scale.
    """

    scale: FloatArray
    scale_sigma: FloatArray
    bias_pa: FloatArray
    bias_sigma_pa: FloatArray
    static_error_pa: FloatArray | None = None

    def static_error_bounds(self, full_scale_pa: FloatArray) -> FloatArray:
        """The static error bound of every tap (Pa), the default where not given."""
        if self.static_error_pa is not None:
            return np.asarray(self.static_error_pa, dtype=float)
        out: FloatArray = DEFAULT_STATIC_ERROR_FSO * np.asarray(full_scale_pa, dtype=float)
        return out


@dataclass(frozen=True)
class RadarTrack:
    """Radar position and velocity in the range frame (x downrange, y up, z drift)."""

    t_s: FloatArray
    position_m: FloatArray  # (n, 3)
    velocity_m_s: FloatArray  # (n, 3)
    position_sigma_m: float = float("nan")
    velocity_sigma_m_s: float = float("nan")


@dataclass(frozen=True)
class Truth:
    """Known truth of a simulated shot: the full table plus the estimation targets."""

    table: pd.DataFrame  # file units (degrees), one row per instant

    @property
    def t_s(self) -> FloatArray:
        """Instants (s)."""
        return self.table["t_s"].to_numpy(dtype=float)

    @property
    def mach(self) -> FloatArray:
        """Mach number."""
        return self.table["mach"].to_numpy(dtype=float)

    @property
    def alpha_rad(self) -> FloatArray:
        """Angle of attack (rad)."""
        out: FloatArray = np.radians(self.table["alpha_deg"].to_numpy(dtype=float))
        return out

    @property
    def beta_rad(self) -> FloatArray:
        """Sideslip (rad)."""
        out: FloatArray = np.radians(self.table["beta_deg"].to_numpy(dtype=float))
        return out


@dataclass(frozen=True)
class TapTruth:
    """True per-tap scale factor and bias of a simulated shot."""

    tap_ids: tuple[str, ...]
    scale: FloatArray
    bias_pa: FloatArray


@dataclass(frozen=True)
class ShotMetadata:
    """Everything about a shot that is not a sample."""

    shot_id: str
    source: str  # "simulated" or "recorded"
    layout: TapLayout
    calibration: Calibration
    vehicle: dict[str, Any]
    launch: dict[str, Any]
    atmosphere: dict[str, Any]
    telemetry: dict[str, Any] = field(default_factory=dict)
    magnetic_field: dict[str, Any] = field(default_factory=dict)
    simulation: dict[str, Any] = field(default_factory=dict)
    notes: str = ""


@dataclass(frozen=True)
class Shot:
    """A shot: metadata, channels with their own timestamps, radar, and truth if simulated."""

    meta: ShotMetadata
    channels: dict[str, Channel]
    radar: RadarTrack | None = None
    truth: Truth | None = None
    truth_taps: TapTruth | None = None
    read_notes: tuple[str, ...] = ()  # what the reader noticed but could not call an error

    def pressure_channels(self) -> list[Channel]:
        """Tap channels in layout order."""
        return [self.channels[t] for t in self.meta.layout.tap_ids if t in self.channels]

    def channels_of(self, kind: str) -> list[Channel]:
        """All channels of a kind, in their stored order."""
        return [c for c in self.channels.values() if c.kind == kind]

    @property
    def time_span_s(self) -> tuple[float, float]:
        """First and last sample instant over all channels."""
        lo = min(float(c.t_s[0]) for c in self.channels.values() if c.t_s.size)
        hi = max(float(c.t_s[-1]) for c in self.channels.values() if c.t_s.size)
        return lo, hi
