"""The smoothing job: shot -> sample stream -> EKF/UKF + RTS smoother -> output files.

The estimators see the same epochs as the batch method (one per telemetry
frame, at the frame's mean tap sample time), the batch method's a priori
(calibration of every tap, radar Mach, optional flow-angle priors from the
prior file) and the same pressure model. The IMU-aided process model is the
default when the shot has gyros and accelerometers on all three axes.
"""

from __future__ import annotations

import dataclasses
import json
import platform
import resource
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cevkf.aerodb import bind, load_database
from cevkf.atmosphere import AtmosphereModel
from cevkf.core.types import FloatArray
from cevkf.estimators.batch import Prior
from cevkf.estimators.consider import Hold
from cevkf.estimators.ekf import STATUS_GATED, STATUS_UNUSABLE, STATUS_USED
from cevkf.estimators.sequential import (
    FilterModel,
    FilterResult,
    FlightEstimate,
    SmootherResult,
    flight_estimate,
    flight_means,
    hold_parameters,
    initial_prior,
    smooth,
    smooth_about,
)
from cevkf.estimators.statespace import KIND_IMU, KIND_NCR
from cevkf.estimators.stream import SampleStream
from cevkf.pipeline.inputs.ambient import shot_atmosphere
from cevkf.pipeline.inputs.stream_build import StreamBuild, build_stream
from cevkf.pipeline.models.filter_setup import filter_model, imu_aided
from cevkf.pipeline.models.model_error import (
    OUTCOME_MISFIT,
    ModelCalibration,
    ModelErrorOptions,
    model_error_hold,
    quantisation_factor,
    tap_steps,
    widened,
)
from cevkf.pipeline.models.priors import (
    apply_transducer_prior,
    build_prior,
    radar_fix_sigma,
    read_prior_file,
)
from cevkf.pipeline.models.static_error import (
    instant_readings,
    line_shape_cross,
    local_line_columns,
    local_prior,
    nominal_calibration,
    outer_sum,
    perturbed_readings,
    shape_terms,
    static_error_covariance,
)
from cevkf.pipeline.offline.batch_job import (
    INSTANT_TIME,
    correlation_columns,
    instant_frames,
    shift_consider,
)
from cevkf.pipeline.quality.consistency import (
    gate_notes,
    nis_allowed_interval,
    nis_notes,
    nis_statistics,
    truth_notes,
    truth_scores,
)
from cevkf.pipeline.quality.metrics import truth_flight
from cevkf.pipeline.quality.radar_check import radar_agreement, radar_notes
from cevkf.shot.checks import check_shot
from cevkf.shot.model import Shot
from cevkf.tables import atomic_path, json_default, write_csv_atomic

# Pass limits: most shots settle in 4-6 IMU-aided passes; the pressure-only model starts
# far off (no kinematics) and took 10-18 on 0.15-0.3-s shots (5 left every one of 48 grid
# shots unsettled, with 34-62 % of alpha within 3 sigma on the worst; settled, three of
# the four worst had every instant within 3 sigma).
DEFAULT_ITERATIONS = {KIND_IMU: 12, KIND_NCR: 30}
# The passes an engine supports, where it is limited: filterpy's filters run once (the
# iterated smoothers re-linearise about a trajectory, which they do not).
ENGINE_ITERATIONS = {"filterpy": 1}
# Settled when a whole Gauss-Newton step moves no smoothed state by more than this many of
# its sigmas (and does not raise the cost): far below anything reported. ``cevkf check``
# iterates to 1e-9 for its comparison with the whole-trajectory solution.
ITERATION_TOL_SIGMA = {KIND_IMU: 1e-2, KIND_NCR: 1e-3}


def settle_note(sm: SmootherResult, passes: int) -> str:
    """The warning of an iterated smoother that did not settle: why, its last step and cost."""
    last = sm.history[-1] if sm.history else None
    tail = (
        f": its last pass moved a state by {last.step_sigma:.2g} sigma (step length "
        f"{last.step_length:g}), cost {last.cost:.8g} -> {last.cost_after:.8g}"
        if last is not None
        else ""
    )
    return (
        f"the iterated smoother did not settle within {passes} linearisations "
        f"({sm.criterion}){tail}; its estimates are those of its last pass"
    )


