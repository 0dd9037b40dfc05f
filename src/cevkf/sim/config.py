"""Simulation configuration: vehicle, aerodynamics, launch, sensors, telemetry.

Every field carries its unit in its name. Defaults describe the 120 mm
CEV-TM model flown from a gun at a proving ground and reproduce the ranges of
BRIEF s.7 (see ``docs/simulator.md``). A TOML file overrides any subset:

    [launch]
    mach = 2.8
    [gyro]
    range_deg_s = 2000.0

Unknown sections or keys, and values of the wrong type, are errors that name
the file and the key.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from cevkf.errors import InputError, is_number

# A radial CG offset (2.8 % of the diameter, body +z) that trims the 120 mm model at the
# CEV-PTM design trim angles, aT = 21.46 deg at Mach 2.5 and 12.21 deg at Mach 0.7
# (thesis line 1231). An option (``vehicle.cg_offset_z_m``), not the default: the flown
# article had no mass offset (thesis line 467).
DESIGN_TRIM_CG_OFFSET_Z_M = 2.83e-3


@dataclass(frozen=True)
class VehicleConfig:
    """Mass properties and geometry of the flight model."""

    name: str = "CEV-TM 120 mm scale capsule"
    mass_kg: float = 1.3
    diameter_m: float = 0.1016
    ix_kg_m2: float = 1.75e-3
    it_kg_m2: float = 1.27e-3
    # Radial centre-of-gravity offset (body z) from the axis; a non-zero offset trims the
    # capsule. The flown article had none (thesis line 467), so neither has the default;
    # DESIGN_TRIM_CG_OFFSET_Z_M reproduces the CEV-PTM design trim angles.
    cg_offset_z_m: float = 0.0
    imu_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class AeroConfig:
    """Capsule aerodynamics, tabulated over Mach and interpolated monotonically (PCHIP).

    ``CA = CA0(M) (1 - ca_alpha2_per_rad2 aT^2)``; normal force ``CN = CN_alpha aT``;
    pitching moment ``Cm = Cm_alpha(M) aT`` about the axis point at the CG
    station; pitch damping ``Cmq + Cm_alphadot`` per unit ``q d / 2V``
    (positive: dynamically unstable); roll damping ``Clp`` per unit ``p d / 2V``.
    """

    mach: tuple[float, ...] = (0.1, 0.5, 0.7, 0.9, 1.0, 1.2, 1.5, 2.0, 2.5, 3.0, 4.0)
    ca0: tuple[float, ...] = (0.95, 0.98, 1.00, 1.08, 1.18, 1.33, 1.42, 1.47, 1.47, 1.46, 1.45)
    ca_alpha2_per_rad2: float = 0.6
    cn_alpha_per_rad: tuple[float, ...] = (0.20,) * 11
    cm_alpha_per_rad: tuple[float, ...] = (
        -0.130,
        -0.128,
        -0.127,
        -0.125,
        -0.122,
        -0.116,
        -0.110,
        -0.104,
        -0.100,
        -0.098,
        -0.095,
    )
    cmq_per_rad: tuple[float, ...] = (
        0.10,
        0.10,
        0.10,
        0.11,
        0.12,
        0.11,
        0.08,
        0.0,
        -0.04,
        -0.05,
        -0.05,
    )
    clp_per_rad: float = -0.005


def static_moment_only(cm_alpha_per_rad: float = 0.0) -> AeroConfig:
    """Aerodynamics reduced to a constant static pitching moment (or to nothing).

    No drag, normal force or damping: the vehicle keeps its speed and direction,
    which is what the integrator checks (conservation laws, the vacuum
    parabola, the linear pitch frequency) need.
    """
    n = 3
    return AeroConfig(
        mach=(0.5, 1.5, 3.0),
        ca0=(0.0,) * n,
        ca_alpha2_per_rad2=0.0,
        cn_alpha_per_rad=(0.0,) * n,
        cm_alpha_per_rad=(cm_alpha_per_rad,) * n,
        cmq_per_rad=(0.0,) * n,
        clp_per_rad=0.0,
    )


@dataclass(frozen=True)
class LaunchConfig:
    """Conditions at muzzle exit (t = 0): nominal values and the tip-off at sabot discard.

    The flown launch (:func:`cevkf.sim.simulate.flown_launch`) adds to the nominal
    total angle of attack, taken as the vector ``aT (cos clock, sin clock)`` of the
    cross-flow, a tip-off angle of magnitude ``N(tip_off_angle_deg,
    tip_off_angle_sigma_deg)`` (folded at zero) in a uniformly random direction, and to
    the nominal transverse rates ``(q, r)`` a tip-off rate of magnitude
    ``N(tip_off_rate_deg_s, tip_off_rate_sigma_deg_s)`` in another uniformly random
    direction; the spin gets ``N(0, roll_rate_sigma_deg_s)``. The magnitudes belong to
    the launch package (sabot discard), the directions do not: the package spins. All
    tip-off values zero: the nominal launch, the same flight for every seed.
    """

    mach: float = 2.7
    elevation_deg: float = 8.0
    # Firing azimuth from true north (orients the range frame for the magnetometers).
    azimuth_deg: float = 45.0
    altitude_m: float = 100.0
    alpha_t_deg: float = 0.0
    wind_clock_deg: float = 0.0
    roll_rate_deg_s: float = 1200.0
    pitch_rate_deg_s: float = 0.0
    yaw_rate_deg_s: float = 0.0
    wind_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tip_off_angle_deg: float = 5.0
    tip_off_angle_sigma_deg: float = 1.5
    tip_off_rate_deg_s: float = 650.0
    tip_off_rate_sigma_deg_s: float = 200.0
    roll_rate_sigma_deg_s: float = 50.0


@dataclass(frozen=True)
class AtmosphereConfig:
    """Standard atmosphere (with a temperature offset) or a sounding file."""

    model: str = "standard"
    delta_t_k: float = 0.0
    sounding: str = ""


@dataclass(frozen=True)
class PressureSensorConfig:
    """Pressure transducers (Kulite XCEL-100; BRIEF s.4, thesis figure 4.2).

    ``static_error`` on (default): each transducer's combined non-linearity,
    hysteresis and repeatability (``static_error_pct_fso``, the data sheet's
    +-0.1 % FSO typical) is a fixed smooth curve of pressure drawn once per shot,
    and the white noise per sample is the transducer bridge and amplifier floor
    ``noise_density_pa_per_rthz`` (quantisation is the ADC's own). Off: no curve,
    and white noise of the layout's ``noise_sigma_pa`` per sample (the
    estimators' assumption). See ``docs/simulator.md`` for the numbers.

    ``model_error_pct_cp_max``: the size of the ``perturbed`` pressure truth's
    random departure from the table (its largest ``|dCp|`` in % of ``Cp_max``;
    :mod:`cevkf.sim.departure`).
    """

    scale_sigma: float = 0.01
    bias_sigma_pa: float = 6895.0
    bits: int = 12
    lag_s: float = 0.0
    accel_sensitivity_pct_fs_per_g: float = 1.0e-4
    blind: bool = True
    static_error: bool = True
    static_error_pct_fso: float = 0.1
    noise_density_pa_per_rthz: float = 0.136
    model_error_pct_cp_max: float = 2.0


@dataclass(frozen=True)
class SensorErrors:
    """Error parameters of one triad in the sensor's own unit (what the simulator uses)."""

    noise_density_per_rthz: float
    bias_sigma: float
    scale_sigma: float
    bias_walk_per_rts: float
    range: float
    bits: int


@dataclass(frozen=True)
class AccelerometerConfig:
    """Accelerometer triad (high-g MEMS)."""

    noise_density_m_s2_per_rthz: float = 0.05
    bias_sigma_m_s2: float = 2.0
    scale_sigma: float = 0.005
    bias_walk_m_s2_per_rts: float = 0.0
    range_m_s2: float = 4900.0
    bits: int = 12

    def errors(self) -> SensorErrors:
        """Unit-free view for the simulator."""
        return SensorErrors(
            self.noise_density_m_s2_per_rthz,
            self.bias_sigma_m_s2,
            self.scale_sigma,
            self.bias_walk_m_s2_per_rts,
            self.range_m_s2,
            self.bits,
        )


@dataclass(frozen=True)
class GyroConfig:
    """Rate-gyro triad; clips at ``range_deg_s`` as on the thesis's flight (thesis line 343).

    The default range, 1500 deg/s, lies below the +-2000 deg/s axis of the thesis's
    figure 3.4, which holds the clipped spans bridged by parabolas (their vertices
    overshoot the rail), so its rail was lower; with the default tip-off, a third of
    the shots clip (``python tools/shot_stats.py``).
    """

    noise_density_deg_s_per_rthz: float = 0.05
    bias_sigma_deg_s: float = 2.0
    scale_sigma: float = 0.005
    bias_walk_deg_s_per_rts: float = 0.05
    range_deg_s: float = 1500.0
    bits: int = 12

    def errors(self) -> SensorErrors:
        """Unit-free view for the simulator."""
        return SensorErrors(
            self.noise_density_deg_s_per_rthz,
            self.bias_sigma_deg_s,
            self.scale_sigma,
            self.bias_walk_deg_s_per_rts,
            self.range_deg_s,
            self.bits,
        )


@dataclass(frozen=True)
class MagnetometerConfig:
    """Magnetometer triad (Honeywell AMR class)."""

    noise_density_ut_per_rthz: float = 0.05
    bias_sigma_ut: float = 1.0
    scale_sigma: float = 0.01
    bias_walk_ut_per_rts: float = 0.0
    range_ut: float = 200.0
    bits: int = 12

    def errors(self) -> SensorErrors:
        """Unit-free view for the simulator."""
        return SensorErrors(
            self.noise_density_ut_per_rthz,
            self.bias_sigma_ut,
            self.scale_sigma,
            self.bias_walk_ut_per_rts,
            self.range_ut,
            self.bits,
        )


@dataclass(frozen=True)
class MagneticFieldConfig:
    """Earth's field at the range."""

    field_ut: float = 50.0
    inclination_deg: float = 60.0
    declination_deg: float = 10.0


@dataclass(frozen=True)
class RadarConfig:
    """Tracking radar (range frame: x downrange, y up, z drift)."""

    rate_hz: float = 20.0
    position_sigma_m: float = 0.5
    velocity_sigma_m_s: float = 0.2
    start_s: float = 0.05


@dataclass(frozen=True)
class TelemetryConfig:
    """PCM minor-frame timing, record window and link impairments."""

    frame_rate_hz: float = 11500.0
    supercom_channel: str = "ax"
    supercom_factor: int = 6
    # 0.2 s after muzzle exit: the thesis's records (its clock 0.3-0.8 s) match a flight
    # clock 0.1 s earlier (docs/simulator.md, "Record window").
    record_start_s: float = 0.2
    duration_s: float = 0.5
    dropout_rate_per_s: float = 0.0
    dropout_mean_frames: float = 20.0
    bit_error_probability: float = 0.0


@dataclass(frozen=True)
class SimConfig:
    """Everything a simulated shot depends on, besides the layout and the seed."""

    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    aero: AeroConfig = field(default_factory=AeroConfig)
    launch: LaunchConfig = field(default_factory=LaunchConfig)
    atmosphere: AtmosphereConfig = field(default_factory=AtmosphereConfig)
    pressure: PressureSensorConfig = field(default_factory=PressureSensorConfig)
    accelerometer: AccelerometerConfig = field(default_factory=AccelerometerConfig)
    gyro: GyroConfig = field(default_factory=GyroConfig)
    magnetometer: MagnetometerConfig = field(default_factory=MagnetometerConfig)
    magnetic_field: MagneticFieldConfig = field(default_factory=MagneticFieldConfig)
    radar: RadarConfig = field(default_factory=RadarConfig)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)


