"""Simulate a shot: 6-DOF flight, sensors, telemetry -> :class:`cevkf.shot.Shot`.

Deterministic by seed: every random quantity is drawn from its own stream
``default_rng(SeedSequence(seed, spawn_key=(stream,)))``, so that adding a
sensor does not change the others' noise, and one seed reproduces a shot bit
for bit.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cevkf import __version__
from cevkf.aerodb import bind, default_database
from cevkf.atmosphere import AtmosphereModel, StandardAtmosphere, read_sounding
from cevkf.core.rigid_body import euler_rate_derivative, quat_to_euler_321, ref_to_body
from cevkf.core.types import FloatArray
from cevkf.errors import InputError
from cevkf.layouts import TapLayout
from cevkf.pressure import (
    SHIFTED_TRUTH_KAPPA,
    NewtonianPressureModel,
    PressureModel,
    ShiftedPressureModel,
    fads_model,
    tap_pressures,
)
from cevkf.progress import NULL_TASK, Task
from cevkf.shot.model import Calibration, Channel, RadarTrack, Shot, ShotMetadata, TapTruth, Truth
from cevkf.sim.aero import AeroModel
from cevkf.sim.config import LaunchConfig, SimConfig, config_to_dict, validate_config
from cevkf.sim.departure import Departure, PerturbedPressureModel, draw_departure
from cevkf.sim.flight import FlightModel, Trajectory, fly, initial_state
from cevkf.sim.names import PRESSURE_TRUTHS
from cevkf.sim.sensors import (
    STATIC_ERROR_DEGREES,
    Adc,
    StaticErrorCurve,
    draw_static_error,
    first_order_lag,
    measure,
    white_noise_sigma,
)
from cevkf.sim.telemetry import (
    channel_times,
    dropped_frames,
    flip_bits,
    frame_layout,
    frame_times,
)

_STREAMS = {
    "calibration": 0,
    "pressure": 1,
    "accel": 2,
    "gyro": 3,
    "mag": 4,
    "radar": 5,
    "dropouts": 6,
    "bit_errors": 7,
    "imu_units": 8,
    "launch": 9,
    "static_error": 10,
    "calibration_record": 11,  # cevkf.sim.calibration: the vessel record's noise
    "model_error": 12,  # the perturbed pressure truth's random form
}


def _rng(seed: int, stream: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_STREAMS[stream],)))


def flown_launch(launch: LaunchConfig, seed: int) -> LaunchConfig:
    """The launch a shot flies: the nominal conditions plus the tip-off drawn from ``seed``.

    Five draws from the seed's own ``launch`` stream, always in this order: the
    tip-off angle's magnitude (normal, folded at zero) and direction (uniform), the
    tip-off rate's magnitude and direction, the spin's offset (normal). The angle is
    added to the vector ``aT (cos clock, sin clock)`` (deg), the rate to ``(q, r)``
    (deg/s). A quantity whose tip-off is zero keeps its nominal value exactly. The
    result has every tip-off set to zero: flying it again gives the same flight
    whatever the seed.

    Parameters
    ----------
    launch : LaunchConfig
        Nominal conditions at muzzle exit and the tip-off magnitudes and sigmas.
    seed : int
        The shot's seed.

    Returns
    -------
    LaunchConfig
        The conditions flown, with zero tip-off.
    """
    rng = _rng(seed, "launch")
    z_angle, u_angle, z_rate, u_rate, z_roll = (
        rng.standard_normal(),
        rng.random(),
        rng.standard_normal(),
        rng.random(),
        rng.standard_normal(),
    )
    at, clock = launch.alpha_t_deg, launch.wind_clock_deg
    if launch.tip_off_angle_deg > 0.0 or launch.tip_off_angle_sigma_deg > 0.0:
        size = abs(launch.tip_off_angle_deg + launch.tip_off_angle_sigma_deg * z_angle)
        c, d = np.radians(clock), 2.0 * np.pi * u_angle
        y = at * np.cos(c) + size * np.cos(d)
        w = at * np.sin(c) + size * np.sin(d)
        at = float(np.hypot(y, w))
        clock = float(np.degrees(np.arctan2(w, y)) % 360.0)
    q, r = launch.pitch_rate_deg_s, launch.yaw_rate_deg_s
    if launch.tip_off_rate_deg_s > 0.0 or launch.tip_off_rate_sigma_deg_s > 0.0:
        size = abs(launch.tip_off_rate_deg_s + launch.tip_off_rate_sigma_deg_s * z_rate)
        d = 2.0 * np.pi * u_rate
        q = float(q + size * np.cos(d))
        r = float(r + size * np.sin(d))
    p = launch.roll_rate_deg_s
    if launch.roll_rate_sigma_deg_s > 0.0:
        p = float(p + launch.roll_rate_sigma_deg_s * z_roll)
    return dataclasses.replace(
        launch,
        alpha_t_deg=at,
        wind_clock_deg=clock,
        roll_rate_deg_s=p,
        pitch_rate_deg_s=q,
        yaw_rate_deg_s=r,
        tip_off_angle_deg=0.0,
        tip_off_angle_sigma_deg=0.0,
        tip_off_rate_deg_s=0.0,
        tip_off_rate_sigma_deg_s=0.0,
        roll_rate_sigma_deg_s=0.0,
    )


def atmosphere_from_config(cfg: SimConfig, base_dir: Path | None = None) -> AtmosphereModel:
    """The atmosphere model a configuration names."""
    a = cfg.atmosphere
    if a.model == "standard":
        return StandardAtmosphere(delta_t_k=a.delta_t_k)
    if a.model == "sounding":
        if not a.sounding:
            raise InputError(
                "atmosphere.model = 'sounding' needs atmosphere.sounding = FILE",
                field="atmosphere.sounding",
            )
        p = Path(a.sounding)
        if not p.is_absolute() and base_dir is not None:
            p = base_dir / p
        return read_sounding(p)
    raise InputError(
        f"unknown atmosphere model {a.model!r} (standard, sounding)", field="atmosphere.model"
    )


def truth_pressure_model(
    kind: str, layout: TapLayout, departure: Departure | None = None
) -> PressureModel:
    """Where true tap pressures come from: ``table``, ``newtonian``, ``fads`` (default),
    ``shifted`` (Newtonian, stagnation point :data:`SHIFTED_TRUTH_KAPPA` further) or
    ``perturbed`` (the table plus ``departure``, a random form: :mod:`cevkf.sim.departure`)."""
    if kind == "table":
        return bind(default_database(), layout)
    if kind == "perturbed":
        if departure is None:
            raise ValueError("the perturbed truth needs its departure (draw_departure)")
        return PerturbedPressureModel(bind(default_database(), layout), departure)
    if kind == "newtonian":
        return NewtonianPressureModel(layout)
    if kind == "fads":
        return fads_model(layout)
    if kind == "shifted":
        return ShiftedPressureModel(NewtonianPressureModel(layout), SHIFTED_TRUTH_KAPPA)
    raise InputError(
        f"unknown pressure truth {kind!r} (choose from {', '.join(PRESSURE_TRUTHS)})",
        field="--pressure-truth",
    )


@dataclass(frozen=True)
class SimulationResult:
    """A simulated shot and the trajectory behind it."""

    shot: Shot
    trajectory: Trajectory


def simulate_trajectory(
    cfg: SimConfig, atmosphere: AtmosphereModel, t_end_s: float, seed: int = 0
) -> Trajectory:
    """Fly the configured vehicle from muzzle exit to ``t_end_s``.

    The launch flown is ``flown_launch(cfg.launch, seed)``: the flight of the shot
    ``simulate_shot(..., seed)`` (with zero tip-off sigmas, the nominal launch).

    Raises
    ------
    InputError
        The launch altitude is outside the atmosphere, or the flight leaves the
        tabulated atmosphere or reaches the ground before ``t_end_s`` (the
        configuration, not the program, is at fault).
    """
    aero = AeroModel.from_config(cfg.aero, cfg.vehicle)
    launch = flown_launch(cfg.launch, seed)
    h0 = launch.altitude_m
    try:
        model = FlightModel.from_config(cfg.vehicle, aero, launch, atmosphere)
        a0 = float(np.asarray(atmosphere.at(h0).a_m_s))
    except ValueError as exc:
        raise InputError(
            f"the atmosphere is needed from {h0 - 500:g} to {h0 + 6000:g} m around the launch "
            f"altitude {h0:g} m: {exc}",
            field="launch.altitude_m",
        ) from None
    y0 = initial_state(launch, launch.mach * a0)
    # Check before working: drag only shortens a flight, so the vacuum parabola down to
    # the ground event (500 m below the range) bounds its length from above.
    v_up = float(y0[4])
    g0 = model.gravity_m_s2
    drop = h0 - float(model.atmosphere.altitude_m[0]) - 1.0
    t_vacuum = (v_up + np.sqrt(v_up * v_up + 2.0 * g0 * max(drop, 0.0))) / g0
    if t_end_s > t_vacuum:
        raise InputError(
            f"the record would end at {t_end_s:.3f} s, but even in vacuum the flight reaches "
            f"the ground by {t_vacuum:.1f} s: shorten --duration / telemetry.duration_s or "
            "--start, or raise launch.elevation_deg",
            field="telemetry.duration_s",
        )
    try:
        return fly(model, y0, t_end_s)
    except ValueError as exc:  # the integrator left the tabulated atmosphere
        raise InputError(
            f"the flight climbs out of the tabulated atmosphere (launch altitude + 6000 m) "
            f"before {t_end_s:.3f} s ({exc}); lower launch.elevation_deg or shorten the record",
            field="launch.elevation_deg",
        ) from None
    except RuntimeError as exc:
        raise InputError(
            f"{exc}: the record must end before the flight does; shorten --duration / "
            "telemetry.duration_s or --start, or raise launch.elevation_deg",
            field="telemetry.duration_s",
        ) from None


def _truth_table(traj: Trajectory, t: FloatArray) -> dict[str, FloatArray]:
    d = traj.air_data(t)
    y = d["state"]
    euler = np.degrees(quat_to_euler_321(y[:, 6:10]))
    a, b = d["alpha_rad"], d["beta_rad"]
    sf = d["specific_force_body_m_s2"]
    return {
        "t_s": t,
        "mach": d["mach"],
        "alpha_deg": np.degrees(a),
        "beta_deg": np.degrees(b),
        "alpha_t_deg": np.degrees(
            np.arctan2(np.hypot(np.sin(b), np.sin(a) * np.cos(b)), np.cos(a) * np.cos(b))
        ),
        "phi_w_deg": np.degrees(np.arctan2(np.sin(a) * np.cos(b), np.sin(b))),
        "p_deg_s": np.degrees(y[:, 10]),
        "q_deg_s": np.degrees(y[:, 11]),
        "r_deg_s": np.degrees(y[:, 12]),
        "qw": y[:, 6],
        "qx": y[:, 7],
        "qy": y[:, 8],
        "qz": y[:, 9],
        "yaw_deg": euler[:, 0],
        "pitch_deg": euler[:, 1],
        "roll_deg": euler[:, 2],
        "x_m": y[:, 0],
        "y_m": y[:, 1],
        "z_m": y[:, 2],
        "vx_m_s": y[:, 3],
        "vy_m_s": y[:, 4],
        "vz_m_s": y[:, 5],
        "speed_m_s": d["speed_m_s"],
        "altitude_m": d["altitude_m"],
        "p_inf_pa": d["p_inf_pa"],
        "t_inf_k": d["t_inf_k"],
        "rho_kg_m3": d["rho_kg_m3"],
        "q_inf_pa": d["q_inf_pa"],
        "fx_m_s2": sf[:, 0],
        "fy_m_s2": sf[:, 1],
        "fz_m_s2": sf[:, 2],
    }


def _field_range_frame(cfg: SimConfig) -> FloatArray:
    """Earth's field (uT) in range axes (x downrange, y up, z drift = right of downrange)."""
    f = cfg.magnetic_field
    inc, dec = np.radians(f.inclination_deg), np.radians(f.declination_deg)
    b_ned = f.field_ut * np.array(
        [np.cos(inc) * np.cos(dec), np.cos(inc) * np.sin(dec), np.sin(inc)]
    )
    az = np.radians(cfg.launch.azimuth_deg)
    downrange = np.array([np.cos(az), np.sin(az), 0.0])
    right = np.array([-np.sin(az), np.cos(az), 0.0])
    up = np.array([0.0, 0.0, -1.0])
    return np.array([b_ned @ downrange, b_ned @ up, b_ned @ right])