@dataclass(frozen=True)
class StaticConsider:
    """Consider covariances of the taps' static-error shape (``n_terms`` components).

    ``filtered`` and ``smoothed`` (K, 3, 3) for (M, alpha, beta) at every epoch,
    ``calibration`` (2n, 2n) for the taps' scales and biases.
    """

    filtered: FloatArray
    smoothed: FloatArray
    calibration: FloatArray
    n_terms: int


@dataclass(frozen=True)
class SmoothRun:
    """Everything a smoothing job produced."""

    build: StreamBuild
    prior: Prior
    mach_source: str
    model: FilterModel
    filtered: FilterResult
    smoothed: SmootherResult
    timings_s: dict[str, float]
    notes: list[str] = field(default_factory=list)
    model_calibration: ModelCalibration | None = None
    # The filter and smoother as run, before the model parameters were held (what the
    # internal consistency checks examine); None when nothing was held.
    estimated: tuple[FilterResult, SmootherResult] | None = None
    # Covariance of the taps' local lines against their own (static error; zeros if none).
    static_cov: FloatArray | None = None
    # Consider covariances of the static error's shape (None: not considered).
    static_consider: StaticConsider | None = None
    # The consistency statistics (pipeline.quality.consistency) as summary.json stores them.
    consistency: dict[str, Any] = field(default_factory=dict)
    # Pressure-only: the a priori sigma of the stagnation-point shift, which the pressures
    # cannot tell from the flow angles' scale, carried as consider covariance (0: none).
    shift_sigma: float = 0.0
    # The noise's low-frequency excess over white (quantisation), which widens the noise
    # part of the calibration's and the model parameters' covariance (1: none).
    noise_factor: float = 1.0

    def local_calibration(self) -> tuple[FloatArray, FloatArray]:
        """Smoothed local lines (s..., b...) of the taps and their covariance (its noise part
        widened by the quantisation's low-frequency excess, :attr:`noise_factor`)."""
        cal = self.model.state.cal
        cov = widened(self.smoothed.p_first[cal:, cal:], self.prior.g_covariance(),
                      self.noise_factor)  # fmt: skip
        return self.smoothed.x[0, cal:], cov

    def calibration(self) -> tuple[FloatArray, FloatArray]:
        """Smoothed tap scales and biases (s..., b...) and their covariance against the
        transducers' own calibration (:mod:`cevkf.pipeline.models.static_error`)."""
        g, cov = self.local_calibration()
        if self.static_consider is not None:
            cov = cov + self.static_consider.calibration
        if self.static_cov is None:
            return g, cov
        est = np.ones(g.shape[0], dtype=bool)
        return nominal_calibration(g, cov, self.prior, self.static_cov, est)

    @property
    def as_run(self) -> tuple[FilterResult, SmootherResult]:
        """The filter and smoother results as the estimators produced them."""
        return self.estimated or (self.filtered, self.smoothed)

    @property
    def filtered_flight(self) -> FlightEstimate:
        """Causal (M, alpha, beta) and covariances."""
        est = flight_estimate(
            self.model.state, self.build.stream, self.filtered.x, self.filtered.lead_covariances()
        )
        cov = est.cov + shift_consider(est.x, self.shift_sigma) if self.shift_sigma else est.cov
        if self.static_consider is not None:
            cov = cov + self.static_consider.filtered
        return FlightEstimate(est.x, cov)

    @property
    def smoothed_flight(self) -> FlightEstimate:
        """Smoothed (M, alpha, beta) and covariances."""
        est = flight_estimate(
            self.model.state, self.build.stream, self.smoothed.x, self.smoothed.p_lead
        )
        cov = est.cov + shift_consider(est.x, self.shift_sigma) if self.shift_sigma else est.cov
        if self.static_consider is not None:
            cov = cov + self.static_consider.smoothed
        return FlightEstimate(est.x, cov)