T = TypeVar("T")


def _coerce(value: Any, target: Any, where: str, path: Path | None) -> Any:
    """Check/convert a TOML value to the dataclass field type."""
    origin = getattr(target, "__origin__", None)
    if target is float or target == "float":
        if not is_number(value):
            raise InputError(f"expected a number, got {value!r}", path=path, field=where)
        return float(value)
    if target is int or target == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"expected an integer, got {value!r}", path=path, field=where)
        return value
    if target is bool or target == "bool":
        if not isinstance(value, bool):
            raise InputError(f"expected true or false, got {value!r}", path=path, field=where)
        return value
    if target is str or target == "str":
        if not isinstance(value, str):
            raise InputError(f"expected a string, got {value!r}", path=path, field=where)
        return value
    if origin is tuple or (isinstance(target, str) and target.startswith("tuple")):
        if not isinstance(value, list):
            raise InputError(f"expected a list of numbers, got {value!r}", path=path, field=where)
        return tuple(_coerce(v, float, where, path) for v in value)
    raise TypeError(f"unsupported config type {target!r}")  # pragma: no cover


def _build(cls: type[T], table: dict[str, Any], section: str, path: Path | None, base: T) -> T:
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    updates = {}
    for key, value in table.items():
        if key not in fields:
            raise InputError(
                f"unknown key (known: {', '.join(fields)})", path=path, field=f"{section}.{key}"
            )
        updates[key] = _coerce(value, fields[key].type, f"{section}.{key}", path)
    return dataclasses.replace(base, **updates)  # type: ignore[type-var]


