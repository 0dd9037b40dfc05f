"""The batch job: shot -> synchronised pressures -> batch estimator -> output files.

Which instant a row is. The taps of one PCM minor frame form one instant. Its
time ``t_s`` is the **mean of the taps' own sample times** in that frame (the
taps are sampled one word after another, so ``t_s`` lies a fraction of a frame
after the frame starts: 0.11 ms for the default 9-tap frame at 11.5 kHz).
``frame`` numbers the minor frames from the record start, and ``t_frame_s`` is
that frame's start time: for a simulated shot exactly the ``t_s`` of the
matching ``truth.csv`` row (truth is tabulated at frame starts), so
``estimates.merge(truth, left_on="t_frame_s", right_on="t_s")`` joins them row
for row; :func:`truth_at_estimates` interpolates the truth to ``t_s`` instead,
the right comparison for the estimate itself.
"""

from __future__ import annotations

import dataclasses
import json
import platform
import resource
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cevkf.aerodb import bind, load_database
from cevkf.atmosphere import AtmosphereModel
from cevkf.core.types import FloatArray
from cevkf.errors import NotConvergedError, is_number
from cevkf.estimators.batch import (
    BatchOptions,
    BatchSolution,
    EstimationWarning,
    ModelParameters,
    PressureData,
    Prior,
    initial_mach,
    linear_responses,
    solve_batch,
)
from cevkf.estimators.sequential import FlightEstimate
from cevkf.pipeline.inputs.ambient import flight_ambient, shot_atmosphere
from cevkf.pipeline.inputs.frames import FrameGroups, group_frames, tap_samples
from cevkf.pipeline.models.model_error import (
    SHAPE_KNOT_SPACING,
    ModelCalibration,
    ModelErrorOptions,
    decide,
    epsilon_knots,
    hold_batch,
    off_calibration,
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
    shape_terms,
    static_error_covariance,
)
from cevkf.pipeline.quality.consistency import truth_notes, truth_scores
from cevkf.pipeline.quality.metrics import truth_flight
from cevkf.pipeline.quality.radar_check import radar_agreement, radar_notes
from cevkf.pressure import PressureModel
from cevkf.progress import Task
from cevkf.shot.checks import check_shot
from cevkf.shot.model import Shot
from cevkf.tables import atomic_path, write_csv_atomic

# Gauss-Newton steps of each static-error response (estimators.batch.linear_responses):
# the first is the linear map. On a shot whose model error is well above the noise (3 %
# of Cp_max) the cost's curvature then leaves the flight's consider sigmas 46-70 % off
# (median) against six steps; two steps leave 1-4 % (at most 6 %), three at most 3 %.
RESPONSE_STEPS = 3

# What a prior-data conflict of the model parameters means for the batch solution. Random
# departures of 3 % of Cp_max (tools/model_error.py --truths perturbed --conflicts, 8
# draws): the three draws whose batch Mach or alpha was within 3 sigma on only 31-69 % of
# the instants had conflicts of 7.8-10.0 sigmas, the five honest ones 0.9-4.6; the
# IMU-aided smoother was within 3 sigma everywhere on all eight.
BATCH_CONFLICT_NOTE = (
    "without the IMU the batch method can trade such a departure against each instant's "
    "Mach and flow angles and still fit the pressures: its sigmas may be too small here; "
    "the IMU-aided smoother (cevkf smooth) tells the departure from the flight"
)

INSTANT_TIME = (
    "t_s: mean of the taps' sample times within the minor frame (the instant the estimate "
    "refers to); t_frame_s: start of that minor frame (the t_s of truth.csv for simulated "
    "shots); frame: minor-frame number from the record start"
)