# A smoothed stagnation-point shift beyond this many a priori sigmas has run away.
RUNAWAY_SHIFT_SIGMAS = 5.0


def runaway_shift(model: FilterModel, sm: SmootherResult) -> float | None:
    """The smoothed stagnation-point shift if it lies beyond :data:`RUNAWAY_SHIFT_SIGMAS`
    of its a priori (none estimated, or within: None)."""
    st = model.state
    if not st.kappa:
        return None
    kappa = float(sm.x[0, st.lead + st.n_eps])
    if np.isfinite(kappa) and abs(kappa) <= RUNAWAY_SHIFT_SIGMAS * model.kappa_sigma:
        return None
    return kappa


# Pressure-only, the model's error is not estimated in flight: without the IMU's kinematics
# the flow angles and the pressure model's shape trade off against each other, and the
# estimate is biased with a posterior too tight. Measured (tools/variant_matrix.py
# --durations 0.3 --rates 2300,11500 --layouts 9tap --truths table,fads --seeds 3
# --faults): the pressure-only EKF smoother calibrated, 84-85 % of instants within 3 sigma
# pooled and 40-45 % on the worst shot, mean NEES 5-10, epsilon 4-5 sigma from the
# IMU-aided estimate on a FADS shot, even on table truth (no model error at all); with the
# table taken as it is and its uncertainty considered, 100 % on every shot and alpha RMS
# 0.31-0.74 deg against 0.45-1.02. The IMU-aided model is what makes the shape observable
# (issue 21).
PRESSURE_ONLY_NOTE = (
    "pressure-only process model: the pressure model's error is not estimated in flight "
    "(without the IMU the flow angles and the model's shape are not separable: estimated, "
    "they are biased and their sigmas too tight); the table is reported as it is with its "
    "uncertainty considered (as --no-model-cal)"
)


