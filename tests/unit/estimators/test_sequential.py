"""The streaming estimators, checked against independent references.

One suite over every filter variant (process model x EKF/UKF): filterpy's
filters driven through the same physics; a Kalman filter on the model made
linear (EKF = UKF there); filterpy's linear RTS smoothers; the batch method's
minimum-variance solution (BRIEF s.6); and properties that must hold.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cevkf.aerodb import bind, default_database
from cevkf.core.linalg import unpack_upper
from cevkf.estimators.batch import BatchOptions, solve_batch
from cevkf.estimators.ekf import STATUS_GATED, STATUS_UNUSABLE
from cevkf.estimators.sequential import (
    FilterDivergenceError,
    FilterModel,
    ImuPrior,
    ProcessNoise,
    run_filter,
    run_smoother,
    smooth,
)
from cevkf.estimators.statespace import KIND_IMU, KIND_NCR, KIND_RESET, StateLayout
from cevkf.estimators.stepper import Stepper
from cevkf.layouts import load_layout
from cevkf.pipeline.inputs.ambient import shot_atmosphere
from cevkf.pipeline.inputs.stream_build import build_stream
from cevkf.pipeline.models.priors import build_prior
from cevkf.sim.config import SimConfig
from cevkf.sim.simulate import simulate_shot

# Every state the product can run: the reset model (check (a)), pressure-only and IMU-aided,
# each with and without the pressure model's in-flight parameters (epsilon and kappa).
KINDS = {
    "reset": KIND_RESET,
    "ncr": KIND_NCR,
    "ncr+eps+kappa": KIND_NCR,
    "imu": KIND_IMU,
    "imu+eps": KIND_IMU,
    "imu+kappa": KIND_IMU,
    "imu+eps+kappa": KIND_IMU,
    "ncr+eps+shape": KIND_NCR,
    "imu+eps+kappa+shape": KIND_IMU,
}
VARIANTS = [(k, m) for k in KINDS for m in ("ekf", "ukf")]


def _shot(duration_s: float, seed: int = 11, white: bool = False):  # type: ignore[no-untyped-def]
    cfg = SimConfig()
    tel = dataclasses.replace(cfg.telemetry, duration_s=duration_s, record_start_s=0.1)
    # ``white``: no static error curve, the layout's 1379 Pa of white noise per sample.
    pc = dataclasses.replace(cfg.pressure, static_error=not white)
    return simulate_shot(load_layout("9tap"), dataclasses.replace(cfg, telemetry=tel, pressure=pc),
                         seed, pressure_truth="table").shot  # fmt: skip


def _faulty(white: bool):  # type: ignore[no-untyped-def]
    shot = _shot(0.004, white=white)
    atm = shot_atmosphere(shot)
    sb = build_stream(shot, atm)
    p = sb.stream.p_pa.copy()
    ok = sb.stream.ok.copy()
    p[206] += 60_000.0  # a corrupt word (the last of its frame): far beyond the gate
    ok[230] = False  # a lost word
    stream = dataclasses.replace(sb.stream, p_pa=p, ok=ok)
    return shot, atm, dataclasses.replace(sb, stream=stream)


@pytest.fixture(scope="module")
def tiny():  # type: ignore[no-untyped-def]
    """46 frames of full-rate telemetry with one corrupt and one lost sample."""
    return _faulty(white=False)


@pytest.fixture(scope="module")
def tiny_white():  # type: ignore[no-untyped-def]
    """The same frames with white pressure noise alone (1382 Pa a sample, the shot's own).

    The engines are compared here: at the static-error shots' 98 Pa on a 4-ms record
    (scale, bias and Mach separated by the prior alone) the problem is so ill-conditioned
    that a 1e-15 relative change of the start moves the UKF's last state by 1e-9 sigma
    (measured), so two correct engines differ by more than the comparison's 1e-9.
    """
    return _faulty(white=True)


def _model(kind: str, shot, sb, gate: float = 25.0) -> FilterModel:  # type: ignore[no-untyped-def]
    """``+eps``: with the FADS epsilon at three Mach knots; ``+kappa``: the stagnation shift;
    ``+shape``: three model-error shape functions at two Mach knots.

    The tap noise is the shot's own (what the batch method and the jobs take), not the
    layout file's nominal.
    """
    layout = shot.meta.layout
    knots = (1.6, 1.9, 2.2) if "+eps" in kind else ()
    s_knots = (1.7, 2.1) if "+shape" in kind else ()
    return FilterModel(
        bind(default_database(), layout),
        StateLayout(
            KINDS[kind],
            layout.n_taps,
            n_eps=len(knots),
            kappa="+kappa" in kind,
            n_shapes=3 if s_knots else 0,
            n_shape_knots=len(s_knots),
        ),
        layout.noise_sigma_pa,
        process=ProcessNoise(flight_q=(1e-2, 2e5, 2e5)),
        imu_prior=ImuPrior(sin_flight_path=sb.sin_flight_path),
        gate_nis=gate,
        eps_knots=knots,
        shape_knots=s_knots,
    )


def _prior(kind: str, shot, atm, sb):  # type: ignore[no-untyped-def]
    # The reset model needs a finite a priori on every flight parameter.
    doc = {"alpha_sigma_deg": 30.0, "beta_sigma_deg": 30.0} if kind == "reset" else {}
    return build_prior(shot, sb.instants, atm, doc)[0]


def _full(packed: np.ndarray, n: int) -> np.ndarray:
    out = np.empty((n, n))
    unpack_upper(packed, out)
    return out


@pytest.mark.parametrize(("kind", "method"), VARIANTS)
def test_compiled_engine_equals_filterpy(tiny_white, kind: str, method: str) -> None:  # type: ignore[no-untyped-def]
    """Every epoch's mean and covariance, NIS and gating decision as filterpy's.

    filterpy evaluates the process and measurement models at every sigma point: the
    compiled UKF's shortcuts (points that share the mean's lead block or move only the
    epsilon knots) are held to that full evaluation.
    """
    shot, atm, sb = tiny_white
    model = _model(kind, shot, sb)
    prior = _prior(kind, shot, atm, sb)
    a = run_filter(model, sb.stream, prior, method=method)
    b = run_filter(model, sb.stream, prior, method=method, engine="filterpy")
    n = model.state.n
    for k in range(sb.stream.n_epochs):
        pb = _full(b.p_packed[k], n)
        pa = _full(a.p_packed[k], n)
        sig = np.sqrt(np.diag(pb))
        # Relative to each state's magnitude or its standard deviation, whichever is larger.
        assert np.all(np.abs(a.x[k] - b.x[k]) <= 1e-9 * np.maximum(np.abs(b.x[k]), sig)), k
        assert np.all(np.abs(pa - pb) <= 1e-9 * np.outer(sig, sig)), k
    assert np.array_equal(a.sample_status, b.sample_status)
    used = np.isfinite(b.sample_nis)
    np.testing.assert_allclose(a.sample_nis[used], b.sample_nis[used], rtol=1e-8, atol=1e-15)
    np.testing.assert_allclose(a.epoch_nis, b.epoch_nis, rtol=1e-7, atol=1e-9)
    # The lost word is skipped; the corrupt one is gated, and nothing else. (Not by the
    # UKF of the reset model: one unscented step from a 30-degree prior fits the epoch
    # too loosely for its post-fit test; the reset model is there for the EKF's check.)
    assert a.sample_status[230] == STATUS_UNUSABLE
    if (kind, method) != ("reset", "ukf"):
        assert a.sample_status[206] == STATUS_GATED
        assert int(np.sum(a.sample_status == STATUS_GATED)) == 1


@pytest.mark.parametrize("engine", ["compiled", "filterpy"])
@pytest.mark.parametrize("kind", ["imu+eps", "imu+eps+kappa+shape"])
def test_a_gross_word_moves_nothing(tiny_white, kind: str, engine: str) -> None:  # type: ignore[no-untyped-def]
    """A corrupt word far outside a tight prediction is excluded before it updates:
    the run is the run without it (bit for bit), wherever it falls in its epoch.

    Updated first and tested after, a word 300 kPa off once moved the model parameters
    by tens of sigma in one epoch, after which the post-fit test, linearised there,
    excluded good words instead (a live replay of a faulty shot went to NIS / dof 3000:
    ``test_realtime.test_innovations_outside_their_band_are_warned``, its last case).
    """
    shot, atm, sb = tiny_white
    model = _model(kind, shot, sb)
    prior = _prior(kind, shot, atm, sb)
    first = sb.stream.first
    for k, c in ((20, 0), (33, 8)):  # the first and the last word of an epoch
        i = int(first[k]) + c
        p = sb.stream.p_pa.copy()
        p[i] *= 0.2
        ok = sb.stream.ok.copy()
        ok[i] = False
        hit = run_filter(model, dataclasses.replace(sb.stream, p_pa=p), prior, engine=engine)
        lost = run_filter(model, dataclasses.replace(sb.stream, ok=ok), prior, engine=engine)
        assert hit.sample_status[i] == STATUS_GATED and hit.sample_nis[i] > 1e3
        assert np.array_equal(hit.x, lost.x) and np.array_equal(hit.p_packed, lost.p_packed)
        others = np.arange(sb.stream.n_samples) != i
        assert np.array_equal(hit.sample_status[others], lost.sample_status[others])


@pytest.mark.parametrize("kind", list(KINDS))
def test_ekf_equals_ukf_on_the_model_made_linear(tiny_white, kind: str) -> None:  # type: ignore[no-untyped-def]
    """Linearised about a fixed trajectory the problem is linear-Gaussian: both are the KF.

    (On the well-conditioned white-noise frames: see ``tiny_white``.)
    """
    shot, atm, sb = tiny_white
    model = _model(kind, shot, sb, gate=0.0)
    prior = _prior(kind, shot, atm, sb)
    first = run_filter(model, sb.stream, prior, method="ekf")
    nominal = run_smoother(model, sb.stream, prior, first).x
    a = run_filter(model, sb.stream, prior, method="ekf", nominal=nominal)
    b = run_filter(model, sb.stream, prior, method="ukf", nominal=nominal)
    n = model.state.n
    for k in range(sb.stream.n_epochs):
        pb = _full(b.p_packed[k], n)
        sig = np.sqrt(np.diag(pb))
        assert np.all(np.abs(a.x[k] - b.x[k]) <= 1e-9 * sig)
        assert np.all(np.abs(_full(a.p_packed[k], n) - pb) <= 1e-9 * np.outer(sig, sig))
    sa = run_smoother(model, sb.stream, prior, a)
    su = run_smoother(model, sb.stream, prior, b)
    sig = np.sqrt(np.einsum("kii->ki", su.p_lead))
    assert np.all(np.abs(sa.x[:, : model.state.lead] - su.x[:, : model.state.lead]) <= 1e-9 * sig)
    np.testing.assert_allclose(sa.p_first, su.p_first, atol=1e-9 * np.max(np.abs(su.p_first)))


def test_rts_equals_filterpy_rts_smoother(tiny_white) -> None:  # type: ignore[no-untyped-def]
    """Nearly-constant-rate model (a linear process): filterpy's rts_smoother on the same F, Q."""
    from filterpy.kalman import rts_smoother

    shot, atm, sb = tiny_white
    model = _model("ncr", shot, sb)
    prior = _prior("ncr", shot, atm, sb)
    f = run_filter(model, sb.stream, prior, method="ekf")
    s = run_smoother(model, sb.stream, prior, f)
    n, lead, kk = model.state.n, model.state.lead, sb.stream.n_epochs
    ps = np.array([_full(f.p_packed[k], n) for k in range(kk)])
    fs = np.tile(np.eye(n), (kk, 1, 1))
    qs = np.zeros((kk, n, n))
    for k in range(kk - 1):  # filterpy's F[k] takes epoch k to k + 1
        fs[k, :lead, :lead] = f.phi[k + 1]
        qs[k, :lead, :lead] = f.q[k + 1]
    xr, pr, _, _ = rts_smoother(f.x, ps, fs, qs)
    sig = np.sqrt(np.einsum("kii->ki", pr))
    assert np.all(np.abs(s.x - xr) <= 1e-9 * np.maximum(sig, 1e-12))
    for k in range(kk):  # relative to sqrt(P_ii P_jj): filterpy inverts the prediction
        scale = np.outer(sig[k], sig[k])
        assert np.all(np.abs(s.p_lead[k] - pr[k, :lead, :lead]) <= 1e-9 * scale[:lead, :lead])
    assert np.all(np.abs(s.p_first - pr[0]) <= 1e-9 * np.outer(sig[0], sig[0]))