def instant_frames(shot: Shot, groups: FrameGroups | None = None) -> tuple[np.ndarray, FloatArray]:
    """Minor-frame number and frame start time (s) of every instant of :func:`pressure_data`.

    The instants are the frames of :func:`cevkf.pipeline.inputs.frames.group_frames`,
    anchored on one tap channel's samples. With the shot's telemetry metadata
    (``frame_rate_hz``, ``record_start_s``, ``n_words``, ``word_slots``) the
    frame start is ``record_start_s + frame / frame_rate_hz``, the very formula
    the simulator tabulates its truth with; without it the frame rate is the
    median sample rate and frame 0 starts at the first sample.
    """
    groups = group_frames(shot) if groups is None else groups
    first = shot.channels[shot.meta.layout.tap_ids[groups.anchor]]
    t = groups.anchor_t_s
    tel = shot.meta.telemetry
    rate = tel.get("frame_rate_hz")
    if not (is_number(rate) and rate > 0):
        rate = 1.0 / float(np.median(np.diff(t))) if t.shape[0] > 1 else 1.0
    offset = 0.0
    slots = tel.get("word_slots")
    n_words = tel.get("n_words")
    if isinstance(slots, dict) and is_number(n_words) and n_words > 0:
        mine = slots.get(first.name)
        if isinstance(mine, list) and mine and is_number(mine[0]):
            offset = float(mine[0]) / (float(rate) * float(n_words))
    start = tel.get("record_start_s")
    if not is_number(start):
        start = float(t[0]) - offset
    frame = np.rint((t - offset - float(start)) * float(rate)).astype(np.int64)
    t_frame: FloatArray = float(start) + frame / float(rate)
    return frame, t_frame


def pressure_data(
    shot: Shot, atmosphere: AtmosphereModel, groups: FrameGroups | None = None
) -> PressureData:
    """Synchronise the tap channels into one row per instant: one per telemetry frame.

    The taps of one frame form an instant whatever their word offsets
    (:func:`cevkf.pipeline.inputs.frames.group_frames`), at the frame's mean tap
    sample time: every sample is used as it was taken, none is interpolated.
    A tap missing from a frame, or unusable there — saturated (at a rail) or
    out of range (beyond it by more than a few LSB: bad data) — has zero
    weight. Ambient pressure follows the radar altitude when there is radar,
    else the launch altitude.
    """
    layout = shot.meta.layout
    groups = group_frames(shot) if groups is None else groups
    _, y, usable = tap_samples(shot, groups)
    w = np.where(usable, 1.0 / layout.noise_sigma_pa[None, :] ** 2, 0.0)
    p_inf = np.asarray(flight_ambient(shot, atmosphere, groups.epoch_t_s).p_pa, dtype=float)
    return PressureData(groups.epoch_t_s, y, w, p_inf)


def stagnation_mach(shot: Shot, data: PressureData) -> FloatArray:
    """Mach from the nose tap read as a stagnation pressure (thesis figure 7.3).

    Uses the shot's a priori calibration; exact at zero incidence, low at
    incidence (the nose then sees less than the stagnation pressure).
    """
    layout = shot.meta.layout
    cal = shot.meta.calibration
    return initial_mach(data, layout.cone_rad, np.concatenate([cal.scale, cal.bias_pa]))


@dataclass(frozen=True)
class BatchRun:
    """Everything a batch job produced.

    ``notes`` are the warnings for the user: the shot's own (a short record,
    out-of-range samples, implausible levels; :func:`cevkf.shot.checks.check_shot`)
    and the estimator's (weak directions, dead taps, outliers). ``frame`` and
    ``t_frame_s`` identify each instant's minor frame (:func:`instant_frames`).
    """

    solution: BatchSolution
    data: PressureData
    prior: Prior
    mach_source: str
    model: PressureModel
    notes: list[str] = field(default_factory=list)
    frame: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    t_frame_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    model_calibration: ModelCalibration | None = None
    local_calibration: tuple[FloatArray, FloatArray] | None = None
    stagnation_shift_consider_sigma: float = 0.0
    # The consistency statistics (batch_consistency) as summary.json stores them.
    consistency: dict[str, Any] = field(default_factory=dict)