def run_smooth(
    shot: Shot,
    *,
    method: str = "ekf",
    imu: bool | None = None,
    engine: str = "compiled",
    prior_path: str | Path | None = None,
    database: str | None = None,
    iterations: int | None = None,
    gate_nis: float = 25.0,
    model_error: ModelErrorOptions | None = None,
) -> SmoothRun:
    """Filter and smooth a shot (see the module docstring).

    ``model_error`` (default: calibrate in flight, consider what is not
    estimated) says what to do about the pressure model's error
    (:mod:`cevkf.pipeline.models.model_error`). ``iterations`` defaults to
    :data:`DEFAULT_ITERATIONS`, or to what the engine supports
    (:data:`ENGINE_ITERATIONS`: one pass for filterpy; more is a ``ValueError``).
    """
    limit = ENGINE_ITERATIONS.get(engine)
    if limit is not None and iterations is not None and iterations > limit:
        raise ValueError(f"the {engine} engine supports at most {limit} iteration(s), "
                         f"got {iterations}")  # fmt: skip
    mopt = model_error or ModelErrorOptions()
    t0 = time.perf_counter()
    doc = read_prior_file(prior_path)
    shot = apply_transducer_prior(shot, doc, prior_path)
    atmosphere = shot_atmosphere(shot)
    build = build_stream(shot, atmosphere, with_imu=imu is not False, require_imu=imu is True)
    prior, source = build_prior(
        shot, build.instants, atmosphere, doc, None if prior_path is None else Path(prior_path)
    )
    # The filter fits each tap's local line (scale and bias over this shot's pressures).
    readings = instant_readings(build.instants.y_pa, build.instants.weight)
    s_cov = static_error_covariance(shot.meta.layout, shot.meta.calibration, readings)
    prior = local_prior(prior, s_cov)
    db = load_database(database)
    pressure = bind(db, shot.meta.layout)
    # The radar Mach prior, when there is one, sets the epsilon knots' Mach range.
    mach_sigma = np.broadcast_to(np.asarray(prior.x_sigma, dtype=float), prior.x_mean.shape)[:, 0]
    prior_mach = prior.x_mean[:, 0] if np.all(np.isfinite(mach_sigma)) else None
    job_notes = []  # what the job changed of its own accord, and why
    if mopt.calibrate and not imu_aided(build, imu):
        mopt = dataclasses.replace(mopt, calibrate=False)
        job_notes.append(PRESSURE_ONLY_NOTE)
    model = filter_model(pressure, shot, build, imu=imu, gate_nis=gate_nis,
                         model_cal=mopt.model_states, stagnation_shift=mopt.stagnation_shift,
                         prior_mach=prior_mach, uncertainty=db.uncertainty,
                         shapes=mopt.shapes)  # fmt: skip
    t1 = time.perf_counter()
    iters = iterations if iterations is not None else limit or DEFAULT_ITERATIONS[model.state.kind]
    tol = ITERATION_TOL_SIGMA[model.state.kind]
    filt, sm = smooth(model, build.stream, prior, method=method, engine=engine, iterations=iters,
                      tol_sigma=tol)  # fmt: skip
    kappa = runaway_shift(model, sm)
    if kappa is not None:
        # Far outside its a priori the shift is soaking up an error of another form (a
        # table's own fit error, say), not telling a flow-angle scale: leave it out.
        job_notes.append(f"the stagnation-point shift ran away (kappa = {kappa:.3g}, a priori "
                       f"sigma {model.kappa_sigma:g}): this shot cannot tell it; smoothed "
                       "again without it (as with --no-stagnation-shift)")  # fmt: skip
        model = dataclasses.replace(model, state=dataclasses.replace(model.state, kappa=False))
        filt, sm = smooth(model, build.stream, prior, method=method, engine=engine,
                          iterations=iters, tol_sigma=tol)  # fmt: skip
    raw = (filt, sm)
    # The static error's shape: the same filter and smoother's response to each
    # one-sigma shape component (the module docstring of cevkf.pipeline.models.static_error).
    terms = shape_terms(shot.meta.layout, shot.meta.calibration, readings)
    responses = []
    iterated = iters > 1
    if iterated and terms and mopt.consider:
        # Linear responses about the converged trajectory: each perturbed pass and an
        # unperturbed one, linearised alike and over the same samples (the converged
        # gate's), differ by the linearised solution's move. For the iterated UKF too the
        # linearisation is the Jacobian's about its converged trajectory: the response to
        # a one-sigma shape term to first order, which its regressions over a posterior
        # that tight only refine at second order.
        start = initial_prior(model, build.stream, prior)
        held = filt.sample_status == STATUS_GATED
        lin_model = dataclasses.replace(model, gate_nis=0.0)
        lin_stream = dataclasses.replace(build.stream, ok=build.stream.ok & ~held)
        base_f, base_s = smooth_about(lin_model, lin_stream, prior, sm.x, start, engine=engine)
    for term in terms if mopt.consider else []:
        if iterated:
            st2 = dataclasses.replace(
                lin_stream, p_pa=perturbed_readings(lin_stream.p_pa, lin_stream.tap, term)
            )
            f2, s2 = smooth_about(lin_model, st2, prior, sm.x, start, engine=engine)
            responses.append((filt.x + (f2.x - base_f.x), sm.x + (s2.x - base_s.x)))
        else:
            st2 = dataclasses.replace(
                build.stream, p_pa=perturbed_readings(build.stream.p_pa, build.stream.tap, term)
            )
            f2, s2 = smooth(model, st2, prior, method=method, engine=engine, iterations=iters,
                            tol_sigma=tol)  # fmt: skip
            responses.append((f2.x, s2.x))
    extra0 = outer_sum([s2x[0] - sm.x[0] for _, s2x in responses]) if responses else None
    stream = build.stream
    predicted = stream.p_pa - sample_residuals_at(model, stream, prior, sm.x)
    noise = quantisation_factor(tap_steps(shot), np.asarray(model.noise_sigma_pa, dtype=float),
                                stream.t_s, stream.tap, stream.p_pa, predicted,
                                stream.ok)  # fmt: skip
    misfit = correction_misfit(model, filt, build, shot) if mopt.calibrate else None
    hold_opt = mopt if misfit is None else dataclasses.replace(mopt, calibrate=False, consider=True)
    hold, calibration = model_error_hold(model, filt, sm, hold_opt, extra0, noise)
    if misfit is not None:
        calibration = dataclasses.replace(calibration, outcome=OUTCOME_MISFIT)
        job_notes.append(misfit)
    filt_h, sm_held = hold_parameters(filt, sm, hold)
    assert sm_held is not None
    st = model.state
    if st.n_model:
        # The correction's effect: the same run with every model parameter at zero.
        idx = np.arange(st.lead, st.lead + st.n_model)
        _, sm_table = hold_parameters(filt, sm, Hold(idx, np.zeros(idx.size),
                                                     np.zeros((idx.size, idx.size))))  # fmt: skip
        assert sm_table is not None
        calibration = calibration.with_flight_effect(
            flight_means(st, build.stream, sm_held.x)[0],
            flight_means(st, build.stream, sm_table.x)[0],
        )
    consider = None
    if responses:
        consider = _static_consider(model, build, filt, sm, filt_h, sm_held, hold, responses,
                                    terms)  # fmt: skip
    estimated = None if sm_held is sm else raw
    filt, sm = filt_h, sm_held
    t2 = time.perf_counter()
    notes = [*check_shot(shot), *build.notes, *job_notes]
    if iters > 1 and not sm.converged:
        notes.append(settle_note(raw[1], iters))
    timings = {"prepare_s": t1 - t0, "filter_and_smoother_s": t2 - t1, "filter_s": filt.timing_s}
    notes += calibration.notes()
    shift_sigma = 0.0
    if model.state.kind != KIND_IMU and mopt.consider and mopt.stagnation_shift:
        shift_sigma = float(db.uncertainty.stagnation_shift_sigma)
    run = SmoothRun(build, prior, source, model, filt, sm, timings, notes, calibration,
                    estimated, s_cov, consider, shift_sigma=shift_sigma,
                    noise_factor=noise)  # fmt: skip
    run.consistency.update(consistency_of(run, shot, atmosphere, radar_fix_sigma(doc)))
    return run


