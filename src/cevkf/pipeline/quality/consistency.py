"""Whether a result can be trusted: the consistency statistics every job reports and warns on.

A filter whose innovations do not match its noise model, or (on a simulated
shot) estimates whose truth falls outside their sigmas -- or far inside them --
give numbers a user cannot defend. The smoothing job (``cevkf smooth``,
``cevkf run``) computes these statistics, stores them in ``summary.json`` and
turns every one outside its band into a warning on the command line and in
the report:

* **NIS / dof** over the shot against its chi-square 95 % interval, widened by
  +-2 % (the taps' noise sigma is a specification known to about 1 %) and at the
  top by the transducers' static-error shape, which is not in the filter's
  noise and can only raise it;
* the share of **instants with NIS inside** their own 95 % bounds (>= 0.90);
* with truth: each estimator's share of instants with the truth within **3
  sigma** (>= 0.90 for Mach, alpha and beta), and its **mean NEES** of (M,
  alpha, beta): 3 when consistent; below 1/3 the sigmas are three or more times
  the errors, which is not honest either.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cevkf.core.types import FloatArray
from cevkf.estimators.batch import PressureData
from cevkf.estimators.ekf import STATUS_GATED, STATUS_USED
from cevkf.estimators.sequential import FilterResult, FlightEstimate
from cevkf.pipeline.models.static_error import instant_readings, shape_terms
from cevkf.pipeline.quality.metrics import chi2_ppf, score_flight, truth_flight
from cevkf.shot.model import Shot

# Relative tolerance on the shot's overall NIS / dof for a tap noise sigma known to 1 %.
NOISE_TOLERANCE = 0.02
# Least share of instants with the NIS inside its 95 % bounds, and with the truth
# within 3 sigma, before a warning.
MIN_SHARE = 0.90
# Mean NEES below this: the sigmas are at least sqrt(3 / NEES) = 3 times the errors.
MIN_MEAN_NEES = 1.0 / 3.0


@dataclass
class NisTally:
    """Running innovation statistics over epochs: the sums :func:`nis_statistics` reports.

    Constant memory, so that the live filter can keep them over a reception of any
    length; :func:`nis_statistics` is one tally over a whole filter run.
    """

    total: float = 0.0
    dof: int = 0
    epochs: int = 0
    in_bounds: int = 0

    def add(self, epoch_nis: FloatArray, epoch_m: np.ndarray) -> None:
        """Count epochs with their NIS sums and numbers of measurements (0: no data)."""
        m = np.asarray(epoch_m)
        use = m > 0
        if not use.any():
            return
        nis = np.asarray(epoch_nis, dtype=float)[use]
        dof = m[use]
        inside = (nis >= chi2_ppf(0.025, dof)) & (nis <= chi2_ppf(0.975, dof))
        self.total += float(nis.sum())
        self.dof += int(dof.sum())
        self.epochs += int(use.sum())
        self.in_bounds += int(np.sum(inside))

    def statistics(self) -> dict[str, Any]:
        """NIS / dof with its chi-square 95 % interval, and the share of epochs in bounds."""
        dof = max(self.dof, 1)
        return {
            "epochs": self.epochs,
            "nis_per_dof": self.total / dof,
            "nis_per_dof_95_interval": [
                float(chi2_ppf(0.025, self.dof) / dof),
                float(chi2_ppf(0.975, self.dof) / dof),
            ],
            "fraction_of_epochs_in_95_bounds": self.in_bounds / max(self.epochs, 1),
        }


def nis_statistics(filt: FilterResult) -> dict[str, Any]:
    """The filter's innovation consistency: NIS against its chi-square distribution.

    Per epoch the sum of the normalised innovations squared of the
    measurements used is chi-square with as many degrees of freedom as
    measurements; the fraction of epochs inside the two-sided 95 % bounds
    should be about 0.95, and the total over the shot, divided by its
    degrees of freedom, about 1 (with its own 95 % interval).
    """
    tally = NisTally()
    tally.add(filt.epoch_nis, filt.epoch_m)
    return tally.statistics()


def static_nis_excess(instants: PressureData, shot: Shot) -> float:
    """Expected relative rise of NIS / dof from the taps' static-error shape.

    Each tap's shape components (:mod:`cevkf.pipeline.models.static_error`; independent,
    one sigma each) add ``<phi^2>`` over its readings to the variance of its
    innovations beyond the white noise the filter assumes; weighted by the samples
    of each tap.
    """
    readings = instant_readings(instants.y_pa, instants.weight)
    layout = shot.meta.layout
    terms = shape_terms(layout, shot.meta.calibration, readings)
    if not terms:
        return 0.0
    n = np.array([r.shape[0] for r in readings], dtype=float)
    share = np.zeros(layout.n_taps)
    for t in terms:
        phi = t(readings[t.tap])
        share[t.tap] += float(np.mean(phi * phi)) / layout.noise_sigma_pa[t.tap] ** 2
    return float(np.sum(n * share) / max(float(np.sum(n)), 1.0))


def nis_allowed_interval(
    nis: dict[str, Any], instants: PressureData, shot: Shot
) -> tuple[float, float, float]:
    """The interval the shot's NIS / dof may lie in, and the static error's share in it.

    ``nis``: the filter's :func:`nis_statistics`. The chi-square 95 % interval,
    widened by ``NOISE_TOLERANCE`` and at the top by :func:`static_nis_excess`.
    """
    excess = static_nis_excess(instants, shot)
    lo, hi = allowed_interval(nis, excess)
    return lo, hi, excess


def allowed_interval(nis: dict[str, Any], excess: float) -> tuple[float, float]:
    """The chi-square 95 % interval of NIS / dof widened for the noise figure and ``excess``.

    ``excess``: the static error's expected relative rise of NIS / dof
    (:func:`static_nis_excess`).
    """
    lo, hi = nis["nis_per_dof_95_interval"]
    lo, hi = lo * (1.0 - NOISE_TOLERANCE), hi * (1.0 + NOISE_TOLERANCE)
    return float(lo), float(hi * (1.0 + excess))


def truth_scores(
    estimates: dict[str, FlightEstimate], truth: FloatArray
) -> dict[str, dict[str, Any]]:
    """RMS error, share within 3 sigma and mean NEES of each estimator against the truth."""
    out: dict[str, dict[str, Any]] = {}
    for label, est in estimates.items():
        sc = score_flight(est.x, est.cov, truth)
        out[label] = {
            "mach_rms": float(sc.rms[0]),
            "alpha_rms_deg": float(np.degrees(sc.rms[1])),
            "beta_rms_deg": float(np.degrees(sc.rms[2])),
            "within_3sigma": {q: float(v) for q, v in zip(("mach", "alpha", "beta"),
                                                          sc.within_3sigma, strict=True)},
            "mean_nees": sc.mean_nees,
        }  # fmt: skip
    return out


def truth_notes(scores: dict[str, dict[str, Any]]) -> list[str]:
    """Warnings for the estimators whose sigmas do not describe their errors."""
    notes = []
    for label, s in scores.items():
        low = {q: v for q, v in s["within_3sigma"].items() if v < MIN_SHARE}
        nees = s["mean_nees"]
        if low:
            which = ", ".join(f"{q} at {v:.0%}" for q, v in low.items())
            notes.append(
                f"against the shot's truth the {label} has the truth within 3 sigma only for "
                f"{which} of the instants (at least {MIN_SHARE:.0%} expected; mean NEES "
                f"{nees:.3g}, 3 when consistent): its sigmas are too small"
            )
        elif nees < MIN_MEAN_NEES:
            notes.append(
                f"against the shot's truth the {label}'s sigmas are about "
                f"{np.sqrt(3.0 / max(nees, 1e-12)):.1f} times its errors (mean NEES {nees:.3g}, "
                "3 when consistent): they are not the uncertainty of these estimates"
            )
    return notes


def row_truth_scores(rows: list[dict[str, Any]], shot: Shot) -> dict[str, Any] | None:
    """:func:`truth_scores` of estimate rows (``cevkf replay``'s lines) against the shot's truth.

    A row holds Mach, alpha, beta and their sigmas but not their correlations, so
    the NEES is that of the diagonal covariance (``sum (e / sigma)^2``, 3 when
    consistent and the errors uncorrelated). Rows outside the truth's time span,
    or without finite estimates, are left out; None when none is left or the
    shot has no truth.
    """
    if shot.truth is None or not rows:
        return None
    keys = (("mach", "mach_sigma", 1.0), ("alpha_deg", "alpha_sigma_deg", np.pi / 180.0),
            ("beta_deg", "beta_sigma_deg", np.pi / 180.0))  # fmt: skip
    t = np.array([float(r.get("t_s", np.nan)) for r in rows])
    x = np.array([[float(r.get(k, np.nan)) * f for k, _, f in keys] for r in rows])
    sig = np.array([[float(r.get(k, np.nan)) * f for _, k, f in keys] for r in rows])
    tt = shot.truth.t_s
    ok = (
        np.isfinite(t) & (t >= tt[0]) & (t <= tt[-1])
        & np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(sig) & (sig > 0), axis=1)
    )  # fmt: skip
    if not ok.any():
        return None
    cov = np.einsum("ki,ij->kij", sig[ok] ** 2, np.eye(3))
    est = FlightEstimate(x[ok], cov)
    out = truth_scores({"causal filter": est}, truth_flight(shot, t[ok]))["causal filter"]
    out["instants"] = int(ok.sum())
    return out


def nis_notes(nis: dict[str, Any], lo: float, hi: float, label: str = "causal filter") -> list[str]:
    """Warnings for innovations that leave the band the noise model allows."""
    notes = []
    ratio = float(nis["nis_per_dof"])
    if not lo <= ratio <= hi:
        side = "above" if ratio > hi else "below"
        notes.append(
            f"the {label}'s NIS / dof over the shot is {ratio:.3f}, {side} the {lo:.3f}-{hi:.3f} "
            "its noise model allows: the pressure residuals are not the noise the estimators "
            "assume (pressure-model or transducer error beyond the model, or a wrong noise "
            "figure), and the sigmas may not describe the errors"
        )
    frac = float(nis["fraction_of_epochs_in_95_bounds"])
    if frac < MIN_SHARE:
        notes.append(
            f"only {frac:.0%} of the instants have the {label}'s NIS inside its 95 % bounds "
            f"(about 95 % expected, at least {MIN_SHARE:.0%} accepted)"
        )
    return notes


# More of the usable samples than this rejected by the NIS gate is no longer outliers.
GATED_SHARE_WARN = 0.05


def gate_notes(status: np.ndarray, epoch_t_s: FloatArray, label: str = "smoother") -> list[str]:
    """A warning when the NIS gate rejected more than :data:`GATED_SHARE_WARN` of the
    usable pressure samples (``status``: the final pass's sample status): the filter has
    then most likely lost the flight, and its gate keeps it lost. The record's longest
    gap between frames is named when it is several frame periods (lost frames: the
    motion model carries the flight across them)."""
    gated = int(np.sum(status == STATUS_GATED))
    usable = gated + int(np.sum(status == STATUS_USED))
    if usable == 0 or gated <= GATED_SHARE_WARN * usable:
        return []
    gap = ""
    dt = np.diff(np.asarray(epoch_t_s, dtype=float))
    if dt.size:
        typical, longest = float(np.median(dt)), float(dt.max())
        if longest > 5.0 * typical:
            gap = (f"; the record's longest gap between frames is {1e3 * longest:.1f} ms "
                   f"({longest / typical:.0f} frame periods)")  # fmt: skip
    return [
        f"the NIS gate rejected {gated} of the {usable} usable pressure samples "
        f"({100.0 * gated / usable:.0f} %), far more than outliers: the {label} has most "
        f"likely lost the flight{gap}; its estimates and sigmas are not to be trusted "
        "(cevkf batch, which carries no motion model across gaps, is the estimate to "
        "compare with)"
    ]


__all__ = [
    "GATED_SHARE_WARN",
    "MIN_MEAN_NEES",
    "MIN_SHARE",
    "NOISE_TOLERANCE",
    "NisTally",
    "allowed_interval",
    "gate_notes",
    "nis_allowed_interval",
    "nis_notes",
    "nis_statistics",
    "row_truth_scores",
    "static_nis_excess",
    "truth_notes",
    "truth_scores",
]