def run_batch(
    shot: Shot,
    *,
    method: str = "minvar",
    scale_bias: bool = True,
    prior_path: str | Path | None = None,
    database: str | None = None,
    options: BatchOptions | None = None,
    progress: Task | None = None,
    model_error: ModelErrorOptions | None = None,
) -> BatchRun:
    """Run the thesis's batch method on a shot.

    ``model_error`` (default: estimate the FADS epsilon with the calibration,
    consider what is not estimated; :mod:`cevkf.pipeline.models.model_error`) applies
    when the scales and biases are estimated; with them held, the model is
    taken as it is.

    Raises
    ------
    InputError
        Bad prior file, database or shot metadata (exit code 3).
    NotConvergedError
        Singular normal equations (exit code 4).
    """
    notes = check_shot(shot)
    doc = read_prior_file(prior_path)
    shot = apply_transducer_prior(shot, doc, prior_path)
    atmosphere = shot_atmosphere(shot)
    groups = group_frames(shot)
    data = pressure_data(shot, atmosphere, groups)
    frame, t_frame = instant_frames(shot, groups)
    prior, source = build_prior(
        shot, data, atmosphere, doc, None if prior_path is None else Path(prior_path)
    )
    if method == "minvar":
        for k, name in ((1, "alpha"), (2, "beta")):
            sig = float(prior.x_sigma[k])
            if np.isfinite(sig):
                n_inst = data.n_instants
                notes.append(
                    f"the {name} prior (sigma {np.degrees(sig):g} deg) is applied at each of the "
                    f"{n_inst} instants independently: on the common {name} offset it weighs "
                    f"like one observation with sigma {np.degrees(sig) / np.sqrt(n_inst):.2g} deg "
                    "and biases the estimate unless it is real knowledge at that level "
                    "(docs/batch.md)"
                )
    # The estimators fit each tap's local line (scale and bias over this shot's pressures).
    readings = instant_readings(data.y_pa, data.weight)
    s_cov = static_error_covariance(shot.meta.layout, shot.meta.calibration, readings)
    nominal_sigma = prior.g_sigma
    prior = local_prior(prior, s_cov)
    db = load_database(database)
    model = bind(db, shot.meta.layout)
    opt = options or BatchOptions()
    if not scale_bias:
        opt = BatchOptions(**{**opt.__dict__, "estimate_global": False})
    mopt = model_error or ModelErrorOptions()
    mp = None
    if mopt.model_states and opt.estimate_global:
        mach_sigma = np.broadcast_to(np.asarray(prior.x_sigma, dtype=float), prior.x_mean.shape)
        radar = prior.x_mean[:, 0] if np.all(np.isfinite(mach_sigma[:, 0])) else None
        knots = np.array(epsilon_knots(data, radar))
        s_knots = np.array(epsilon_knots(data, radar, SHAPE_KNOT_SPACING) if mopt.shapes else ())
        mp = ModelParameters(knots, np.full(knots.shape[0], db.uncertainty.epsilon_sigma),
                             s_knots, mopt.shapes if s_knots.size else 0,
                             db.uncertainty.shape_sigma)  # fmt: skip
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", EstimationWarning)
        try:
            sol = solve_batch(model, data, method=method, prior=prior, options=opt,
                              progress=progress, model_params=mp)  # fmt: skip
        except np.linalg.LinAlgError as exc:
            raise NotConvergedError(str(exc)) from None
    notes += [str(w.message) for w in caught if issubclass(w.category, EstimationWarning)]
    # The static error's shape: the same solve's response to each one-sigma shape
    # component (the module docstring of cevkf.pipeline.models.static_error).
    responses = []
    terms = shape_terms(shot.meta.layout, shot.meta.calibration, readings)
    # The response: Gauss-Newton steps of each perturbed problem from the solution, the
    # first the linear map (a new solve from the prior would end, in the flat directions
    # (epsilon, the common scale and Mach), where its stopping rule does rather than where
    # the data say). The same samples as the solution (no new outlier screening), so that
    # an instant's response is defined wherever its estimate is.
    deltas = []
    for term in terms if mopt.consider else []:
        d_pa = np.zeros_like(data.y_pa)
        d_pa[:, term.tap] = term(data.y_pa[:, term.tap])
        deltas.append(np.where(np.isfinite(d_pa), d_pa, 0.0))
    if deltas:
        try:
            responses = linear_responses(model, data, sol, deltas, method=method, prior=prior,
                                         model_params=mp, steps=RESPONSE_STEPS)  # fmt: skip
        except np.linalg.LinAlgError as exc:
            if sol.converged:
                raise NotConvergedError(f"the static error's consider responses: {exc}") from None
            # Not a minimum (least squares that cannot separate scale and bias, say): no
            # responses to take, and the callers refuse the solution as not converged.
            responses = []
    calibration = off_calibration()
    noise = _quantisation(shot, data, sol.residual_pa)
    if noise > 1.0:
        # The noise's low-frequency excess widens the noise part of the calibration's
        # covariance (as the smoothing job's; model_error.widened).
        g_prior = prior.g_covariance() if method == "minvar" else np.full_like(sol.g_cov, np.inf)
        sol = dataclasses.replace(sol, g_cov=widened(sol.g_cov, g_prior, noise))
    if mp is not None:
        extra = outer_sum([r.theta - sol.theta for r in responses]) if responses else None
        d = decide(mp.names, mp.mach, sol.theta, sol.theta_cov, mp.prior_sigma, mopt, extra,
                   noise)  # fmt: skip

        def held(x: FloatArray, g: FloatArray, theta: FloatArray) -> tuple[FloatArray, ...]:
            # A response's estimate moves the values it is held at (the models' average).
            return hold_batch(x, sol.x_cov, sol.x_theta_cov, g, sol.g_cov, sol.g_theta_cov,
                              theta, sol.theta_cov, d.moved(theta - sol.theta))  # fmt: skip

        x, x_cov, g, g_cov = held(sol.x, sol.g, sol.theta)
        # The correction's effect: the same solution with every model parameter at zero.
        m = sol.theta.shape[0]
        at_table = dataclasses.replace(d, held=np.arange(m), value=np.zeros(m),
                                       cov=np.zeros((m, m)), response=None)  # fmt: skip
        x_table = hold_batch(sol.x, sol.x_cov, sol.x_theta_cov, sol.g, sol.g_cov, sol.g_theta_cov,
                             sol.theta, sol.theta_cov, at_table)[0]  # fmt: skip
        moved = [held(r.x, r.g, r.theta) for r in responses]
        d_x, d_g = [m[0] - x for m in moved], [m[2] - g for m in moved]
        sol = dataclasses.replace(sol, x=x, x_cov=x_cov, g=g, g_cov=g_cov)
        calibration = d.calibration.with_flight_effect(x, x_table)
        conflict = calibration.prior_conflict_notes()
        if conflict:
            notes += [*conflict, BATCH_CONFLICT_NOTE]
    else:
        d_x, d_g = [r.x - sol.x for r in responses], [r.g - sol.g for r in responses]
    if responses:
        # Instants the estimator does not estimate have no response (and no estimate).
        d_x = [np.where(np.isfinite(d), d, 0.0) for d in d_x]
        # The calibration carries the shapes' correlation with the lines' shift too.
        cross = line_shape_cross(terms, d_g, shot.meta.layout.n_taps)
        sol = dataclasses.replace(
            sol, x_cov=sol.x_cov + outer_sum(d_x), g_cov=sol.g_cov + outer_sum(d_g) + cross
        )
    kappa_sigma = 0.0
    if mopt.consider and mopt.stagnation_shift:
        kappa_sigma = db.uncertainty.stagnation_shift_sigma
        sol = dataclasses.replace(sol, x_cov=sol.x_cov + shift_consider(sol.x, kappa_sigma))
    # The fit is of the local lines; report the transducers' own (their static error).
    est = sol.g_estimated if sol.g_estimated.size else np.full(s_cov.shape[0], opt.estimate_global)
    local = (sol.g, sol.g_cov)
    g, g_cov = nominal_calibration(sol.g, sol.g_cov, prior, s_cov, est, nominal_sigma)
    sol = dataclasses.replace(sol, g=g, g_cov=g_cov)
    consistency = batch_consistency(shot, atmosphere, data, sol, radar_fix_sigma(doc), notes)
    return BatchRun(sol, data, prior, source, model, notes, frame, t_frame, calibration, local,
                    kappa_sigma, consistency)  # fmt: skip


