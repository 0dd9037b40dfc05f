"""The simulated shot: determinism, and each sensor against the truth it measures."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from cevkf.aerodb import bind, default_database
from cevkf.errors import InputError
from cevkf.layouts import load_layout
from cevkf.pressure import fads_model, tap_pressures
from cevkf.sim.config import DESIGN_TRIM_CG_OFFSET_Z_M, SimConfig, load_config
from cevkf.sim.simulate import simulate_shot


def _cfg(duration: float = 0.03, **telemetry: float) -> SimConfig:
    cfg = SimConfig()
    return dataclasses.replace(
        cfg, telemetry=dataclasses.replace(cfg.telemetry, duration_s=duration, **telemetry)
    )


def test_same_seed_same_shot_bit_for_bit(short_sim) -> None:  # type: ignore[no-untyped-def]
    again = simulate_shot(load_layout("9tap"), _cfg(0.04), 7).shot
    for name, ch in short_sim.shot.channels.items():
        np.testing.assert_array_equal(ch.values, again.channels[name].values)
        np.testing.assert_array_equal(ch.t_s, again.channels[name].t_s)
    other = simulate_shot(load_layout("9tap"), _cfg(0.04), 8).shot
    assert not np.array_equal(other.channels["P0"].values, short_sim.shot.channels["P0"].values)


def _tap_residuals(shot, model) -> np.ndarray:  # type: ignore[no-untyped-def]
    """(P_meas - bias) / scale minus the model at the truth, per tap."""
    tr = shot.truth
    taps = shot.truth_taps
    out = []
    for j, ch in enumerate(shot.pressure_channels()):
        m = np.interp(ch.t_s, tr.t_s, tr.mach)
        a = np.interp(ch.t_s, tr.t_s, tr.alpha_rad)
        b = np.interp(ch.t_s, tr.t_s, tr.beta_rad)
        pinf = np.interp(ch.t_s, tr.t_s, tr.table["p_inf_pa"].to_numpy())
        p = tap_pressures(model, m, a, b, pinf).p_pa[:, j]
        corrected = (ch.values - shot.truth_taps.bias_pa[j]) / taps.scale[j]
        out.append(corrected - p)
    return np.array(out)


def _no_static_error(cfg: SimConfig) -> SimConfig:
    return dataclasses.replace(cfg, pressure=dataclasses.replace(cfg.pressure, static_error=False))


def test_pressure_taps_without_static_error_measure_the_truth_model() -> None:
    # The estimators' assumption: white noise of the layout's sigma per sample.
    shot = simulate_shot(load_layout("9tap"), _no_static_error(_cfg(0.04)), 7).shot
    lay = shot.meta.layout
    # FADS truth: residuals against it are the noise, acceleration sensitivity and
    # quantisation only.
    res = _tap_residuals(shot, fads_model(lay))
    sigma = lay.noise_sigma_pa[:, None]
    assert np.all(np.abs(res.std(axis=1) / lay.noise_sigma_pa - 1.0) < 0.1)
    # Acceleration sensitivity: 1e-4 %FS/g x ~110 g ~ 150 Pa; noise mean ~ 1379/sqrt(460).
    assert np.all(np.abs(res.mean(axis=1)) < 4 * sigma[:, 0] / np.sqrt(res.shape[1]) + 200.0)
    # Against the estimators' table the residual carries the model error too.
    res_table = _tap_residuals(shot, bind(default_database(), lay))
    assert np.sqrt(np.mean(res_table**2)) > 1.2 * np.sqrt(np.mean(res**2))


def _legendre_curve(p_pa: np.ndarray, fs_pa: float, c: list[float]) -> np.ndarray:
    """sum c_k P_k(x), k = 2..5, x = 2 p / FS - 1, with the polynomials written out."""
    x = 2.0 * p_pa / fs_pa - 1.0
    polys = (
        (3 * x**2 - 1) / 2,
        (5 * x**3 - 3 * x) / 2,
        (35 * x**4 - 30 * x**2 + 3) / 8,
        (63 * x**5 - 70 * x**3 + 15 * x) / 8,
    )
    return sum(ck * pk for ck, pk in zip(c, polys, strict=True))  # type: ignore[return-value]


def _transducer_residual(shot, j: int) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """Measured minus (scale * true + bias + acceleration error): (true p, residual)."""
    cfg = SimConfig()
    ch = shot.pressure_channels()[j]
    tr = shot.truth.table
    tap = shot.meta.layout.tap_ids[j]
    p = tr[f"p_true_{tap}_pa"].to_numpy()  # one sample of each tap per frame
    fs = float(shot.meta.layout.full_scale_pa[j])
    fx = np.interp(ch.t_s, tr["t_s"], tr["fx_m_s2"])
    accel = cfg.pressure.accel_sensitivity_pct_fs_per_g * 0.01 * fs * fx / 9.80665
    s, b = shot.truth_taps.scale[j], shot.truth_taps.bias_pa[j]
    return p, ch.values - (s * p + b + accel)


def test_truth_holds_the_true_tap_pressures(short_sim) -> None:  # type: ignore[no-untyped-def]
    # The truth's tap pressures are the FADS model at each tap's own sample instants
    # (the truth's flight parameters interpolated there: 2 us of word offset at most).
    shot = short_sim.shot
    lay = shot.meta.layout
    tr = shot.truth
    for j, ch in enumerate(shot.pressure_channels()):
        m = np.interp(ch.t_s, tr.t_s, tr.mach)
        a = np.interp(ch.t_s, tr.t_s, tr.alpha_rad)
        b = np.interp(ch.t_s, tr.t_s, tr.beta_rad)
        pinf = np.interp(ch.t_s, tr.t_s, tr.table["p_inf_pa"].to_numpy())
        expect = tap_pressures(fads_model(lay), m, a, b, pinf).p_pa[:, j]
        got = tr.table[f"p_true_{lay.tap_ids[j]}_pa"].to_numpy()
        assert np.max(np.abs(got - expect)) < 1e-3 * np.max(expect)


def test_kulite_static_error_is_a_fixed_curve_of_pressure_plus_a_white_floor(  # type: ignore[no-untyped-def]
    short_sim,
) -> None:
    shot = short_sim.shot
    lay = shot.meta.layout
    cfg = SimConfig()
    coeffs = shot.meta.simulation["pressure_static_error"]["coefficients_pa"]
    lsb = lay.full_scale_pa / 2**cfg.pressure.bits
    # The floor: bridge and amplifier noise at one word a frame, and the ADC's step.
    white = cfg.pressure.noise_density_pa_per_rthz * np.sqrt(11500.0 / 2.0)
    for j, tap in enumerate(lay.tap_ids):
        p, res = _transducer_residual(shot, j)
        fs = float(lay.full_scale_pa[j])
        curve = _legendre_curve(p, fs, coeffs[tap])
        # Within the data sheet's band: +-0.1 % FSO typical (of 1.379 MPa: 1379 Pa).
        assert np.max(np.abs(curve)) <= 1e-3 * fs
        assert shot.meta.simulation["pressure_white_sigma_pa"][tap] == pytest.approx(white)
        floor = np.sqrt(white**2 + lsb[j] ** 2 / 12.0)
        left = res - curve
        assert abs(left.mean()) < 4 * floor / np.sqrt(left.shape[0]) + 0.05 * floor, tap
        assert left.std() == pytest.approx(floor, rel=0.2), tap
        # The error is systematic, far above what the floor alone would leave.
        assert np.sqrt(np.mean(curve**2)) > 0 and np.sqrt(np.mean(res**2)) > floor, tap


def test_static_error_does_not_average_down_with_the_sample_rate() -> None:
    # The same seed at five times the rate: the same curves, so the mean error of each
    # tap over the record stays; white noise alone would shrink it by sqrt(5).
    lay = load_layout("5tap")
    slow = simulate_shot(lay, _cfg(0.05, frame_rate_hz=2300.0), 4).shot
    fast = simulate_shot(lay, _cfg(0.05), 4).shot
    assert (
        slow.meta.simulation["pressure_static_error"]
        == fast.meta.simulation["pressure_static_error"]
    )
    cfg = SimConfig()
    for j in range(lay.n_taps):
        m_slow = _transducer_residual(slow, j)[1]
        m_fast = _transducer_residual(fast, j)[1]
        lsb = float(lay.full_scale_pa[j]) / 2**cfg.pressure.bits
        floor = np.sqrt((cfg.pressure.noise_density_pa_per_rthz**2) * 11500.0 / 2.0 + lsb**2 / 12.0)
        tol = 4 * floor * np.sqrt(1 / m_slow.shape[0] + 1 / m_fast.shape[0]) + 10.0
        assert abs(m_slow.mean() - m_fast.mean()) < tol
    means = np.array([_transducer_residual(fast, j)[1].mean() for j in range(lay.n_taps)])
    assert np.sqrt(np.mean(means**2)) > 10 * floor / np.sqrt(m_fast.shape[0])


def test_white_floor_default_follows_from_the_transducer_and_amplifier_data() -> None:
    # Kulite XCEL-100 (thesis figure 4.2): 100 mV FSO at 10 V over the 200 psi full scale
    # of the layout, 1000 ohm bridge (Johnson noise at 298 K); an AD620-class
    # instrumentation amplifier, 9 nV/sqrt(Hz) input-referred.
    k_b = 1.380649e-23
    johnson = np.sqrt(4 * k_b * 298.0 * 1000.0)
    volts = np.hypot(johnson, 9e-9)
    pa_per_volt = load_layout("9tap").full_scale_pa[0] / 0.100
    assert SimConfig().pressure.noise_density_pa_per_rthz == pytest.approx(
        volts * pa_per_volt, rel=0.02
    )


def test_table_truth_has_no_model_error() -> None:
    shot = simulate_shot(
        load_layout("5tap"), _no_static_error(_cfg(0.03)), 3, pressure_truth="table"
    ).shot
    res = _tap_residuals(shot, bind(default_database(), shot.meta.layout))
    assert np.all(np.abs(res.std(axis=1) / shot.meta.layout.noise_sigma_pa - 1.0) < 0.12)


def _quat_to_dcm(q: np.ndarray) -> np.ndarray:
    """Body -> range rotation matrices of scalar-first unit quaternions (textbook formula)."""
    w, x, y, z = (q[:, i] for i in range(4))
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def _within_error_budget(
    measured: np.ndarray, true: np.ndarray, noise: float, scale_sigma: float, bias_sigma: float
) -> bool:
    """Residual of one axis consistent with scale, bias (4 sigma) and white noise (+-15 %)."""
    res = measured - true
    mean_ok = abs(float(res.mean())) < 4 * (scale_sigma * float(np.abs(true).mean()) + bias_sigma)
    # What is left once the unit's own constant scale and bias are fitted is the noise.
    fit = np.polyfit(true, measured, 1) if np.ptp(true) > 10 * noise else None
    left = res - res.mean() if fit is None else measured - np.polyval(fit, true)
    return bool(mean_ok and abs(float(left.std()) / noise - 1.0) < 0.15)


def test_inertial_sensors_against_truth(short_sim) -> None:  # type: ignore[no-untyped-def]
    from cevkf.sim.sensors import white_noise_sigma

    shot = short_sim.shot
    tr = shot.truth.table
    t = tr["t_s"].to_numpy()
    cfg = SimConfig()
    rate = 11500.0  # one word per frame
    # Gyros, every axis: truth rates against what the unit reports, within its error
    # budget (scale 0.5 %, bias 2 deg/s, noise 0.05 deg/s/rtHz: 3.8 deg/s per sample).
    g = cfg.gyro
    noise = np.radians(white_noise_sigma(g.noise_density_deg_s_per_rthz, rate))
    for axis, col in zip("xyz", ("p_deg_s", "q_deg_s", "r_deg_s"), strict=True):
        ch = shot.channels[f"g{axis}"]
        ok = ~ch.saturated()
        true = np.radians(np.interp(ch.t_s, t, tr[col]))[ok]
        bias = np.radians(g.bias_sigma_deg_s + g.bias_walk_deg_s_per_rts * 0.2)
        assert _within_error_budget(ch.values[ok], true, noise, g.scale_sigma, bias), axis
    ax = shot.channels["ax"]
    f_true = np.interp(ax.t_s, t, tr["fx_m_s2"])
    assert (
        np.sqrt(np.mean((ax.values - f_true) ** 2))
        < 0.01 * 700 + 4 * cfg.accelerometer.bias_sigma_m_s2
    )
    # Magnetometers, every axis: Earth's field in range axes turned into body axes by
    # the truth attitude (B_body = R^T B_range, R body -> range), computed here.
    b_range = np.asarray(shot.meta.magnetic_field["field_range_frame_ut"])
    m = cfg.magnetometer
    noise_m = white_noise_sigma(m.noise_density_ut_per_rthz, rate)
    ch0 = shot.channels["mx"]
    q = np.column_stack([np.interp(ch0.t_s, t, tr[c]) for c in ("qw", "qx", "qy", "qz")])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    rot = _quat_to_dcm(q)
    b_body = np.einsum("nji,j->ni", rot, b_range)
    b_transposed = np.einsum("nij,j->ni", rot, b_range)  # the classic bug: R instead of R^T
    for k, axis in enumerate("xyz"):
        ch = shot.channels[f"m{axis}"]
        # Each axis samples a few microseconds after mx: interpolate the truth there.
        true = np.array([np.interp(ch.t_s, ch0.t_s, b_body[:, j]) for j in range(3)])[k]
        wrong = np.array([np.interp(ch.t_s, ch0.t_s, b_transposed[:, j]) for j in range(3)])[k]
        assert _within_error_budget(ch.values, true, noise_m, m.scale_sigma, m.bias_sigma_ut)
        assert not _within_error_budget(ch.values, wrong, noise_m, m.scale_sigma, m.bias_sigma_ut)
    mag = np.column_stack([shot.channels[c].values for c in ("mx", "my", "mz")])
    assert np.median(np.linalg.norm(mag, axis=1)) == pytest.approx(50.0, rel=0.05)
    assert shot.channels["ax"].rate_hz == pytest.approx(6 * 11500, rel=1e-9)
    assert shot.radar is not None and np.all(np.diff(shot.radar.t_s) == pytest.approx(0.05))


def _gyro_clip_margin_deg_s(cfg: SimConfig, range_deg_s: float, rate_hz: float) -> float:
    """How far from the rail a true rate can be and still land on either side of it."""
    from cevkf.sim.sensors import white_noise_sigma

    g = cfg.gyro
    return (
        5 * g.scale_sigma * range_deg_s
        + 5 * (g.bias_sigma_deg_s + g.bias_walk_deg_s_per_rts * 0.7)
        + 5 * white_noise_sigma(g.noise_density_deg_s_per_rthz, rate_hz)
        + 3 * 2 * range_deg_s / 2**g.bits
    )


def test_gyro_clips_at_its_range_and_the_shot_file_marks_it(tmp_path: Path) -> None:
    from cevkf.shot.io import read_shot, write_shot

    cfg = _cfg(0.2)
    cfg = dataclasses.replace(cfg, gyro=dataclasses.replace(cfg.gyro, range_deg_s=600.0))
    shot = simulate_shot(load_layout("5tap"), cfg, 1).shot
    write_shot(shot, tmp_path / "s")
    back = read_shot(tmp_path / "s")
    tr = shot.truth.table
    margin = _gyro_clip_margin_deg_s(cfg, 600.0, 11500.0)
    n_clipped = 0
    for axis, col in zip("xyz", ("p_deg_s", "q_deg_s", "r_deg_s"), strict=True):
        ch = back.channels[f"g{axis}"]
        true = np.abs(np.interp(ch.t_s, tr["t_s"], tr[col]))
        sat = ch.saturated()
        # Clipped samples sit at the rail of the range the file declares ...
        assert np.max(np.abs(np.degrees(ch.values))) <= 600.0
        assert not ch.out_of_range().any()
        # ... exactly where the true rate is beyond the range (up to the unit's errors).
        assert sat[true > 600.0 + margin].all(), axis
        assert not sat[true < 600.0 - margin].any(), axis
        n_clipped += int(sat.sum())
    assert n_clipped > 0


@pytest.mark.slow
def test_gyros_clip_on_some_default_shots_not_all() -> None:
    # The thesis's gyros clipped (line 343): the default tip-off makes some shots exceed
    # the default +-1500 deg/s, and the clipped samples are where the truth exceeds it.
    cfg = SimConfig()
    cfg = dataclasses.replace(
        cfg, telemetry=dataclasses.replace(cfg.telemetry, frame_rate_hz=1000.0)
    )
    rng_deg = cfg.gyro.range_deg_s
    margin = _gyro_clip_margin_deg_s(cfg, rng_deg, 1000.0)
    clipped = []
    for seed in range(8):
        shot = simulate_shot(load_layout("5tap"), cfg, seed).shot
        tr = shot.truth.table
        n = 0
        for axis, col in zip("yz", ("q_deg_s", "r_deg_s"), strict=True):
            ch = shot.channels[f"g{axis}"]
            true = np.abs(np.interp(ch.t_s, tr["t_s"], tr[col]))
            sat = ch.saturated()
            assert sat[true > rng_deg + margin].all() and not sat[true < rng_deg - margin].any()
            n += int(sat.sum())
        clipped.append(n > 0)
    assert 0 < sum(clipped) < len(clipped)


def test_dropouts_remove_whole_frames() -> None:
    shot = simulate_shot(load_layout("5tap"), _cfg(0.2, dropout_rate_per_s=20.0), 2).shot
    n_frames = round(0.2 * 11500)
    lost = shot.meta.telemetry["frames_lost"]
    assert lost > 0
    for ch in shot.channels.values():
        per = 6 if ch.name == "ax" else 1
        assert ch.t_s.shape[0] == per * (n_frames - lost)


def test_config_file_overrides_and_errors(tmp_path: Path) -> None:
    good = tmp_path / "c.toml"
    good.write_text("[launch]\nmach = 2.9\n[gyro]\nrange_deg_s = 1500\n")
    cfg = load_config(good)
    assert cfg.launch.mach == 2.9
    assert cfg.gyro.range_deg_s == 1500.0
    assert cfg.gyro.bias_sigma_deg_s == 2.0  # untouched default
    bad = tmp_path / "b.toml"
    bad.write_text("[launch]\nmahc = 2.9\n")
    with pytest.raises(InputError, match=r"launch\.mahc"):
        load_config(bad)
    bad.write_text('[launch]\nmach = "fast"\n')
    with pytest.raises(InputError, match="expected a number"):
        load_config(bad)
    bad.write_text("[lunch]\nmach = 2\n")
    with pytest.raises(InputError, match="unknown section"):
        load_config(bad)


def test_printed_config_reads_back_and_bundled_configs_load(tmp_path: Path) -> None:
    from cevkf.resources import data_path
    from cevkf.sim.config import config_to_toml

    path = tmp_path / "all.toml"
    path.write_text(config_to_toml(SimConfig()))
    assert load_config(path) == SimConfig()
    harp = load_config(data_path("configs", "harp_7inch.toml"))
    assert harp.vehicle.diameter_m == pytest.approx(0.1778)
    # Geometric scaling keeps the design trim angle: the CG offset is the same fraction
    # of d as the 120 mm model's design offset (the default 120 mm model has none).
    assert harp.vehicle.cg_offset_z_m / harp.vehicle.diameter_m == pytest.approx(
        DESIGN_TRIM_CG_OFFSET_Z_M / SimConfig().vehicle.diameter_m, rel=0.01
    )
    short = dataclasses.replace(
        harp, telemetry=dataclasses.replace(harp.telemetry, duration_s=0.01)
    )
    shot = simulate_shot(load_layout("5tap"), short, 0).shot
    assert shot.meta.vehicle["name"].startswith("CEV-TM 7-inch")


def test_offset_imu_sees_the_rotation_terms() -> None:
    # An accelerometer off the CG measures f_cg + dw/dt x r + w x (w x r). Check it
    # against the truth's rates differentiated numerically (independent of Euler's
    # equations in the simulator).
    cfg = _cfg(0.01)
    r = (0.02, 0.01, -0.015)
    cfg = dataclasses.replace(
        cfg,
        vehicle=dataclasses.replace(cfg.vehicle, imu_position_m=r),
        accelerometer=dataclasses.replace(
            cfg.accelerometer,
            noise_density_m_s2_per_rthz=0.0,
            bias_sigma_m_s2=0.0,
            scale_sigma=0.0,
            bits=24,
        ),
    )
    res = simulate_shot(load_layout("5tap"), cfg, 0)
    ch = res.shot.channels["ay"]
    traj = res.trajectory
    h = 1e-6
    om = traj.state(ch.t_s)[:, 10:13]
    om_dot = (traj.state(ch.t_s + h)[:, 10:13] - traj.state(ch.t_s - h)[:, 10:13]) / (2 * h)
    rr = np.array(r)
    expect = (
        traj.air_data(ch.t_s)["specific_force_body_m_s2"]
        + np.cross(om_dot, rr)
        + np.cross(om, np.cross(om, rr))
    )[:, 1]
    lsb = 2 * cfg.accelerometer.range_m_s2 / 2**24
    assert np.max(np.abs(ch.values - expect)) < 2 * lsb + 1e-3
    # The rotation terms matter here: several m/s^2.
    assert np.max(np.abs(expect - traj.air_data(ch.t_s)["specific_force_body_m_s2"][:, 1])) > 1.0


def test_flown_launch_draws_the_tip_off_from_the_seed() -> None:
    from cevkf.sim.simulate import flown_launch

    nominal = SimConfig().launch
    a, b = flown_launch(nominal, 3), flown_launch(nominal, 3)
    assert a == b and a != flown_launch(nominal, 4)
    # The flown launch has no tip-off left: flying it again changes nothing.
    assert flown_launch(a, 99) == a
    # No tip-off configured: the nominal launch exactly, whatever the seed.
    quiet = dataclasses.replace(
        nominal,
        alpha_t_deg=7.0,
        wind_clock_deg=30.0,
        tip_off_angle_deg=0.0,
        tip_off_angle_sigma_deg=0.0,
        tip_off_rate_deg_s=0.0,
        tip_off_rate_sigma_deg_s=0.0,
        roll_rate_sigma_deg_s=0.0,
    )
    flown = flown_launch(quiet, 5)
    assert (flown.alpha_t_deg, flown.wind_clock_deg, flown.pitch_rate_deg_s) == (7.0, 30.0, 0.0)
    # Over many seeds: magnitudes N(5, 1.5) deg and N(650, 200) deg/s about a zero
    # nominal, directions uniform (mean resultant length ~ 0), spin N(1200, 50).
    draws = [flown_launch(nominal, s) for s in range(2000)]
    at = np.array([d.alpha_t_deg for d in draws])
    clock = np.radians([d.wind_clock_deg for d in draws])
    w = np.array([np.hypot(d.pitch_rate_deg_s, d.yaw_rate_deg_s) for d in draws])
    p = np.array([d.roll_rate_deg_s for d in draws])
    se = 1 / np.sqrt(len(draws))
    assert at.mean() == pytest.approx(5.0, abs=4 * 1.5 * se)
    assert at.std() == pytest.approx(1.5, rel=0.1)
    assert w.mean() == pytest.approx(650.0, abs=4 * 200 * se)
    assert abs(np.mean(np.exp(1j * clock))) < 4 * se
    assert p.mean() == pytest.approx(1200.0, abs=4 * 50 * se) and p.std() == pytest.approx(
        50.0, rel=0.1
    )


def test_default_record_matches_the_thesis_accelerometer_and_mach_history() -> None:
    # Thesis figure 3.3 (its clock 0.3-0.8 s): axial specific force from about -1200 to
    # -200 m/s^2 (axis limits, ticks of 200 m/s^2), and the supersonic-to-transonic change
    # around 0.5 s, 40 % into the record (line 745). With V0 = 918 m/s, drag ~ V^2
    # caps the deceleration t after muzzle exit at V0 / (4 t) whatever the mass:
    # 765 m/s^2 at 0.3 s, so the record must start earlier than 0.3 s after exit.
    from cevkf.sim.simulate import atmosphere_from_config, simulate_trajectory

    cfg = SimConfig()
    tel = cfg.telemetry
    v0 = cfg.launch.mach * float(atmosphere_from_config(cfg).at(cfg.launch.altitude_m).a_m_s)
    assert v0 / (4 * 0.3) < 1000.0 < v0 / (4 * tel.record_start_s)
    t_end = tel.record_start_s + tel.duration_s
    for seed in (0,):
        traj = simulate_trajectory(cfg, atmosphere_from_config(cfg), t_end, seed)
        t = np.linspace(tel.record_start_s, t_end, 501)
        d = traj.air_data(t)
        fx = d["specific_force_body_m_s2"][:, 0]
        assert -1250.0 <= fx[0] <= -950.0
        assert -450.0 <= fx[-1] <= -150.0
        t1 = float(np.interp(1.0, d["mach"][::-1], t[::-1]))
        assert 0.3 <= (t1 - tel.record_start_s) / tel.duration_s <= 0.5
        # Below the drag cap at the record start, close to it (drag ~ V^2 with CA ~ 1.2-1.5).
        assert abs(fx[0]) < v0 / (4 * tel.record_start_s) * 1.05