def test_urts_equals_filterpy_ukf_rts_smoother(tiny_white) -> None:  # type: ignore[no-untyped-def]
    """filterpy's UKF.rts_smoother takes one Q and one fx: a regular linear process qualifies."""
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    from cevkf.estimators.statespace import ncr_transition

    shot, atm, sb = tiny_white
    model = _model("ncr", shot, sb)
    prior = _prior("ncr", shot, atm, sb)
    f = run_filter(model, sb.stream, prior, method="ukf")
    s = run_smoother(model, sb.stream, prior, f)
    n, lead = model.state.n, model.state.lead
    dts = np.diff(sb.stream.epoch_t_s)
    assert np.ptp(dts) < 1e-12  # no lost frames in this shot
    phi = np.zeros((6, 6))
    q6 = np.zeros((6, 6))
    ncr_transition(float(dts[0]), model.process.q_flight(), phi, q6)

    def fx(x: np.ndarray, dt: float) -> np.ndarray:
        out = x.copy()
        out[:lead] = phi @ x[:lead]
        return out

    pts = MerweScaledSigmaPoints(n, model.ukf_alpha, model.ukf_beta, model.ukf_kappa)
    ukf = UnscentedKalmanFilter(n, 1, float(dts[0]), lambda x: x[:1], fx, pts)
    ukf.Q = np.zeros((n, n))
    ukf.Q[:lead, :lead] = q6
    ps = np.array([_full(f.p_packed[k], n) for k in range(sb.stream.n_epochs)])
    xr, pr, _ = ukf.rts_smoother(f.x, ps)
    sig = np.sqrt(np.einsum("kii->ki", pr))
    assert np.all(np.abs(s.x - xr) <= 1e-8 * sig)
    assert np.all(np.abs(s.p_first - pr[0]) <= 1e-9 * np.outer(sig[0], sig[0]))