def batch_consistency(
    shot: Shot,
    atmosphere: AtmosphereModel,
    data: PressureData,
    sol: BatchSolution,
    fix_sigma: float,
    notes: list[str],
) -> dict[str, Any]:
    """The solution's Mach against the radar's and, on a simulated shot, its errors against
    the truth (:mod:`cevkf.pipeline.quality.radar_check`,
    :mod:`cevkf.pipeline.quality.consistency`); every one outside its band becomes a note."""
    ok = sol.valid
    sig = np.sqrt(np.maximum(sol.x_cov[:, 0, 0], 0.0))
    agree = radar_agreement(shot, atmosphere, data.t_s[ok], sol.x[ok, 0], sig[ok], fix_sigma)
    notes.extend(radar_notes(agree, "batch solution"))
    out: dict[str, Any] = {"radar_mach": None if agree is None else agree.as_dict()}
    if shot.truth is not None and ok.any():
        scores = truth_scores({"batch solution": FlightEstimate(sol.x[ok], sol.x_cov[ok])},
                              truth_flight(shot, data.t_s[ok]))  # fmt: skip
        notes.extend(truth_notes(scores))
        out["against_truth"] = scores
    return out


def _quantisation(shot: Shot, data: PressureData, residual_pa: FloatArray) -> float:
    """:func:`~cevkf.pipeline.models.model_error.quantisation_factor` of the solution's fit."""
    n = data.n_taps
    usable = (data.weight > 0) & np.isfinite(residual_pa)
    return quantisation_factor(
        tap_steps(shot),
        np.asarray(shot.meta.layout.noise_sigma_pa, dtype=float),
        np.repeat(data.t_s, n),
        np.tile(np.arange(n), data.n_instants),
        data.y_pa.ravel(),
        (data.y_pa - np.where(usable, residual_pa, 0.0)).ravel(),
        usable.ravel(),
    )