def config_from_dict(
    doc: dict[str, Any], path: Path | None = None, base: SimConfig | None = None
) -> SimConfig:
    """Override ``base`` (default: the documented defaults) with a parsed TOML document."""
    cfg = SimConfig() if base is None else base
    sections = {f.name: f for f in dataclasses.fields(SimConfig)}
    updates: dict[str, Any] = {}
    for name, table in doc.items():
        if name not in sections:
            raise InputError(
                f"unknown section (known: {', '.join(sections)})", path=path, field=name
            )
        if not isinstance(table, dict):
            raise InputError("expected a table of keys", path=path, field=name)
        current = getattr(cfg, name)
        updates[name] = _build(type(current), table, name, path, current)
    return dataclasses.replace(cfg, **updates)


# (section, key) -> (lowest, highest, inclusive low, inclusive high); None: unbounded.
_BOUNDS: dict[tuple[str, str], tuple[float | None, float | None, bool, bool]] = {
    ("vehicle", "mass_kg"): (0.0, None, False, True),
    ("vehicle", "diameter_m"): (0.0, None, False, True),
    ("vehicle", "ix_kg_m2"): (0.0, None, False, True),
    ("vehicle", "it_kg_m2"): (0.0, None, False, True),
    ("aero", "ca_alpha2_per_rad2"): (0.0, None, True, True),
    ("launch", "mach"): (0.0, 10.0, False, True),
    ("launch", "elevation_deg"): (-90.0, 90.0, True, True),
    ("launch", "alpha_t_deg"): (0.0, 90.0, True, False),
    ("launch", "tip_off_angle_deg"): (0.0, 45.0, True, True),
    ("launch", "tip_off_angle_sigma_deg"): (0.0, 30.0, True, True),
    ("launch", "tip_off_rate_deg_s"): (0.0, None, True, True),
    ("launch", "tip_off_rate_sigma_deg_s"): (0.0, None, True, True),
    ("launch", "roll_rate_sigma_deg_s"): (0.0, None, True, True),
    ("atmosphere", "delta_t_k"): (-100.0, 100.0, True, True),
    ("pressure", "scale_sigma"): (0.0, 1.0, True, False),
    ("pressure", "bias_sigma_pa"): (0.0, None, True, True),
    ("pressure", "bits"): (1.0, 32.0, True, True),
    ("pressure", "lag_s"): (0.0, None, True, True),
    ("pressure", "accel_sensitivity_pct_fs_per_g"): (0.0, None, True, True),
    ("pressure", "static_error_pct_fso"): (0.0, 10.0, True, True),
    ("pressure", "noise_density_pa_per_rthz"): (0.0, None, True, True),
    ("pressure", "model_error_pct_cp_max"): (0.0, 50.0, True, True),
    ("magnetic_field", "field_ut"): (0.0, None, False, True),
    ("magnetic_field", "inclination_deg"): (-90.0, 90.0, True, True),
    ("radar", "rate_hz"): (0.0, None, False, True),
    ("radar", "position_sigma_m"): (0.0, None, True, True),
    ("radar", "velocity_sigma_m_s"): (0.0, None, True, True),
    ("radar", "start_s"): (0.0, None, True, True),
    ("telemetry", "frame_rate_hz"): (0.0, None, False, True),
    ("telemetry", "supercom_factor"): (1.0, None, True, True),
    ("telemetry", "record_start_s"): (0.0, None, True, True),
    ("telemetry", "duration_s"): (0.0, None, False, True),
    ("telemetry", "dropout_rate_per_s"): (0.0, None, True, True),
    ("telemetry", "dropout_mean_frames"): (1.0, None, True, True),
    ("telemetry", "bit_error_probability"): (0.0, 1.0, True, True),
}
for _sensor in ("accelerometer", "gyro", "magnetometer"):
    for _key, _lo in (("scale_sigma", 0.0), ("bits", 1.0)):
        _BOUNDS[(_sensor, _key)] = (_lo, 1.0 if _key == "scale_sigma" else 32.0, True, True)