@pytest.mark.parametrize(("kind", "method"), VARIANTS)
def test_smoothed_covariance_never_exceeds_filtered(tiny, kind: str, method: str) -> None:  # type: ignore[no-untyped-def]
    shot, atm, sb = tiny
    model = _model(kind, shot, sb)
    prior = _prior(kind, shot, atm, sb)
    f = run_filter(model, sb.stream, prior, method=method)
    s = run_smoother(model, sb.stream, prior, f)
    pf = f.lead_covariances()
    for k in range(sb.stream.n_epochs):
        d = pf[k] - s.p_lead[k]
        scale = np.sqrt(np.outer(np.diag(pf[k]), np.diag(pf[k])))
        assert np.min(np.linalg.eigvalsh(d / scale)) > -1e-9, k
    d0 = f.covariance(0) - s.p_first
    sc = np.sqrt(np.outer(np.diag(d0 + s.p_first), np.diag(d0 + s.p_first)))
    assert np.min(np.linalg.eigvalsh(d0 / sc)) > -1e-9
    # The last epoch's smoothed estimate is the filtered one.
    np.testing.assert_array_equal(s.x[-1], f.x[-1])


@pytest.mark.slow
@pytest.mark.parametrize("white", [True, False], ids=["white", "static-error"])
def test_iterated_smoother_reaches_batch_minimum_variance(white: bool) -> None:
    """BRIEF s.6: infinite flight process noise + the batch priors = batch minimum variance.

    Both solve the same problem only with the same tap noise: the shot's own, 1382 Pa
    of white noise or the 98 Pa of a shot whose transducers carry a static-error curve
    (the batch method reads it from the shot; so does ``_model``).
    """
    shot = _shot(0.01, seed=5, white=white)
    atm = shot_atmosphere(shot)
    sb = build_stream(shot, atm)
    prior = _prior("reset", shot, atm, sb)
    model = _model("reset", shot, sb, gate=0.0)
    layout = model.pressure.layout
    n = layout.n_taps
    opt = BatchOptions(outlier_sigma=0.0, tol=1e-10, max_iter=100)
    sol = solve_batch(model.pressure, sb.instants, method="minvar", prior=prior, options=opt)
    assert sol.converged
    _, sm = smooth(model, sb.stream, prior, iterations=30, tol_sigma=1e-9)
    assert sm.converged
    g = sm.x[0, 3:]
    assert np.max(np.abs(g[:n] - sol.scale) / sol.scale) < 1e-6
    # A bias can be near zero: relative to its value or its sigma, whichever is larger.
    b_scale = np.maximum(np.abs(sol.bias_pa), sol.g_sigma[n:])
    assert np.max(np.abs(g[n:] - sol.bias_pa) / b_scale) < 1e-6
    assert np.max(np.abs(sm.x[:, :3] - sol.x) / sol.x_sigma) < 1e-3
    # And the covariances: the smoother's are the batch method's Cov(x_t) and Cov(g).
    np.testing.assert_allclose(np.sqrt(np.einsum("kii->ki", sm.p_lead)), sol.x_sigma, rtol=1e-6)
    np.testing.assert_allclose(np.sqrt(np.diag(sm.p_first)[3:]), sol.g_sigma, rtol=1e-6)