def shift_consider(x: FloatArray, kappa_sigma: float) -> FloatArray:
    """Consider covariance (N, 3, 3) of the flow angles from a stagnation-point shift.

    The pressures depend on the flow angles only through ``(1 + kappa) (alpha,
    beta)`` (:mod:`cevkf.core.modelerror`), so per-instant least squares cannot
    tell ``kappa`` from them: a shift moves every instant's ``(alpha, beta)`` by
    ``-kappa (alpha, beta)`` to first order and leaves the pressures, Mach and
    the calibration as they are. With an a priori on the flow angles this is an
    upper bound. Instants not estimated (NaN) get none.
    """
    d = np.zeros_like(x)
    d[:, 1:] = -np.nan_to_num(x[:, 1:])
    out: FloatArray = kappa_sigma**2 * d[:, :, None] * d[:, None, :]
    return out


def truth_at_estimates(estimates: pd.DataFrame, truth: pd.DataFrame) -> pd.DataFrame:
    """Truth interpolated to the estimates' instants, for comparison row by row.

    Parameters
    ----------
    estimates : DataFrame
        ``estimates.csv`` (needs ``t_s``).
    truth : DataFrame
        ``truth.csv`` of a simulated shot (``t_s``, ``mach``, ``alpha_deg``,
        ``beta_deg`` and any other numeric columns).

    Returns
    -------
    DataFrame
        One row per estimate, the truth's columns linearly interpolated in time
        to the estimate's ``t_s`` (the mean tap sample time, a fraction of a
        frame after the truth's frame-start rows); ``t_s`` is the estimates'.
        ``estimates.join(truth_at_estimates(estimates, truth), rsuffix="_true")``
        puts them side by side.
    """
    t = estimates["t_s"].to_numpy(dtype=float)
    tt = truth["t_s"].to_numpy(dtype=float)
    cols = {
        c: np.interp(t, tt, truth[c].to_numpy(dtype=float))
        for c in truth.columns
        if c != "t_s" and pd.api.types.is_numeric_dtype(truth[c])
    }
    return pd.DataFrame({"t_s": t, **cols}, index=estimates.index)


CORRELATION_COLUMNS = ("mach_alpha_corr", "mach_beta_corr", "alpha_beta_corr")


def correlation_columns(cov: FloatArray) -> dict[str, FloatArray]:
    """Correlation coefficients of (M, alpha, beta) from covariances (K, 3, 3).

    Written beside the sigmas of ``estimates.csv`` so that the full 3 x 3
    covariance of every instant can be rebuilt from the file (a NEES against
    truth needs it). NaN where a variance is not positive.
    """
    var = np.einsum("kii->ki", cov)
    sig = np.sqrt(np.where(var > 0, var, np.nan))
    out: dict[str, FloatArray] = {}
    for name, (i, j) in zip(CORRELATION_COLUMNS, ((0, 1), (0, 2), (1, 2)), strict=True):
        out[name] = np.asarray(cov[:, i, j] / (sig[:, i] * sig[:, j]), dtype=float)
    return out