def simulate_shot(
    layout: TapLayout,
    cfg: SimConfig,
    seed: int,
    *,
    pressure_truth: str = "fads",
    config_dir: Path | None = None,
    progress: Task | None = None,
) -> SimulationResult:
    """Simulate a shot with telemetry, radar and truth.

    Parameters
    ----------
    layout : TapLayout
        Tap layout (defines the pressure channels).
    cfg : SimConfig
        Vehicle, aerodynamics, launch, sensors and telemetry.
    seed : int
        Reproduces the shot bit for bit.
    pressure_truth : {"fads", "newtonian", "table", "shifted", "perturbed"}
        Model the true tap pressures come from (see ``docs/simulator.md``).
    config_dir : Path, optional
        Folder relative file names in the configuration (a sounding) are taken from.
    progress : Task, optional
        Advanced at each stage (flight, every channel, radar, truth): one unit each
        (see :mod:`cevkf.progress`).
    """
    task = NULL_TASK if progress is None else progress
    n_stages = 1 + layout.n_taps + (1 if cfg.pressure.blind else 0) + 9 + 2
    task.update(total=n_stages, completed=0)

    def say(msg: str, advance: float = 1.0) -> None:
        task.update(advance=advance, description=msg)

    if pressure_truth not in PRESSURE_TRUTHS:  # raises the named error before the flight
        truth_pressure_model(pressure_truth, layout)
    validate_config(cfg)
    departure = (
        draw_departure(cfg.pressure.model_error_pct_cp_max, _rng(seed, "model_error"))
        if pressure_truth == "perturbed"
        else None
    )
    tel = cfg.telemetry
    if tel.duration_s <= 0 or tel.frame_rate_hz <= 0:
        raise InputError(
            "telemetry duration and frame rate must be positive", field="telemetry.duration_s"
        )
    atmosphere = atmosphere_from_config(cfg, config_dir)
    t_frames = frame_times(tel)
    names = [*layout.tap_ids]
    if cfg.pressure.blind:
        names.append("blind")
    names += ["ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz"]
    fl = frame_layout(names, tel)
    t_end = float(t_frames[-1] + 1.0 / tel.frame_rate_hz)
    say(f"integrating the 6-DOF flight to {t_end:.3f} s", 0.0)
    traj = simulate_trajectory(cfg, atmosphere, max(t_end, cfg.radar.start_s), seed)
    say("flight integrated")
    lost = dropped_frames(t_frames.shape[0], tel, _rng(seed, "dropouts"))
    bit_rng = _rng(seed, "bit_errors")
    channels: dict[str, Channel] = {}

    def finish(
        name: str,
        kind: str,
        codes: np.ndarray,
        adc: Adc,
        factor: float,
        t: FloatArray,
        **extra: str,
    ) -> None:
        per_frame = len(fl.slots[name])
        keep = np.repeat(~lost, per_frame)
        codes, _ = flip_bits(codes, adc.bits, tel.bit_error_probability, bit_rng)
        table = "supercom" if name == fl.supercom else "telemetry"
        channels[name] = Channel(
            name,
            kind,
            t[keep],
            adc.to_values(codes[keep]) * factor,
            range_lo=adc.low * factor,
            range_hi=(adc.high - adc.lsb) * factor,
            table=table,
            resolution=adc.lsb * factor,
            **extra,  # type: ignore[arg-type]
        )
        say(f"sampled {name}")

    # --- pressure taps ---------------------------------------------------------------------
    pc = cfg.pressure
    cal_rng = _rng(seed, "calibration")
    scales = 1.0 + pc.scale_sigma * cal_rng.standard_normal(layout.n_taps)
    biases = pc.bias_sigma_pa * cal_rng.standard_normal(layout.n_taps)
    p_rng = _rng(seed, "pressure")
    static_rng = _rng(seed, "static_error")
    static_curves: dict[str, StaticErrorCurve] = {}
    white_sigmas: dict[str, float] = {}

    def transducer_errors(
        name: str, fs: float, p: FloatArray, t: FloatArray, layout_sigma_pa: float
    ) -> tuple[FloatArray, float]:
        """Additive errors other than scale and bias, and the white-noise sigma per sample."""
        d = traj.air_data(t)
        err = (
            pc.accel_sensitivity_pct_fs_per_g
            * 0.01
            * fs
            * (d["specific_force_body_m_s2"][:, 0] / 9.80665)
        )
        if not pc.static_error:
            white_sigmas[name] = layout_sigma_pa
            return err, layout_sigma_pa
        curve = draw_static_error(fs, pc.static_error_pct_fso, static_rng)
        static_curves[name] = curve
        rate = fl.frame_rate_hz * len(fl.slots[name])
        white_sigmas[name] = white_noise_sigma(pc.noise_density_pa_per_rthz, rate)
        return err + curve(p), white_sigmas[name]

    p_true_frames: dict[str, FloatArray] = {}
    sample_sigmas = np.empty(layout.n_taps)
    for j, tap in enumerate(layout.tap_ids):
        t = channel_times(fl, t_frames, tap)
        d = traj.air_data(t)
        # Each tap has its own sample instants: evaluate a one-tap model there.
        single = truth_pressure_model(pressure_truth, layout.subset([tap]), departure)
        p_true = tap_pressures(
            single, d["mach"], d["alpha_rad"], d["beta_rad"], d["p_inf_pa"]
        ).p_pa[:, 0]
        p_true_frames[tap] = p_true
        p_lag = first_order_lag(t, p_true, pc.lag_s)
        fs = float(layout.full_scale_pa[j])
        extra, sigma = transducer_errors(tap, fs, p_lag, t, float(layout.noise_sigma_pa[j]))
        adc = Adc(0.0, fs, pc.bits)
        codes = measure(
            p_lag,
            t,
            scale=float(scales[j]),
            bias=float(biases[j]),
            noise_sigma=sigma,
            adc=adc,
            rng=p_rng,
            extra=extra,
        )
        finish(tap, "pressure", codes, adc, 1.0, t, tap=tap)
        # What the shot declares: the white noise per sample with the ADC's quantisation
        # (uniform over one LSB), and the static error bound (0 when there is none).
        sample_sigmas[j] = float(np.hypot(sigma, adc.lsb / np.sqrt(12.0)))
    if pc.blind:
        t = channel_times(fl, t_frames, "blind")
        fs = float(np.max(layout.full_scale_pa))
        adc = Adc(0.0, fs, pc.bits)
        # A sealed port: reads its reference (ambient at launch) plus the errors.
        ref = np.full(t.shape[0], float(np.asarray(atmosphere.at(cfg.launch.altitude_m).p_pa)))
        extra, sigma = transducer_errors(
            "blind", fs, ref, t, float(np.median(layout.noise_sigma_pa))
        )
        codes = measure(
            ref,
            t,
            scale=1.0,
            bias=float(pc.bias_sigma_pa * cal_rng.standard_normal()),
            noise_sigma=sigma,
            adc=adc,
            rng=p_rng,
            extra=extra,
        )
        finish("blind", "blind_pressure", codes, adc, 1.0, t)

    # --- IMU -------------------------------------------------------------------------------
    unit_rng = _rng(seed, "imu_units")
    b_range = _field_range_frame(cfg)
    r_imu = np.asarray(cfg.vehicle.imu_position_m, dtype=float)
    sensors = (
        ("a", "accel", cfg.accelerometer.errors(), 1.0, "accel"),
        ("g", "gyro", cfg.gyro.errors(), np.pi / 180.0, "gyro"),
        ("m", "mag", cfg.magnetometer.errors(), 1.0, "mag"),
    )
    for prefix, kind, spec, factor, stream in sensors:
        srng = _rng(seed, stream)
        for k, axis in enumerate("xyz"):
            name = f"{prefix}{axis}"
            t = channel_times(fl, t_frames, name)
            if kind == "accel":
                d = traj.air_data(t)
                om = d["state"][:, 10:13]
                # Specific force at the IMU: the CG's plus dw/dt x r + w x (w x r),
                # with dw/dt from Euler's equations at the same instants.
                om_dot = euler_rate_derivative(om, d["moment_body_n_m"], traj.model.inertia_kg_m2)
                true = (
                    d["specific_force_body_m_s2"][:, k]
                    + (np.cross(om_dot, r_imu) + np.cross(om, np.cross(om, r_imu)))[:, k]
                )
            elif kind == "gyro":
                true = np.degrees(traj.state(t)[:, 10 + k])
            else:
                true = ref_to_body(traj.state(t)[:, 6:10], b_range)[:, k]
            rate = fl.frame_rate_hz * len(fl.slots[name])
            adc = Adc(-spec.range, spec.range, spec.bits)
            codes = measure(
                true,
                t,
                scale=float(1.0 + spec.scale_sigma * unit_rng.standard_normal()),
                bias=float(spec.bias_sigma * unit_rng.standard_normal()),
                noise_sigma=white_noise_sigma(spec.noise_density_per_rthz, rate),
                adc=adc,
                rng=srng,
                bias_walk_per_rts=spec.bias_walk_per_rts,
            )
            finish(name, kind, codes, adc, factor, t, axis=axis)

    # --- radar -----------------------------------------------------------------------------
    rc = cfg.radar
    r_rng = _rng(seed, "radar")
    t_r = np.arange(rc.start_s, t_end, 1.0 / rc.rate_hz)
    yr = traj.state(t_r)
    radar = RadarTrack(
        t_r,
        yr[:, 0:3] + rc.position_sigma_m * r_rng.standard_normal((t_r.shape[0], 3)),
        yr[:, 3:6] + rc.velocity_sigma_m_s * r_rng.standard_normal((t_r.shape[0], 3)),
        rc.position_sigma_m,
        rc.velocity_sigma_m_s,
    )

    # --- truth and metadata ----------------------------------------------------------------
    say("sampled radar")
    import pandas as pd

    # True port pressure of every tap at its own sample of each frame (before lag and
    # every transducer error), to score pressure residuals against.
    true_p = {f"p_true_{tap}_pa": p_true_frames[tap] for tap in layout.tap_ids}
    truth = Truth(pd.DataFrame({**_truth_table(traj, t_frames), **true_p}))
    taps_truth = TapTruth(layout.tap_ids, scales, biases)
    cal = Calibration(
        np.ones(layout.n_taps),
        np.full(layout.n_taps, pc.scale_sigma),
        np.zeros(layout.n_taps),
        np.full(layout.n_taps, pc.bias_sigma_pa),
        pc.static_error_pct_fso / 100.0 * layout.full_scale_pa
        if pc.static_error
        else np.zeros(layout.n_taps),
    )
    conf = config_to_dict(cfg)
    traj_launch = flown_launch(cfg.launch, seed)
    meta = ShotMetadata(
        shot_id=f"sim-{layout.name}-seed{seed}",
        source="simulated",
        layout=dataclasses.replace(layout, noise_sigma_pa=sample_sigmas),
        calibration=cal,
        vehicle=conf["vehicle"],
        launch=dataclasses.asdict(traj_launch),
        atmosphere=conf["atmosphere"],
        telemetry={
            **conf["telemetry"],
            "n_words": fl.n_words,
            "word_slots": {k: list(v) for k, v in fl.slots.items()},
            "frames_lost": int(lost.sum()),
        },
        magnetic_field={**conf["magnetic_field"], "field_range_frame_ut": b_range.tolist()},
        simulation={
            "seed": seed,
            "pressure_truth": pressure_truth,
            # The perturbed truth's random form (None for the others).
            "pressure_departure": None if departure is None else departure.as_dict(),
            "cevkf_version": __version__,
            "config": conf,
            "integrator_steps": traj.n_steps,
            # White noise per sample actually added (before the ADC's quantisation).
            "pressure_white_sigma_pa": white_sigmas,
            "pressure_static_error": {
                "model": "e(p) = sum_k c_k P_k(2 p / full_scale_pa - 1), Legendre P_k",
                "degrees": list(STATIC_ERROR_DEGREES),
                "coefficients_pa": {
                    k: [float(c) for c in v.coefficients_pa] for k, v in static_curves.items()
                },
            },
        },
    )
    say("tabulated truth")
    return SimulationResult(Shot(meta, channels, radar, truth, taps_truth), traj)