def correction_misfit(
    model: FilterModel, filt: FilterResult, build: StreamBuild, shot: Shot
) -> str | None:
    """Why the in-flight correction is not to be trusted, or None when it fits.

    With the model parameters estimated, the filter's NIS / dof is a goodness-of-fit
    test of the whole model family: above the band the shot's noise and static error
    allow (:func:`~cevkf.pipeline.quality.consistency.nis_allowed_interval`), the residuals
    hold an error the family cannot describe (a table's own per-tap fit error, say).
    Estimating the family's parameters then bends the flow angles to fit what they
    cannot: measured on the ``series`` table over Newtonian truth, alpha 0.77 deg RMS
    with 13 % of instants within 3 sigma, against 0.077 deg and 99.8 % with the table
    taken as it is and its uncertainty considered. So the job reports the latter.
    """
    if not model.state.n_model:
        return None
    nis = nis_statistics(filt)
    _lo, hi, _share = nis_allowed_interval(nis, build.instants, shot)
    value = float(nis["nis_per_dof"])
    if not value > hi:
        return None
    return (
        f"with the pressure-model error estimated the causal filter's NIS / dof is {value:.3f}, "
        f"above the {hi:.3f} the noise and static error allow: the model error is not of a form "
        "the estimators carry (docs/model_error.md), and fitting it would bend the flow angles; "
        "the table is reported as it is with its uncertainty considered (as --no-model-cal)"
    )