@pytest.mark.parametrize("reuse", [False, True])
@pytest.mark.parametrize("method", ["ekf", "ukf"])
def test_stepper_in_blocks_equals_one_pass(tiny, method: str, reuse: bool) -> None:  # type: ignore[no-untyped-def]
    shot, atm, sb = tiny
    model = _model("imu", shot, sb)
    prior = _prior("imu", shot, atm, sb)
    whole = run_filter(model, sb.stream, prior, method=method)
    stepper = Stepper.start(model, sb.stream, prior, method, reuse_outputs=reuse)
    parts = []
    for k1 in (1, 7, 30, 31, sb.stream.n_epochs):
        res = stepper.advance(sb.stream, prior, k1)
        # Kept outputs are overwritten by the next block: copy what is kept.
        arrays = (res.x, res.p_packed, res.sample_status, res.sample_nis, res.epoch_nis)
        parts.append(tuple(a.copy() for a in arrays))
    a0, a1 = int(sb.stream.first[0]), int(sb.stream.first[-1])
    for i, want in enumerate(
        (whole.x, whole.p_packed, whole.sample_status[a0:a1], whole.sample_nis[a0:a1],
         whole.epoch_nis)
    ):  # fmt: skip
        np.testing.assert_array_equal(np.concatenate([p[i] for p in parts]), want)