def write_outputs(
    run: BatchRun,
    shot: Shot,
    out: str | Path,
    extra: dict[str, Any],
    *,
    warnings: list[str] | None = None,
) -> dict[str, Any]:
    """Write ``estimates.csv``, ``taps.csv``, ``residuals.csv`` and ``summary.json`` into ``out``.

    ``out`` is written file by file: the command line hands in the staging
    directory of :func:`cevkf.outputs.output_directory`, which replaces a
    previous result set only as a whole.
    """
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    sol, data = run.solution, run.data
    sig = sol.x_sigma
    est = pd.DataFrame(
        {
            "t_s": data.t_s,
            "mach": sol.x[:, 0],
            "alpha_deg": np.degrees(sol.x[:, 1]),
            "beta_deg": np.degrees(sol.x[:, 2]),
            "mach_sigma": sig[:, 0],
            "alpha_sigma_deg": np.degrees(sig[:, 1]),
            "beta_sigma_deg": np.degrees(sig[:, 2]),
            "taps_used": sol.n_used,
            "valid": sol.valid,
            "frame": run.frame,
            "t_frame_s": run.t_frame_s,
            **correlation_columns(sol.x_cov),
        }
    )
    write_csv_atomic(est, out_dir / "estimates.csv")
    layout = shot.meta.layout
    gs = sol.g_sigma
    n = layout.n_taps
    used = np.isfinite(sol.residual_pa)
    sq = np.where(used, sol.residual_pa, 0.0) ** 2
    n_used = used.sum(axis=0)
    rms = np.full(n, np.nan)
    np.divide(sq.sum(axis=0), n_used, out=rms, where=n_used > 0)
    est_mask = sol.g_estimated if sol.g_estimated.size else np.ones(2 * n, dtype=bool)
    taps = pd.DataFrame(
        {
            "tap": list(layout.tap_ids),
            "scale": sol.scale,
            "scale_sigma": gs[:n],
            "bias_pa": sol.bias_pa,
            "bias_sigma_pa": gs[n:],
            **local_line_columns(run.local_calibration, shot.meta.calibration, layout),
            "residual_rms_pa": np.sqrt(rms),
            "samples_used": n_used,
            "estimated": est_mask[:n] & est_mask[n:],
        }
    )
    write_csv_atomic(taps, out_dir / "taps.csv")
    res = pd.DataFrame(
        {
            "t_s": data.t_s,
            "frame": run.frame,
            **{f"{t}_residual_pa": sol.residual_pa[:, j] for j, t in enumerate(layout.tap_ids)},
        }
    )
    write_csv_atomic(res, out_dir / "residuals.csv")
    mc = run.model_calibration
    if mc is not None and mc.names:
        write_csv_atomic(mc.to_frame(), out_dir / "model.csv")
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    summary = {
        "shot": shot.meta.shot_id,
        "method": sol.method,
        "scale_bias_estimated": bool(est_mask.any()),
        "instant_time": INSTANT_TIME,
        "mach_prior_source": run.mach_source,
        "iterations": sol.iterations,
        "converged": sol.converged,
        "convergence_criterion": sol.criterion,
        "chi2": sol.chi2,
        "dof": sol.dof,
        "chi2_per_dof": sol.chi2 / max(sol.dof, 1),
        "instants": int(data.n_instants),
        "instants_estimated": int(sol.valid.sum()),
        "outliers_rejected": sol.n_outliers,
        "model_error": None if mc is None else mc.summary(),
        "stagnation_shift_consider_sigma": run.stagnation_shift_consider_sigma,
        "consistency": run.consistency,
        "solve_time_s": sol.timing_s,
        "peak_rss_mb": peak_kb / 1024.0 if sys.platform != "darwin" else peak_kb / 2**20,
        "warnings": run.notes if warnings is None else warnings,
        "calibration_covariance": {
            "parameters": [f"{t}_scale" for t in layout.tap_ids]
            + [f"{t}_bias_pa" for t in layout.tap_ids],
            "matrix": sol.g_cov.tolist(),
        },
        "cost_history": sol.history,
        "python": platform.python_version(),
        **extra,
    }
    with atomic_path(out_dir / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2) + "\n")
    return summary