def consistency_of(
    run: SmoothRun, shot: Shot, atmosphere: AtmosphereModel, fix_sigma: float
) -> dict[str, Any]:
    """The run's consistency statistics; every one outside its band becomes a note.

    ``atmosphere`` (the shot's, as the run used it) and ``fix_sigma`` (one radar fix's
    Mach sigma) are for the check of the smoother's Mach against the radar's
    (:mod:`cevkf.pipeline.quality.radar_check`)."""
    nis = nis_statistics(run.filtered)
    lo, hi, share = nis_allowed_interval(nis, run.build.instants, shot)
    run.notes.extend(nis_notes(nis, lo, hi, f"causal {run.filtered.method.upper()}"))
    run.notes.extend(gate_notes(run.filtered.sample_status, run.build.stream.epoch_t_s))
    out: dict[str, Any] = {
        "nis_per_dof": nis["nis_per_dof"],
        "nis_per_dof_allowed": [lo, hi],
        "static_error_share": share,
        "fraction_of_epochs_in_95_bounds": nis["fraction_of_epochs_in_95_bounds"],
    }
    sm = run.smoothed_flight
    agree = radar_agreement(shot, atmosphere, run.build.stream.epoch_t_s, sm.x[:, 0],
                            np.sqrt(np.maximum(sm.cov[:, 0, 0], 0.0)), fix_sigma)  # fmt: skip
    run.notes.extend(radar_notes(agree, "smoother"))
    out["radar_mach"] = None if agree is None else agree.as_dict()
    if shot.truth is not None:
        truth = truth_flight(shot, run.build.stream.epoch_t_s)
        scores = truth_scores({"smoother": sm, "causal filter": run.filtered_flight}, truth)
        run.notes.extend(truth_notes(scores))
        out["against_truth"] = scores
    return out


def _static_consider(
    model: FilterModel,
    build: StreamBuild,
    filt: FilterResult,
    sm: SmootherResult,
    filt_h: FilterResult,
    sm_h: SmootherResult,
    hold: Hold,
    responses: list[tuple[FloatArray, FloatArray]],
    terms: list[Any],
) -> StaticConsider:
    """Consider covariances of the outputs from the responses to each shape term.

    The responses are held like the run itself, with the run's covariances (the
    linearised map), so they are what the reported estimates would have moved. The
    calibration's also carries the shapes' correlation with the local lines' shift
    (:func:`cevkf.pipeline.models.static_error.line_shape_cross`).
    """
    st = model.state

    def flight(x: FloatArray) -> FloatArray:
        return flight_means(st, build.stream, x)[0]

    f0, s0 = flight(filt_h.x), flight(sm_h.x)
    d_f, d_s, d_g = [], [], []
    for fx, sx in responses:
        # Held where this response's own estimate puts the values (the models' average).
        moved = hold.moved(sx[0, hold.index] - sm.x[0, hold.index])
        fh, shh = hold_parameters(
            dataclasses.replace(filt, x=fx), dataclasses.replace(sm, x=sx), moved
        )
        assert shh is not None
        d_f.append(flight(fh.x) - f0)
        d_s.append(flight(shh.x) - s0)
        d_g.append(shh.x[0, st.cal :] - sm_h.x[0, st.cal :])
    cal = outer_sum(d_g) + line_shape_cross(terms, d_g, st.n_taps)
    return StaticConsider(outer_sum(d_f), outer_sum(d_s), cal, len(responses))


def _estimates_frame(
    run: SmoothRun, shot: Shot, est: FlightEstimate, status: np.ndarray
) -> pd.DataFrame:
    stream = run.build.stream
    epoch = stream.epoch_of_sample()
    used = np.bincount(epoch[status == STATUS_USED], minlength=stream.n_epochs)
    sig = est.sigma
    frame, t_frame = instant_frames(shot, run.build.groups)
    return pd.DataFrame(
        {
            "t_s": stream.epoch_t_s,
            "frame": frame,
            "t_frame_s": t_frame,
            "mach": est.x[:, 0],
            "alpha_deg": np.degrees(est.x[:, 1]),
            "beta_deg": np.degrees(est.x[:, 2]),
            "mach_sigma": sig[:, 0],
            "alpha_sigma_deg": np.degrees(sig[:, 1]),
            "beta_sigma_deg": np.degrees(sig[:, 2]),
            "taps_used": used,
            "valid": np.isfinite(est.x).all(axis=1),
            **correlation_columns(est.cov),
        }
    )