@pytest.mark.parametrize("method", ["ekf", "ukf"])
def test_lean_stepper_keeps_the_asked_covariances(tiny, method: str) -> None:  # type: ignore[no-untyped-def]
    # Live outputs: the same means, covariances only at the asked rows and each block's
    # last, nothing of the prediction kept.
    shot, atm, sb = tiny
    model = _model("imu", shot, sb)
    prior = _prior("imu", shot, atm, sb)
    whole = run_filter(model, sb.stream, prior, method=method)
    stepper = Stepper.start(model, sb.stream, prior, method, reuse_outputs=True, lean=True)
    k0 = 0
    for k1 in (7, 30, sb.stream.n_epochs):
        asked = np.arange(0, k1 - k0, 5)
        res = stepper.advance(sb.stream, prior, k1, asked)
        np.testing.assert_array_equal(res.x, whole.x[k0:k1])
        for r in {*asked.tolist(), k1 - k0 - 1}:
            np.testing.assert_array_equal(res.p_packed[r], whole.p_packed[k0 + r])
        assert res.x_pred.shape[0] == 0 and res.q.shape[0] == 0
        k0 = k1


@pytest.mark.parametrize("method", ["ekf", "ukf"])
def test_no_nan_leaves_the_filter(tiny, method: str) -> None:  # type: ignore[no-untyped-def]
    """A non-finite reading that is not marked unusable stops the filter, naming the epoch."""
    shot, atm, sb = tiny
    p = sb.stream.p_pa.copy()
    p[120] = np.nan
    stream = dataclasses.replace(sb.stream, p_pa=p)
    model = _model("ncr", shot, sb, gate=0.0)
    prior = _prior("ncr", shot, atm, sb)
    k = int(sb.stream.epoch_of_sample()[120])
    with pytest.raises(FilterDivergenceError, match=f"epoch {k} "):
        run_filter(model, stream, prior, method=method)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["ekf", "ukf"])