_SENSOR_RANGES = {"accelerometer": "range_m_s2", "gyro": "range_deg_s", "magnetometer": "range_ut"}


def _describe(lo: float | None, hi: float | None, lo_in: bool, hi_in: bool) -> str:
    if hi is None:
        return f"{'>=' if lo_in else '>'} {lo:g}"
    if lo is None:  # pragma: no cover - every bound has a lower end today
        return f"{'<=' if hi_in else '<'} {hi:g}"
    return f"in {'[' if lo_in else '('}{lo:g}, {hi:g}{']' if hi_in else ')'}"


def validate_config(cfg: SimConfig, path: Path | None = None) -> SimConfig:
    """Refuse physically impossible values (a negative mass, a 500 K hot day, ...).

    Raises
    ------
    InputError
        Naming the file (when given) and the ``section.key``.
    """
    for (section, key), (lo, hi, lo_in, hi_in) in _BOUNDS.items():
        x = float(getattr(getattr(cfg, section), key))
        ok = (
            (lo is None or (x >= lo if lo_in else x > lo))
            and (hi is None or (x <= hi if hi_in else x < hi))
            and x == x
        )
        if not ok:
            raise InputError(
                f"must be {_describe(lo, hi, lo_in, hi_in)}, got {x:g}",
                path=path,
                field=f"{section}.{key}",
            )
    for sensor, key in _SENSOR_RANGES.items():
        spec = getattr(cfg, sensor)
        if not getattr(spec, key) > 0:
            raise InputError(
                f"must be positive, got {getattr(spec, key):g}", path=path, field=f"{sensor}.{key}"
            )
        for name in dataclasses.fields(spec):
            if name.name in ("bits", key):
                continue
            if float(getattr(spec, name.name)) < 0:
                raise InputError(
                    f"must be >= 0, got {getattr(spec, name.name):g}",
                    path=path,
                    field=f"{sensor}.{name.name}",
                )
    v = cfg.vehicle
    if not abs(v.cg_offset_z_m) < 0.5 * v.diameter_m:
        raise InputError(
            f"a CG offset of {v.cg_offset_z_m:g} m lies outside the {v.diameter_m:g} m body",
            path=path,
            field="vehicle.cg_offset_z_m",
        )
    a = cfg.aero
    n = len(a.mach)
    if (
        n < 2
        or any(m <= 0 for m in a.mach)
        or any(b <= c for c, b in zip(a.mach[:-1], a.mach[1:], strict=True))
    ):
        raise InputError(
            "must be at least two positive, strictly increasing Mach numbers",
            path=path,
            field="aero.mach",
        )
    for key in ("ca0", "cn_alpha_per_rad", "cm_alpha_per_rad", "cmq_per_rad"):
        if len(getattr(a, key)) != n:
            raise InputError(
                f"has {len(getattr(a, key))} values for the {n} Mach numbers of aero.mach",
                path=path,
                field=f"aero.{key}",
            )
    if cfg.atmosphere.model not in ("standard", "sounding"):
        raise InputError(
            f"unknown atmosphere model {cfg.atmosphere.model!r} (standard, sounding)",
            path=path,
            field="atmosphere.model",
        )
    return cfg


def load_config(path: str | Path | None) -> SimConfig:
    """Read a TOML configuration file over the defaults (``None``: defaults)."""
    if path is None:
        return SimConfig()
    p = Path(path)
    if not p.is_file():
        raise InputError("configuration file not found", path=p)
    try:
        doc = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML ({exc})", path=p) from None
    return validate_config(config_from_dict(doc, p), p)


def config_to_dict(cfg: SimConfig) -> dict[str, Any]:
    """Plain nested dict (JSON/TOML friendly) of a configuration."""
    return dataclasses.asdict(cfg)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")  # pragma: no cover


def config_to_toml(cfg: SimConfig) -> str:
    """The configuration as a TOML document that :func:`load_config` reads back."""
    lines = ["# cevkf simulation configuration (units in the key names)"]
    for section, table in config_to_dict(cfg).items():
        lines.append(f"\n[{section}]")
        for key, value in table.items():
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"