def write_smooth_outputs(
    run: SmoothRun, shot: Shot, out: str | Path, extra: dict[str, Any]
) -> dict[str, Any]:
    """Write ``estimates.csv``, ``filtered.csv``, ``taps.csv``, ``residuals.csv``, ``nis.csv``,
    ``imu.csv``, ``model.csv``, ``summary.json``.

    ``residuals.csv`` has the columns of the batch job's (one row per instant, the
    smoothed residual of every tap, empty where the sample was not used);
    ``nis.csv`` the causal filter's normalised innovations squared per instant and
    their degrees of freedom (the measurements used).

    ``out`` is written file by file (the command line hands in a staging
    directory that replaces a previous result set only as a whole).
    """
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    filt, sm, st = run.filtered, run.smoothed, run.model.state
    status = filt.sample_status
    smoothed = _estimates_frame(run, shot, run.smoothed_flight, status)
    write_csv_atomic(smoothed, out_dir / "estimates.csv")
    write_csv_atomic(
        _estimates_frame(run, shot, run.filtered_flight, status), out_dir / "filtered.csv"
    )
    layout = shot.meta.layout
    n, lead = layout.n_taps, st.lead
    g, g_cov = run.calibration()
    gs = np.sqrt(np.maximum(np.diag(g_cov), 0.0))
    stream = run.build.stream
    resid = _smoothed_residuals(run)
    taps = pd.DataFrame(
        {
            "tap": list(layout.tap_ids),
            "scale": g[:n],
            "scale_sigma": gs[:n],
            "bias_pa": g[n:],
            "bias_sigma_pa": gs[n:],
            **local_line_columns(run.local_calibration(), shot.meta.calibration, layout),
            "residual_rms_pa": [
                float(np.sqrt(np.mean(resid[(stream.tap == j) & (status == STATUS_USED)] ** 2)))
                if np.any((stream.tap == j) & (status == STATUS_USED))
                else np.nan
                for j in range(n)
            ],
            "samples_used": [
                int(np.sum((stream.tap == j) & (status == STATUS_USED))) for j in range(n)
            ],
            "samples_gated": [
                int(np.sum((stream.tap == j) & (status == STATUS_GATED))) for j in range(n)
            ],
            "samples_unusable": [
                int(np.sum((stream.tap == j) & (status == STATUS_UNUSABLE))) for j in range(n)
            ],
        }
    )
    write_csv_atomic(taps, out_dir / "taps.csv")
    frame = smoothed["frame"].to_numpy()
    res = np.full((stream.n_epochs, n), np.nan)
    use = status == STATUS_USED
    res[stream.epoch_of_sample()[use], stream.tap[use]] = resid[use]
    write_csv_atomic(
        pd.DataFrame(
            {
                "t_s": stream.epoch_t_s,
                "frame": frame,
                **{f"{t}_residual_pa": res[:, j] for j, t in enumerate(layout.tap_ids)},
            }
        ),
        out_dir / "residuals.csv",
    )
    write_csv_atomic(
        pd.DataFrame(
            {
                "t_s": stream.epoch_t_s,
                "frame": frame,
                "nis": np.where(filt.epoch_m > 0, filt.epoch_nis, np.nan),
                "nis_dof": filt.epoch_m,
            }
        ),
        out_dir / "nis.csv",
    )
    mc = run.model_calibration
    if mc is not None and mc.names:
        write_csv_atomic(mc.to_frame(), out_dir / "model.csv")
    if st.kind == KIND_IMU:
        names = st.names(layout.tap_ids)[6:lead]
        sig0 = np.sqrt(np.maximum(np.diag(sm.p_first)[6:lead], 0.0))
        write_csv_atomic(
            pd.DataFrame({"state": names, "value": sm.x[0, 6:lead], "sigma": sig0}),
            out_dir / "imu.csv",
        )
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    imu = run.build.imu
    summary = {
        "shot": shot.meta.shot_id,
        "method": filt.method,
        "engine": filt.engine,
        "process_model": "imu" if st.kind == KIND_IMU else "ncr",
        "state": st.names(layout.tap_ids),
        "mach_prior_source": run.mach_source,
        "instant_time": INSTANT_TIME,
        "smoother_iterations": sm.iterations,
        "smoother_converged": sm.converged,
        "smoother_stopped": sm.criterion,
        # Every linearisation: the whole-trajectory cost before and after, the largest
        # move in sigmas, the fraction of the Gauss-Newton step taken, the gated samples.
        "smoother_passes": [h.as_dict() for h in sm.history],
        "epochs": stream.n_epochs,
        "samples": stream.n_samples,
        "samples_used": int(np.sum(status == STATUS_USED)),
        "samples_rejected_by_nis_gate": int(np.sum(status == STATUS_GATED)),
        "samples_unusable": int(np.sum(status == STATUS_UNUSABLE)),
        "nis_gate": run.model.gate_nis,
        "nis": nis_statistics(filt),
        # What cevkf check accepts: the chi-square interval widened for the noise figure's
        # tolerance and the static error's share (pipeline.quality.consistency).
        "nis_allowed": {
            "nis_per_dof_interval": run.consistency.get("nis_per_dof_allowed"),
            "static_error_share": run.consistency.get("static_error_share"),
        },
        "consistency": run.consistency,
        "model_error": None if mc is None else mc.summary(),
        "imu_channels": (
            {
                k: {
                    "channel": r.name,
                    "noise_sigma": r.sigma,
                    "rate_hz": r.rate_hz,
                    "saturated": r.saturated,
                    "spikes_dropped": r.spikes,
                }
                for k, r in imu.channels.items()
            }
            if imu is not None
            else None
        ),
        "timings_s": {**run.timings_s, "smoother_s": sm.timing_s},
        "peak_rss_mb": peak_kb / 1024.0 if sys.platform != "darwin" else peak_kb / 2**20,
        "warnings": run.notes,
        "python": platform.python_version(),
        **extra,
    }
    with atomic_path(out_dir / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2, default=json_default) + "\n")
    return summary


