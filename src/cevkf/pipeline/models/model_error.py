"""Pressure-model error in a smoothing job: in-flight calibration, consider covariance, reporting.

The filter carries the model parameters (the FADS epsilon at Mach knots, and
optionally the stagnation-point shift) as states whose a priori comes from the
database's uncertainty model. One run then serves every mode
(:mod:`cevkf.estimators.consider`):

- **calibrated**: the estimates with the parameters estimated; parameters the
  shot does not inform (the smoother removed less than ``min_information`` of
  their a priori variance) are held at their a priori value, their a priori
  uncertainty carried as consider covariance; the stagnation-point shift is
  also tested on its own and, if its correction alone is not significant,
  held at zero with the uncertainty the shot leaves on it considered (a scale
  of the flow angles: estimating a shift the shot cannot tell from zero costs
  their accuracy for nothing);
- **no significant correction**: the estimated correction is within what
  noise gives when the table is right (chi-square test of the estimate against
  its distribution under that hypothesis, at ``significance``): the estimates
  are those of the table as it is, with the uncertainty the shot leaves on the
  parameters as consider covariance (so nothing gets worse by calibrating);
- **held at the table, considered** (``calibrate=False``): the table as it is,
  the database's a priori uncertainty as consider covariance;
- **off** (neither): no model states at all; the table is taken as exact.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from cevkf.core.modelerror import DEFAULT_SHAPES, MAX_SHAPES
from cevkf.core.types import FloatArray
from cevkf.estimators.batch import PressureData, initial_mach
from cevkf.estimators.consider import Hold, condition
from cevkf.estimators.sequential import (
    FilterModel,
    FilterResult,
    SmootherResult,
)
from cevkf.pipeline.models.model_average import (
    _group_names,
    _group_of,
    _models,
    averaged_parameters,
    averaged_response,
    model_weights,
    parameter_groups,
    widened,
)
from cevkf.pipeline.models.quantisation import QUANTISATION_BLOCK_S, quantisation_factor, tap_steps

# Spacing of the in-flight FADS epsilon's Mach knots, and their margin beyond the shot's Mach.
EPS_KNOT_SPACING = 0.3


EPS_KNOT_MARGIN = 0.05


# Spacing of the shape coefficients' Mach knots: coarser than epsilon's (up to four terms
# per knot, and a shape's change with Mach is slower than the flight's sweep through it).
SHAPE_KNOT_SPACING = 0.6


OUTCOME_CALIBRATED = "calibrated"


OUTCOME_NOT_SIGNIFICANT = "no significant correction"


OUTCOME_ESTIMATED = "estimated, correction not significant"


OUTCOME_CONSIDERED = "held at the table, considered"


# Estimated, the correction left the pressure residuals above their band: the error is
# not of a form the estimators carry, so the table is reported as it is, considered.
OUTCOME_MISFIT = "held at the table, considered: the correction does not fit the residuals"


OUTCOME_EXACT = "held at the table, taken as exact"


OUTCOME_OFF = "off"
# An estimate this many sigmas from the table contradicts the a priori: drawn from it, an
# estimate's spread is at most ``sqrt(prior^2 + s^2)`` (the a priori, plus what the static
# error and the noise's excess add to the estimate: ``s``, the estimate's own sigma,
# ModelCalibration.spread), so that one of the 17 default
# parameters lies beyond 5 of them has a chance below 1e-5.
PRIOR_CONFLICT_SIGMAS = 5.0


@dataclass(frozen=True)
class ModelErrorOptions:
    """How the job treats pressure-model error.

    Attributes
    ----------
    calibrate : bool
        Estimate the model parameters in flight (``--no-model-cal`` turns off).
    consider : bool
        Carry the uncertainty of parameters not estimated in the reported
        covariances (``--no-consider`` turns off).
    stagnation_shift : bool
        Include the stagnation-point shift (the smoothing job; on by default:
        the IMU-aided kinematics tell it from the flow angles once the smoother
        is iterated; the batch method has no shift).
    significance : float
        Test level for "the calibration found a correction".
    min_information : float
        Fraction of a parameter's a priori variance the shot must remove for it
        to count as observable.
    shapes : int
        Shape functions of the model error in the impact angle, each with a
        coefficient at Mach knots :data:`SHAPE_KNOT_SPACING` apart
        (:mod:`cevkf.core.modelerror`; ``--model-shapes``; 0: epsilon and the
        shift alone).
    act_on_test : bool
        Hold the parameters at the table when the correction test finds no
        significant correction (and unobservable ones at their a priori), as
        earlier versions did. Off by default: the parameters stay estimated
        under their a priori whatever the test says (the posterior the estimators
        computed, honest whether the error is real or not) and the test is
        reported. Held at zero, an estimate ``theta_hat`` that is real but below
        the test's threshold leaves the flight biased by its effect: measured on
        shifted-truth shots, 0 % of the instants within 3 sigma in alpha.
    """

    calibrate: bool = True
    consider: bool = True
    stagnation_shift: bool = True
    significance: float = 0.01
    min_information: float = 0.5
    act_on_test: bool = False
    shapes: int = DEFAULT_SHAPES

    def __post_init__(self) -> None:
        if not 0 <= self.shapes <= MAX_SHAPES:
            raise ValueError(f"shapes must be in 0..{MAX_SHAPES}, got {self.shapes}")

    @property
    def model_states(self) -> bool:
        """Whether the filter needs the model parameters as states."""
        return self.calibrate or self.consider


@dataclass(frozen=True)
class ModelCalibration:
    """What the job did about model error, and the parameters it saw.

    Arrays have one entry per model parameter (state order).
    """

    outcome: str
    names: tuple[str, ...]
    mach: FloatArray  # knot Mach of each epsilon, NaN for the stagnation shift
    estimate: FloatArray
    sigma: FloatArray
    prior_sigma: FloatArray
    information: FloatArray
    observable: np.ndarray
    reported: FloatArray  # the values the results hold (estimate, or the a priori)
    chi2: float = float("nan")
    dof: int = 0
    p_value: float = float("nan")
    # The noise's low-frequency excess over white that the test allowed (quantisation).
    noise_factor: float = 1.0
    # Groups of parameters (epsilon, stagnation shift) and the posterior probability of
    # the model that includes each, when the results are averaged over the models.
    groups: tuple[str, ...] = ()
    inclusion: tuple[float, ...] = ()
    # What the correction does to the flight: the reported (M, alpha, beta) against the
    # same run's with every model parameter at zero (the table as it is); empty: not known.
    flight_effect: dict[str, float] = dataclasses.field(default_factory=dict)
    # Each estimate's own sigma about the truth (the posterior, its noise part widened, and
    # the static error's share), where ``sigma`` is that of the value reported (a held value's
    # error includes its distance from the estimate); set by every decision that estimates.
    spread: FloatArray = dataclasses.field(default_factory=lambda: np.zeros(0))

    def conflict_sigmas(self) -> FloatArray:
        """Each estimate's distance from the table in the spread its a priori allows,
        ``|theta_hat| / sqrt(prior^2 + s^2)``, ``s`` the estimate's own sigma
        (:attr:`spread`; :data:`PRIOR_CONFLICT_SIGMAS`); empty when nothing was estimated."""
        if self.outcome not in (OUTCOME_CALIBRATED, OUTCOME_ESTIMATED) or not self.estimate.size:
            return np.zeros(0)
        out: FloatArray = np.abs(self.estimate) / np.sqrt(self.prior_sigma**2 + self.spread**2)
        return out

    def prior_conflict(self) -> tuple[str, float, int] | None:
        """The estimate farthest from the table in :meth:`conflict_sigmas`, that distance
        and how many lie beyond :data:`PRIOR_CONFLICT_SIGMAS`; None when every estimate is
        within it (or nothing was estimated)."""
        z = self.conflict_sigmas()
        if not np.any(z > PRIOR_CONFLICT_SIGMAS):
            return None
        i = int(np.nanargmax(z))
        return self.names[i], float(z[i]), int(np.sum(z > PRIOR_CONFLICT_SIGMAS))

    def prior_conflict_notes(self) -> list[str]:
        """The warning of :meth:`prior_conflict`, if any."""
        c = self.prior_conflict()
        if c is None:
            return []
        name, z, count = c
        return [
            f"{count} pressure-model estimate(s) lie beyond {PRIOR_CONFLICT_SIGMAS:g} a priori "
            f"sigmas of the table (farthest: {name}, {z:.1f}): this shot contradicts the "
            "database's stated uncertainty; anchor the database to wind-tunnel points "
            "(cevkf anchor) or widen its uncertainty (docs/model_error.md)"
        ]

    def notes(self) -> list[str]:
        """Warnings about the parameters: those the shot barely informs, and estimates far
        beyond their a priori (:meth:`prior_conflict_notes`)."""
        if self.outcome not in (OUTCOME_CALIBRATED, OUTCOME_ESTIMATED):
            return []
        conflict = self.prior_conflict_notes()
        # The nose level is considered by design, whatever the shot says of it.
        weak = ", ".join(n for n, o in zip(self.names, self.observable, strict=True)
                         if not o and _group_of(n) != "nose_level")  # fmt: skip
        if not weak:
            return conflict
        held = self.outcome == OUTCOME_CALIBRATED and np.any(self.reported != self.estimate)
        what = "held at the table" if held else "estimated, close to their a priori"
        return [f"model parameters the shot barely informs ({what}): {weak}", *conflict]

    def to_frame(self) -> pd.DataFrame:
        """``model.csv``: one row per parameter."""
        return pd.DataFrame(
            {
                "parameter": list(self.names),
                "mach": self.mach,
                "estimate": self.estimate,
                "sigma": self.sigma,
                "prior_sigma": self.prior_sigma,
                "information": self.information,
                "observable": self.observable,
                "reported": self.reported,
            }
        )

    def headline(self) -> str:
        """The outcome and its test in one line (the commands' closing summary)."""
        if not self.dof:
            return self.outcome
        spread = (
            f"; noise spread x{self.noise_factor:.2f} for the quantisation"
            if self.noise_factor > 1.005
            else ""
        )
        averaged = (
            "; averaged over the models, probability of "
            + ", ".join(f"{g} {w:.2f}" for g, w in zip(self.groups, self.inclusion, strict=True))
            if self.inclusion
            else ""
        )
        return (f"{self.outcome}, correction chi2 {self.chi2:.1f} for {self.dof} dof "
                f"(p {self.p_value:.2g}{spread}{averaged})")  # fmt: skip

    def summary(self) -> dict[str, Any]:
        """The ``model_error`` entry of ``summary.json``."""
        return {
            "outcome": self.outcome,
            "noise_factor": self.noise_factor,
            "parameters": len(self.names),
            "observable": int(np.sum(self.observable)),
            "not_observable": [
                n for n, o in zip(self.names, self.observable, strict=True) if not o
            ],
            "correction_chi2": self.chi2,
            "correction_dof": self.dof,
            "correction_p_value": self.p_value,
            "model_probability": dict(zip(self.groups, self.inclusion, strict=True)),
            "flight_effect": dict(self.flight_effect),
        }

    def with_flight_effect(self, reported: FloatArray, table: FloatArray) -> ModelCalibration:
        """This report with :func:`flight_effect` of the two flights."""
        return dataclasses.replace(self, flight_effect=flight_effect(reported, table))


def flight_effect(reported: FloatArray, table: FloatArray) -> dict[str, float]:
    """RMS and largest change of (M, alpha, beta) (N, 3; 1, rad, rad) that the model-error
    correction makes: the reported flight minus the table's as it is, over the instants
    both estimate; the angles in degrees (``summary.json``, the report)."""
    d = np.asarray(reported, dtype=float) - np.asarray(table, dtype=float)
    d = d[np.all(np.isfinite(d), axis=1)]
    if d.shape[0] == 0:
        return {}
    d[:, 1:] = np.degrees(d[:, 1:])
    rms = np.sqrt(np.mean(d * d, axis=0))
    top = np.max(np.abs(d), axis=0)
    return {"mach_rms": float(rms[0]), "alpha_rms_deg": float(rms[1]),
            "beta_rms_deg": float(rms[2]), "mach_max": float(top[0]),
            "alpha_max_deg": float(top[1]), "beta_max_deg": float(top[2])}  # fmt: skip


def epsilon_knots(
    data: PressureData, prior_mach: FloatArray | None = None, spacing: float = EPS_KNOT_SPACING
) -> tuple[float, ...]:
    """Mach knots for the in-flight FADS epsilon covering the shot's Mach range.

    The range comes from the radar Mach prior when there is one, else from the
    nose tap read as a stagnation pressure (:func:`~cevkf.estimators.batch.initial_mach`
    with the nominal calibration); knots are spread evenly, about ``spacing``
    apart (at least two; :data:`SHAPE_KNOT_SPACING` gives the shape terms').
    """
    if prior_mach is not None and np.all(np.isfinite(prior_mach)):
        lo, hi = float(np.min(prior_mach)), float(np.max(prior_mach))
    else:
        n = data.n_taps
        m = initial_mach(data, np.zeros(n), np.concatenate([np.ones(n), np.zeros(n)]))
        lo, hi = float(np.min(m)), float(np.max(m))
    lo, hi = max(lo - EPS_KNOT_MARGIN, 0.1), hi + EPS_KNOT_MARGIN
    k = max(2, int(np.ceil((hi - lo) / spacing)) + 1)
    return tuple(float(v) for v in np.linspace(lo, hi, k))


def _correction_test(
    est: FloatArray,
    post: FloatArray,
    prior: FloatArray,
    extra: FloatArray | None = None,
    noise_factor: float = 1.0,
) -> tuple[float, int, float]:
    """Chi-square of an estimated correction against its spread when the table is right.

    With a zero-mean Gaussian a priori ``P0`` and posterior covariance ``P``
    the estimate is ``P I e_ls``, ``I = P^-1 - P0^-1`` the information of the
    data and ``e_ls ~ N(0, I^-1)`` if the true parameters are zero; so it is
    distributed ``N(0, P I P) = N(0, P - P P0^-1 P)``. Directions the data do
    not inform (eigenvalues below 1e-9 of the largest) are left out of the test.
    ``extra`` is the estimate's consider covariance from errors outside the
    model (the transducers' static error), added to that spread;
    ``noise_factor`` scales the noise's part, ``P I P``, for noise whose
    low-frequency level exceeds the white one the estimators assume
    (:func:`quantisation_factor`).
    """
    if est.shape[0] == 0:
        return float("nan"), 0, float("nan")
    from scipy.special import chdtrc

    cov = widened(post, prior, noise_factor) - post @ np.linalg.solve(prior, post)
    if extra is not None:
        cov = cov + extra
    d = 0.5 * (cov + cov.T)
    w, v = np.linalg.eigh(d)
    keep = w > 1e-9 * max(float(w.max()), 0.0)
    if not np.any(keep):
        return float("nan"), 0, float("nan")
    z = v[:, keep].T @ est
    chi2 = float(np.sum(z * z / w[keep]))
    dof = int(np.sum(keep))
    return chi2, dof, float(chdtrc(dof, chi2))


@dataclass(frozen=True)
class _Decision:
    """What to hold, in the parameters' own indices (0..m-1), and the calibration report."""

    held: np.ndarray
    value: FloatArray
    cov: FloatArray
    calibration: ModelCalibration
    # How the held values move with the estimate (the models' average); None: fixed.
    response: FloatArray | None = None

    def moved(self, d_estimate: FloatArray) -> _Decision:
        """The decision for a run whose estimate moved by ``d_estimate`` (all m)."""
        if self.response is None:
            return self
        value = self.value + (self.response @ np.asarray(d_estimate, dtype=float))[self.held]
        return dataclasses.replace(self, value=value)


def _insignificant_shift(
    names: tuple[str, ...],
    estimate: FloatArray,
    post: FloatArray,
    prior: FloatArray,
    extra: FloatArray,
    observable: np.ndarray,
    options: ModelErrorOptions,
    noise_factor: float = 1.0,
) -> int | None:
    """Index of the stagnation-point shift when it is estimated but its own correction
    is not significant (the test of :func:`_correction_test` on it alone), else None."""
    if not options.consider or "stagnation_shift" not in names:
        return None
    k = names.index("stagnation_shift")
    if not observable[k]:
        return None  # held at its a priori already
    one = np.ix_([k], [k])
    _, dof, p_value = _correction_test(estimate[[k]], post[one], prior[one], extra[one],
                                       noise_factor)  # fmt: skip
    return k if dof > 0 and p_value >= options.significance else None


def _own_sigma(
    post: FloatArray, prior_sigma: FloatArray, extra: FloatArray | None, noise_factor: float
) -> FloatArray:
    """Each estimate's own sigma about the truth: the posterior with its noise part widened
    by the noise's low-frequency excess (:func:`widened`), plus the static error's ``extra``."""
    cov = widened(post, np.diag(prior_sigma**2), noise_factor)
    if extra is not None:
        cov = cov + extra
    out: FloatArray = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return out


def decide(
    names: tuple[str, ...],
    mach: FloatArray,
    estimate: FloatArray,
    post: FloatArray,
    prior_sigma: FloatArray,
    options: ModelErrorOptions,
    extra: FloatArray | None = None,
    noise_factor: float = 1.0,
) -> _Decision:
    """The decision of the module docstring, with the nose level considered (never estimated).

    The nose level (``nose_level_*``, a scale of ``Cp_max``) moves the stagnation
    pressure Mach is read from: the pressures tell it from Mach only through the
    form of the shape functions across the other taps, an extrapolation the real
    departure need not follow. So its value is never taken from the shot: it is
    held at zero, the other parameters conditioned on it being zero
    (``theta_R - G theta_L``, ``G = P_RL P_LL^-1``: exact for the Gaussian posterior)
    and decided as :func:`decide_estimated` decides. The held values' error is then
    ``e_R + G theta_L``, and held at zero the level's error is ``theta_L`` itself,
    whose spread given the data is its posterior about its own estimate: ``P_LL``
    (widened by the noise's low-frequency excess, with the static error's ``extra``)
    plus ``theta_hat_L theta_hat_L^T``, as for any parameter held at zero. That sets
    their joint covariance with the level. (The level's full a priori in its place
    was the textbook consider of an estimator that ignores what the kinematics tell
    of the level: with ``G`` of 2-4 between the level and epsilon at neighbouring
    knots it put epsilon's held sigma at twice its own a priori and Mach's sigma at
    10-20 times its error on random departures of 2-3 % of ``Cp_max``,
    docs/model_error.md.) Parameters and arguments as :func:`decide_estimated`.
    """
    m = estimate.shape[0]
    lev = np.array([i for i, n in enumerate(names) if _group_of(n) == "nose_level"], dtype=int)
    if lev.size == 0 or not options.calibrate:
        return decide_estimated(names, mach, estimate, post, prior_sigma, options, extra,
                                noise_factor)  # fmt: skip
    rest = np.setdiff1d(np.arange(m), lev)
    gain = np.linalg.solve(post[np.ix_(lev, lev)], post[lev][:, rest]).T  # P_RL P_LL^-1
    a = np.zeros((rest.size, m))
    a[:, rest] = np.eye(rest.size)
    a[:, lev] = -gain
    est_r = a @ estimate
    post_r = post[np.ix_(rest, rest)] - gain @ post[lev][:, rest]
    extra_r = None if extra is None else a @ extra @ a.T
    d = decide_estimated(tuple(names[i] for i in rest), mach[rest], est_r,
                         0.5 * (post_r + post_r.T), prior_sigma[rest], options, extra_r,
                         noise_factor)  # fmt: skip
    ll = np.ix_(lev, lev)
    e_l = estimate[lev]
    lev_cov = widened(post[ll], np.diag(prior_sigma[lev] ** 2), noise_factor) + np.outer(e_l, e_l)
    if extra is not None:
        lev_cov = lev_cov + extra[ll]
    lev_cov = 0.5 * (lev_cov + lev_cov.T)
    if not options.consider:
        lev_cov = np.zeros_like(lev_cov)
    g_h = gain[d.held]
    cov = np.block([[d.cov + g_h @ lev_cov @ g_h.T, g_h @ lev_cov],
                    [lev_cov @ g_h.T, lev_cov]])  # fmt: skip
    held = np.concatenate([rest[d.held], lev])
    value = np.concatenate([d.value, np.zeros(lev.size)])
    response = None
    if d.response is not None:
        response = np.zeros((m, m))
        response[np.ix_(rest, np.arange(m))] = d.response @ a
    c = d.calibration
    sigma, reported = prior_sigma.copy(), np.zeros(m)
    sigma[rest], reported[rest] = c.sigma, c.reported
    if options.consider:
        sigma[lev] = np.sqrt(np.diag(lev_cov))
    information = 1.0 - np.diag(post) / prior_sigma**2
    observable = np.zeros(m, dtype=bool)
    observable[rest] = c.observable
    spread = _own_sigma(post, prior_sigma, extra, noise_factor)
    cal = dataclasses.replace(c, names=names, mach=mach, estimate=estimate.copy(), sigma=sigma,
                              prior_sigma=prior_sigma, information=information,
                              observable=observable, reported=reported,
                              spread=spread)  # fmt: skip
    return _Decision(held, value, cov, cal, response)


def decide_estimated(
    names: tuple[str, ...],
    mach: FloatArray,
    estimate: FloatArray,
    post: FloatArray,
    prior_sigma: FloatArray,
    options: ModelErrorOptions,
    extra: FloatArray | None = None,
    noise_factor: float = 1.0,
) -> _Decision:
    """The decision of the module docstring from the estimated parameters' posterior.

    Parameters
    ----------
    names, mach : parameter names and knot Mach (NaN where not a knot)
    estimate : ndarray (m,)
        Posterior means (the a priori means are zero).
    post : ndarray (m, m)
        Posterior covariance.
    prior_sigma : ndarray (m,)
        A priori one-sigma.
    options : ModelErrorOptions
    extra : ndarray (m, m), optional
        Consider covariance of the estimate from the transducers' static error
        (:mod:`cevkf.pipeline.models.static_error`): in the significance test and the
        reported sigma.
    noise_factor : float
        The noise's low-frequency excess (:func:`quantisation_factor`), which
        widens the test's spread from noise.
    """
    m = estimate.shape[0]
    extra_m = np.zeros((m, m)) if extra is None else extra
    prior = np.diag(prior_sigma**2)
    # The reported sigma, like the test's spread, takes the noise's low-frequency excess.
    sigma = _own_sigma(post, prior_sigma, extra, noise_factor)
    spread = sigma.copy()  # the estimate's own, whatever is reported
    information = 1.0 - np.diag(post) / prior_sigma**2
    observable = np.asarray(information >= options.min_information, dtype=bool)
    zero = np.zeros(m)
    every = np.arange(m)
    chi2, dof, p_value = float("nan"), 0, float("nan")
    inclusion: tuple[float, ...] = ()
    response: FloatArray | None = None
    if not options.calibrate:
        outcome = OUTCOME_CONSIDERED if options.consider else OUTCOME_EXACT
        held, value, cov, reported = every, zero, prior if options.consider else 0.0 * prior, zero
    else:
        obs = np.flatnonzero(observable)
        chi2, dof, p_value = _correction_test(
            estimate[obs], post[np.ix_(obs, obs)], prior[np.ix_(obs, obs)],
            extra_m[np.ix_(obs, obs)], noise_factor,
        )  # fmt: skip
        significant = dof > 0 and p_value < options.significance
        if not options.act_on_test:
            # Averaged over the models with and without each group of parameters, by
            # their evidence; the test is reported.
            outcome = OUTCOME_CALIBRATED if significant else OUTCOME_ESTIMATED
            groups = parameter_groups(names)
            weights = model_weights(estimate, post, prior, extra_m, noise_factor, groups)
            value, _mixture = averaged_parameters(estimate, post, groups, weights)
            response = averaged_response(post, groups, weights)
            # Held at the average, the parameters' error given the data is the full
            # model's posterior about its own estimate, offset by the average's move:
            # P + d d^T. The mixture's own covariance is smaller where a model without
            # a group wins (it takes that group as exactly zero), and on a shot that
            # barely informs a real epsilon that left the batch flight's alpha 3x its
            # sigma (5-tap 0.3-s fads shot: 23 % within 3 sigma).
            d = estimate - value
            cov = post + np.outer(d, d)
            cov_w = widened(post, prior, noise_factor) + np.outer(d, d)
            sigma = np.sqrt(np.maximum(np.diag(cov_w + extra_m), 0.0))
            inclusion = tuple(
                float(sum(w for w, m in zip(weights, _models(len(groups)), strict=True) if m[g]))
                for g in range(len(groups))
            )
            held, reported = every, value
            if not options.consider:
                held, value, cov, reported = every[:0], zero[:0], np.zeros((0, 0)), estimate
                response = None
        elif significant:
            outcome = OUTCOME_CALIBRATED
            # What the shot does not inform is held at the a priori (its uncertainty
            # considered); without consider, the estimated ones too, at their estimates.
            reported = np.where(observable, estimate, 0.0)
            held = every if not options.consider else every[~observable]
            cov = prior[np.ix_(held, held)] if options.consider else np.zeros((held.size,) * 2)
            shift = _insignificant_shift(names, estimate, post, prior, extra_m, observable,
                                         options, noise_factor)  # fmt: skip
            if shift is not None:
                # The shift alone is within noise: held at zero, the uncertainty the shot
                # leaves on it considered (it scales the flow angles: a free, weakly held
                # shift costs their accuracy and tells nothing).
                # Held at zero, its error is kappa - 0: posterior variance plus the
                # estimate squared.
                reported[shift] = 0.0
                var = post[shift, shift] + estimate[shift] ** 2
                cov = np.block([[cov, np.zeros((held.size, 1))],
                                [np.zeros((1, held.size)), var]])  # fmt: skip
                held = np.append(held, shift)
            value = reported[held]
        else:
            outcome = OUTCOME_NOT_SIGNIFICANT
            held, value, reported = every, zero, zero
            # Held at zero, the error of that value given the data is theta - 0: its
            # covariance is the posterior's plus the estimate's own outer product.
            cov = post + np.outer(estimate, estimate) if options.consider else 0.0 * post
    rep = np.asarray(reported, dtype=float)
    cal = ModelCalibration(outcome, names, mach, estimate.copy(), sigma, prior_sigma, information,
                           observable, rep, chi2, dof, p_value, noise_factor,
                           _group_names(names) if inclusion else (), inclusion,
                           spread=spread)  # fmt: skip
    return _Decision(held, np.asarray(value, dtype=float), np.asarray(cov, dtype=float), cal,
                     response)  # fmt: skip


def model_error_hold(
    model: FilterModel,
    filt: FilterResult,
    sm: SmootherResult | None,
    options: ModelErrorOptions,
    extra: FloatArray | None = None,
    noise_factor: float = 1.0,
) -> tuple[Hold, ModelCalibration]:
    """Decide what to report about the model parameters and hold them accordingly.

    Parameters
    ----------
    model : FilterModel
        The model the filter ran with (its model states and their a priori).
    filt, sm : FilterResult, SmootherResult or None
        The run. Without a smoother the filter's last epoch informs the
        decision.
    options : ModelErrorOptions
    extra : ndarray (n, n), optional
        Consider covariance of the first epoch's state from the static error.
    noise_factor : float
        The noise's low-frequency excess (:func:`quantisation_factor`).

    Returns
    -------
    Hold
        What to hold (:func:`cevkf.estimators.sequential.hold_parameters`).
    ModelCalibration
    """
    st = model.state
    idx = np.arange(st.lead, st.lead + st.n_model)
    if idx.shape[0] == 0:
        return Hold(idx, np.zeros(0), np.zeros((0, 0))), off_calibration()
    names = tuple(st.names()[st.lead : st.lead + st.n_model])
    mach, prior_sigma = model_parameter_table(model)
    if sm is not None:
        x_theta, p_full = sm.x[0, idx], sm.p_first
    else:
        x_theta, p_full = filt.x[-1, idx], filt.covariance(filt.x.shape[0] - 1)
    ex = None if extra is None else extra[np.ix_(idx, idx)]
    d = decide(names, mach, x_theta, p_full[np.ix_(idx, idx)], prior_sigma, options, ex,
               noise_factor)  # fmt: skip
    response = None if d.response is None else d.response[np.ix_(d.held, d.held)]
    return Hold(idx[d.held], d.value, d.cov, response), d.calibration


def model_parameter_table(model: FilterModel) -> tuple[FloatArray, FloatArray]:
    """Knot Mach (NaN for the shift) and a priori sigma of a filter model's model states."""
    st = model.state
    shapes = st.n_shape_terms
    mach = np.array([*model.eps_knots, *([np.nan] if st.kappa else []),
                     *(list(model.shape_knots) * st.n_shapes if shapes else [])],
                    dtype=float)  # fmt: skip
    prior_sigma = np.array([model.eps_sigma] * st.n_eps + ([model.kappa_sigma] if st.kappa else [])
                           + [model.shape_sigma] * shapes, dtype=float)  # fmt: skip
    return mach, prior_sigma


def off_calibration() -> ModelCalibration:
    """The report of a run without model parameters."""
    empty = np.zeros(0)
    return ModelCalibration(OUTCOME_OFF, (), empty, empty, empty, empty, empty,
                            np.zeros(0, dtype=bool), empty)  # fmt: skip


def hold_batch(
    x: FloatArray,
    x_cov: FloatArray,
    x_theta_cov: FloatArray,
    g: FloatArray,
    g_cov: FloatArray,
    g_theta_cov: FloatArray,
    theta: FloatArray,
    theta_cov: FloatArray,
    decision: _Decision,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The batch solution's instants and calibration with the parameters held.

    Each instant's ``(x_t, theta)`` and the calibration's ``(g, theta)`` are
    joint Gaussians of the solve; holding conditions each the same way as the
    streaming results (:func:`cevkf.estimators.consider.condition`). Instants
    that were not estimated (NaN) stay NaN.
    """
    m = theta.shape[0]
    if decision.held.size == 0:
        return x, x_cov, g, g_cov
    hold_x = Hold(3 + decision.held, decision.value, decision.cov)
    ok = np.asarray(np.isfinite(x).all(axis=1), dtype=bool)
    kk = x.shape[0]
    jx = np.zeros((kk, 3 + m))
    jp = np.zeros((kk, 3 + m, 3 + m))
    jx[:, :3] = np.where(ok[:, None], x, 0.0)
    jx[:, 3:] = theta
    jp[:, :3, :3] = np.where(ok[:, None, None], x_cov, np.eye(3))
    jp[:, :3, 3:] = np.where(ok[:, None, None], x_theta_cov, 0.0)
    jp[:, 3:, :3] = np.swapaxes(jp[:, :3, 3:], 1, 2)
    jp[:, 3:, 3:] = theta_cov
    xc, pc = condition(jx, jp, hold_x)
    x_out = np.where(ok[:, None], xc[:, :3], np.nan)
    cov_out = np.where(ok[:, None, None], pc[:, :3, :3], np.nan)
    n2 = g.shape[0]
    gj = np.concatenate([g, theta])[None]
    gp = np.zeros((1, n2 + m, n2 + m))
    gp[0, :n2, :n2] = g_cov
    gp[0, :n2, n2:] = g_theta_cov
    gp[0, n2:, :n2] = g_theta_cov.T
    gp[0, n2:, n2:] = theta_cov
    gc, gpc = condition(gj, gp, Hold(n2 + decision.held, decision.value, decision.cov))
    return x_out, cov_out, gc[0, :n2], gpc[0, :n2, :n2]


__all__ = [
    "EPS_KNOT_MARGIN",
    "EPS_KNOT_SPACING",
    "OUTCOME_CALIBRATED",
    "OUTCOME_CONSIDERED",
    "OUTCOME_ESTIMATED",
    "OUTCOME_EXACT",
    "OUTCOME_MISFIT",
    "OUTCOME_NOT_SIGNIFICANT",
    "OUTCOME_OFF",
    "PRIOR_CONFLICT_SIGMAS",
    "QUANTISATION_BLOCK_S",
    "SHAPE_KNOT_SPACING",
    "ModelCalibration",
    "ModelErrorOptions",
    "averaged_parameters",
    "averaged_response",
    "decide",
    "decide_estimated",
    "epsilon_knots",
    "flight_effect",
    "hold_batch",
    "model_error_hold",
    "model_parameter_table",
    "model_weights",
    "off_calibration",
    "parameter_groups",
    "quantisation_factor",
    "tap_steps",
    "widened",
]