def test_lost_frames_and_corrupt_words(method: str) -> None:
    """Radio-link faults: lost frames (variable steps), bit flips on taps and IMU words.

    Through the smoothing job (the path production runs: the shot's noise, its
    transducers' static error, the model calibration): every corrupt tap word that
    stands out is gated and counted, IMU spikes are dropped, and the smoothed flight
    stays within its sigmas.
    """
    from cevkf.pipeline.evaluation.scoring import score_smoother
    from cevkf.pipeline.offline.smooth_job import run_smooth

    cfg = SimConfig()
    tel = dataclasses.replace(cfg.telemetry, duration_s=0.08, record_start_s=0.1,
                              dropout_rate_per_s=60.0, bit_error_probability=2e-3)  # fmt: skip
    shot = simulate_shot(load_layout("9tap"), dataclasses.replace(cfg, telemetry=tel), 3,
                         pressure_truth="table").shot  # fmt: skip
    assert shot.meta.telemetry["frames_lost"] > 20
    run = run_smooth(shot, method=method)
    sb = run.build
    assert np.max(np.diff(sb.stream.epoch_t_s)) > 5 / 11500.0  # bursts of lost frames
    assert sb.imu is not None and sum(r.spikes for r in sb.imu.channels.values()) > 0
    assert int(np.sum(run.filtered.sample_status == STATUS_GATED)) > 0
    sc = score_smoother(run, shot).flight
    assert np.all(sc.within_3sigma >= 0.95), sc.within_3sigma
    assert np.degrees(sc.rms[1]) < 0.3 and np.degrees(sc.rms[2]) < 0.3


BURST_CELLS = [("ekf", True, 1), ("ekf", True, 3), ("ekf", False, 1), ("ekf", False, 3),
               ("ukf", True, 1), ("ukf", False, 3)]  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(("method", "imu", "seed"), BURST_CELLS)
def test_bursts_of_lost_frames(seed: int, method: str, imu: bool) -> None:
    """Frames lost in bursts of 40 on average (31-35 ms gaps at 2300 Hz), through the
    smoothing job: every variant keeps the flight, within its sigmas. Measured before the
    IMU inputs' hold drift and the iterated update after a wide prediction (seed 2 of
    ``cevkf simulate --rate 2300`` with such bursts): IMU-aided smoother alpha 14 deg RMS,
    47 % within 3 sigma; pressure-only 10^4 deg."""
    from cevkf.pipeline.evaluation.scoring import score_smoother
    from cevkf.pipeline.offline.smooth_job import run_smooth

    cfg = SimConfig()
    tel = dataclasses.replace(cfg.telemetry, duration_s=0.15, record_start_s=0.2,
                              frame_rate_hz=2300.0, dropout_rate_per_s=20.0,
                              dropout_mean_frames=40.0, bit_error_probability=0.0)  # fmt: skip
    shot = simulate_shot(load_layout("9tap"), dataclasses.replace(cfg, telemetry=tel), seed,
                         pressure_truth="table").shot  # fmt: skip
    run = run_smooth(shot, method=method, imu=imu)
    assert np.max(np.diff(run.build.stream.epoch_t_s)) > 0.03
    sc = score_smoother(run, shot).flight
    assert np.all(sc.within_3sigma >= 0.95), sc.within_3sigma
    assert np.degrees(np.max(sc.rms[1:])) < 1.0, np.degrees(sc.rms)


