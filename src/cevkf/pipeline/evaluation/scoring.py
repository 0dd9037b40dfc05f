"""One simulated shot's estimates scored against its truth, estimator by estimator.

The scoring the accuracy and consistency tools (``tools/model_error.py``,
``tools/stream_consistency.py``) and the Monte Carlo campaigns
(:mod:`cevkf.campaign`) share, so that a figure means the same everywhere:
the batch solution over its valid instants, the causal filter and the RTS
smoother over every epoch of the stream, each with the NEES of the tap
calibration against the transducers' true lines.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cevkf.core.types import FloatArray
from cevkf.pipeline.models.static_error import nominal_calibration
from cevkf.pipeline.offline.batch_job import BatchRun
from cevkf.pipeline.offline.smooth_job import SmoothRun
from cevkf.pipeline.quality.metrics import FlightScore, calibration_nees, score_flight, truth_flight
from cevkf.shot.model import Shot


@dataclass(frozen=True)
class EstimatorScore:
    """The scores of one estimator on one shot.

    Attributes
    ----------
    flight : FlightScore
        RMS error, coverage and per-instant NEES of (M, alpha rad, beta rad).
    calibration_nees : float
        NEES of the tap scales and biases (chi-square with ``calibration_dof``).
    calibration_dof : int
        Degrees of freedom of the calibration NEES (twice the number of taps).
    nis : ndarray (K,), optional
        The filter's innovation chi-square at each epoch (filter only).
    nis_dof : ndarray (K,), optional
        Its degrees of freedom: the measurements used at the epoch.
    """

    flight: FlightScore
    calibration_nees: float
    calibration_dof: int
    nis: FloatArray | None = None
    nis_dof: FloatArray | None = None


def _truth_taps(shot: Shot) -> tuple[FloatArray, FloatArray]:
    tt = shot.truth_taps
    if tt is None or shot.truth is None:
        raise ValueError("the shot has no truth (a simulated shot is needed)")
    return tt.scale, tt.bias_pa


def score_batch(run: BatchRun, shot: Shot) -> EstimatorScore:
    """Score a batch solution (:func:`cevkf.pipeline.offline.batch_job.run_batch`) on its
    valid instants."""
    scale, bias = _truth_taps(shot)
    sol = run.solution
    ok = sol.valid
    truth = truth_flight(shot, run.data.t_s)[ok]
    flight = score_flight(sol.x[ok], sol.x_cov[ok], truth)
    cal = calibration_nees(sol.g, sol.g_cov, scale, bias)
    return EstimatorScore(flight, cal, 2 * scale.shape[0])


def filtered_calibration(run: SmoothRun) -> tuple[FloatArray, FloatArray]:
    """The filter's last scales and biases, and their covariance, against the transducers'
    own lines (as :meth:`SmoothRun.calibration` reports the smoother's)."""
    cal = run.model.state.cal
    g, cov = run.filtered.x[-1, cal:], run.filtered.calibration_covariance(-1)
    if run.static_cov is None:
        return g, cov
    return nominal_calibration(g, cov, run.prior, run.static_cov, np.ones(g.shape[0], bool))


def score_filter(run: SmoothRun, shot: Shot) -> EstimatorScore:
    """Score the causal filter of a smoothing job on every epoch, with its NIS."""
    scale, bias = _truth_taps(shot)
    est = run.filtered_flight
    flight = score_flight(est.x, est.cov, truth_flight(shot, run.build.stream.epoch_t_s))
    cal = calibration_nees(*filtered_calibration(run), scale, bias)
    filt = run.filtered
    nis = np.asarray(filt.epoch_nis, dtype=float)
    dof = np.asarray(filt.epoch_m, dtype=float)
    return EstimatorScore(flight, cal, 2 * scale.shape[0], nis, dof)


def score_smoother(run: SmoothRun, shot: Shot) -> EstimatorScore:
    """Score the RTS smoother of a smoothing job on every epoch."""
    scale, bias = _truth_taps(shot)
    est = run.smoothed_flight
    flight = score_flight(est.x, est.cov, truth_flight(shot, run.build.stream.epoch_t_s))
    cal = calibration_nees(*run.calibration(), scale, bias)
    return EstimatorScore(flight, cal, 2 * scale.shape[0])


__all__ = [
    "EstimatorScore",
    "filtered_calibration",
    "score_batch",
    "score_filter",
    "score_smoother",
]
