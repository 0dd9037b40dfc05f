"""How the live filter is driven (its options), the record of a frame-step change, and the
causal Mach range and prior the live filter takes from the start of the record.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cevkf.core.modelerror import DEFAULT_SHAPES
from cevkf.core.types import FloatArray
from cevkf.errors import InputError
from cevkf.estimators.batch import PressureData, initial_mach
from cevkf.pipeline.models.priors import DEFAULT_LOCAL_PRIOR
from cevkf.shot.model import Shot


def mach_prior_sigma(shot: Shot, doc: dict[str, Any], path: Path | None = None) -> float:
    """One radar fix's Mach sigma under the prior file ``doc`` (inf: no Mach prior).

    The batch method's rule: radar Mach by default when the shot has radar,
    ``mach_source: none`` turns it off, ``mach_sigma`` sets it (null: none).
    """
    source = doc.get("mach_source", "radar" if shot.radar is not None else "none")
    if source != "radar":
        return float("inf")
    if shot.radar is None:
        raise InputError(
            "mach_source 'radar' but the shot has no radar", path=path, field="mach_source"
        )
    value = doc.get("mach_sigma", DEFAULT_LOCAL_PRIOR["mach_sigma"])
    return float("inf") if value is None else float(value)


@dataclass
class RealtimeOptions:
    """How the filter is driven.

    Attributes
    ----------
    method : {"ekf", "ukf"}
    imu : bool or None
        IMU-aided model (None: when the shot has a full IMU).
    frame_step : int
        Frame step ``m`` to start with (1: every frame).
    adaptive : bool
        Let the step follow the utilisation (paced runs).
    max_frame_step : int
    util_high, util_target, util_low : float
        Utilisation (busy fraction of the source loop) above which the step
        rises (to the smallest power of two predicted below ``util_target``, or
        within 0.02 of the best when none is), and below which it halves (as it
        does when the halved step is predicted 0.05 below ``util_target``).
    util_tau_s : float
        Time constant of the utilisation average (s); also the least time
        between two doublings.
    hold_s : float
        Wall time after a change before the step may halve (s).
    block_s : float
        Work handed to the filter at once when paced (s of wall time, from the
        measured cost per frame; ten times that as fast as possible).
    output_rate_hz : float
        Estimates written per second of shot time (the first processed epoch of
        every period); 0 writes every processed epoch.
    max_lag_s : float
        An epoch waiting longer than this (wall clock) counts as falling behind.
    speed : float or None
        Shot seconds per wall second of the source (None: as fast as possible).
    gate_nis, database, prior_doc, prior_path
        As for ``cevkf smooth``.
    cost_per_epoch_s : float or None
        The filter's cost per epoch measured before the clock starts (the
        warm-up run, :func:`cevkf.pipeline.live.replay_job.warm_up`): an adaptive
        paced run starts at the smallest power-of-two step predicted to keep
        up with it (``START_OTHER_LOAD`` assumed for the loop's other work),
        instead of at ``frame_step`` with a backlog until the step is raised.
    model_cal : bool
        Estimate the pressure model's FADS epsilon in flight (states at Mach
        knots over :func:`causal_mach_range`, a priori from the database's
        uncertainty model), as ``cevkf smooth`` does by default; False takes
        the table as exact.
    stagnation_shift : bool
        With ``model_cal``, estimate the stagnation-point shift too.
    shapes : int
        With ``model_cal``, that many shape functions of the model error
        (:func:`cevkf.core.modelerror.shape_one`) estimated too, as ``cevkf
        smooth --model-shapes``; the nose level among them is a state like the
        others (the causal filter has no later pass to consider it in).
    restart_on_divergence : bool
        Live reception: restart the filter at the next epoch instead of stopping.
    max_block_frames : int
        Frames handed to the filter at once at most.
    tap_noise_scale : float
        Factor on every tap's noise variance (1: the layout's). An
        experiment's knob, not a command option: the live filter takes each
        sample's error as white, the transducers' static error is not
        (``tools/live_accuracy.py``; Limits in docs/replay.md).
    """

    method: str = "ekf"
    imu: bool | None = None
    frame_step: int = 1
    adaptive: bool = False
    max_frame_step: int = 64
    util_high: float = 0.85
    util_target: float = 0.7
    util_low: float = 0.35
    util_tau_s: float = 0.03
    hold_s: float = 0.1
    block_s: float = 5e-3
    output_rate_hz: float = 200.0
    max_lag_s: float = 0.05
    speed: float | None = None
    gate_nis: float = 25.0
    database: str | None = None
    prior_doc: dict[str, Any] = field(default_factory=dict)
    prior_path: Path | None = None
    restart_on_divergence: bool = False
    max_block_frames: int = 2048
    cost_per_epoch_s: float | None = None
    model_cal: bool = True
    stagnation_shift: bool = False
    shapes: int = DEFAULT_SHAPES
    tap_noise_scale: float = 1.0


@dataclass
class StepChange:
    """A change of the frame step."""

    t_s: float
    wall_s: float
    old: int
    new: int
    utilisation: float


# The in-flight FADS epsilon's knots reach down to this fraction of the Mach at the start.
CAUSAL_MACH_FLOOR = 0.5


START_INSTANTS = 32


def causal_mach_range(data: PressureData) -> FloatArray:
    """The Mach range the in-flight FADS epsilon's knots cover, from the start of the record.

    The offline job spreads its knots over the shot's whole Mach range
    (:func:`cevkf.pipeline.models.model_error.epsilon_knots`, from the radar Mach
    prior); a causal filter must fix them before it knows where the flight
    goes. A gun-launched capsule only slows down, so the range runs from the
    Mach at the start — the median over the first ``START_INSTANTS`` instants of
    ``data`` (the record so far) of the nose tap read as a stagnation pressure
    with the nominal calibration — down to ``CAUSAL_MACH_FLOOR`` of it (the
    sample shot goes from Mach 1.36 to 0.70 in its 0.5 s); ``epsilon_knots``
    spreads the knots over it with its spacing and margins, and below the
    lowest knot epsilon is constant.
    """
    n = data.n_taps
    m = initial_mach(data, np.zeros(n), np.concatenate([np.ones(n), np.zeros(n)]))
    hi = float(np.median(m[:START_INSTANTS]))
    return np.array([CAUSAL_MACH_FLOOR * hi, hi])