def _smoothed_residuals(run: SmoothRun) -> FloatArray:
    """Every sample's reading minus its prediction from the smoothed state (Pa)."""
    return sample_residuals_at(run.model, run.build.stream, run.prior, run.smoothed.x)


def sample_residuals_at(
    model: FilterModel, stream: SampleStream, prior: Prior, x: FloatArray
) -> FloatArray:
    """Every sample's reading minus its prediction from the states ``x`` (K, n) (Pa)."""
    from cevkf.estimators.ekf import sample_residuals
    from cevkf.estimators.filtermodel import kernel_inputs, measurement_tuple

    ki = kernel_inputs(model, stream, prior)
    out = np.empty(stream.n_samples)
    sample_residuals(ki.kind, ki.lead, ki.n_taps, ki.scales, measurement_tuple(ki), ki.ep_first,
                     ki.seg_t, ki.seg_u, np.ascontiguousarray(x), out)  # fmt: skip
    return out


def flight_error_table(run: SmoothRun, shot: Shot) -> pd.DataFrame | None:
    """Error of the smoothed and filtered estimates against truth (simulated shots only)."""
    if shot.truth is None:
        return None
    tr = shot.truth
    t = run.build.stream.epoch_t_s
    truth = np.column_stack([np.interp(t, tr.t_s, v) for v in (tr.mach, tr.alpha_rad, tr.beta_rad)])
    rows = []
    for label, est in (("smoother", run.smoothed_flight), ("filter", run.filtered_flight)):
        e = est.x - truth
        rows.append(
            {
                "estimator": label,
                "mach_rms": float(np.sqrt(np.mean(e[:, 0] ** 2))),
                "alpha_rms_deg": float(np.degrees(np.sqrt(np.mean(e[:, 1] ** 2)))),
                "beta_rms_deg": float(np.degrees(np.sqrt(np.mean(e[:, 2] ** 2)))),
                **{
                    f"{q}_within_3sigma": float(np.mean(np.abs(e[:, c]) <= 3 * est.sigma[:, c]))
                    for c, q in enumerate(("mach", "alpha", "beta"))
                },
            }
        )
    return pd.DataFrame(rows)