def _gapped(seed: int):  # type: ignore[no-untyped-def]
    """30 ms at 2300 Hz whose frames are lost in bursts (the seed's longest: 9-18 ms)."""
    cfg = SimConfig()
    tel = dataclasses.replace(cfg.telemetry, duration_s=0.03, record_start_s=0.1,
                              frame_rate_hz=2300.0, dropout_rate_per_s=40.0,
                              dropout_mean_frames=25.0, bit_error_probability=0.0)  # fmt: skip
    pc = dataclasses.replace(cfg.pressure, static_error=False)
    shot = simulate_shot(load_layout("9tap"), dataclasses.replace(cfg, telemetry=tel, pressure=pc),
                         seed, pressure_truth="table").shot  # fmt: skip
    atm = shot_atmosphere(shot)
    return shot, atm, build_stream(shot, atm)


@pytest.mark.parametrize("seed", [8, 17])
@pytest.mark.parametrize("kind", ["ncr", "ncr+eps+kappa"])
@pytest.mark.parametrize("method", ["ekf", "ukf"])
def test_after_a_gap_the_pressure_only_filter_finds_the_flight_as_filterpy(
    seed: int, kind: str, method: str
) -> None:
    """A burst of lost frames leaves the pressure-only prediction wide (alpha, beta barely
    known): the epoch after it is solved to its a posteriori minimum, the same in both
    engines, and the flight is found again: the flow angles there are the epoch's own
    least-squares fit (a multi-start Levenberg-Marquardt with the calibration the filter
    had before the gap: ``initial.fit_epoch``) within the posterior's 3 sigma, and the
    truth is within them (or no further than before the gap). Measured before the
    iterated update: the filter lost the flight for good, alpha off by 10^4 degrees."""
    from cevkf.estimators.ekf import WIDE_SIGMA_RAD
    from cevkf.estimators.initial import fit_epoch
    from cevkf.pipeline.quality.metrics import truth_flight

    shot, atm, sb = _gapped(seed)
    t = sb.stream.epoch_t_s
    g = int(np.argmax(np.diff(t))) + 1  # the epoch after the longest gap
    assert t[g] - t[g - 1] > 8e-3
    model = _model(kind, shot, sb)
    prior = _prior(kind, shot, atm, sb)
    a = run_filter(model, sb.stream, prior, method=method)
    b = run_filter(model, sb.stream, prior, method=method, engine="filterpy")
    lead = model.state.lead
    dt = t[g] - t[g - 1]
    phi = np.eye(lead)
    phi[:3, 3:] = dt * np.eye(3)  # nearly constant rates
    p_prev = _full(a.p_packed[g - 1], model.state.n)[:lead, :lead]
    p_pred = phi @ p_prev @ phi.T + a.q[g]
    assert np.sqrt(p_pred[1, 1]) > WIDE_SIGMA_RAD  # the iterated update is exercised
    n = model.state.n
    for k in range(sb.stream.n_epochs):
        pb = _full(b.p_packed[k], n)
        sig = np.sqrt(np.diag(pb))
        assert np.all(np.abs(a.x[k] - b.x[k]) <= 1e-8 * np.maximum(np.abs(b.x[k]), sig)), k
        assert np.all(np.abs(_full(a.p_packed[k], n) - pb) <= 1e-8 * np.outer(sig, sig)), k
    assert np.array_equal(a.sample_status, b.sample_status)
    sig = np.sqrt(a.lead_covariances()[g, [1, 2], [1, 2]])
    cal = model.state.cal
    ls = np.array(fit_epoch(model, sb.stream, g, a.x[g - 1, cal:]))
    assert np.all(np.abs(a.x[g, 1:3] - ls[1:3]) < 3 * sig), (a.x[g, 1:3], ls[1:3], sig)
    # Not further from the truth, in sigmas, than the filter was before the gap (on a
    # 30-ms record with white noise the pressure-only filters are not always within 3
    # sigma even there: the UKF's alpha 5 sigma off for seed 17, measured).
    truth = truth_flight(shot, t)
    z = np.abs(a.x[:, 1:3] - truth[:, 1:3]) / np.sqrt(a.lead_covariances()[:, [1, 2], [1, 2]])
    assert z[g].max() < max(3.0, 1.25 * z[:g].max()), (z[g], z[:g].max())
