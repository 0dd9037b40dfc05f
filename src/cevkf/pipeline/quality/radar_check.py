"""An estimate's Mach against the radar's: a check of the pressure model from outside it.

Every estimator reads Mach from the pressures through the pressure model, so
an error of the model the estimator does not carry moves its Mach with
nothing in its own residuals to show it: measured on random 3 %-of-Cp_max
departures of the pressure law (``tools/model_error.py --truths perturbed
--model-error-pct 3``), the batch method's Mach was off by 0.022 and 0.037
with sigma 0.006-0.008 on two draws of six, where its fit's chi-square per
degree of freedom stayed inside the band the static error allows. The radar
measures the speed independently of every pressure: its fixes turn into Mach
through the shot's atmosphere (:func:`cevkf.pipeline.inputs.ambient.radar_fix_mach`).

The statistic is the mean over the fixes inside the estimate's span of the
estimate (interpolated to each fix) minus the radar Mach, against its
standard deviation

    sigma_D^2 = sigma_fix^2 / n + (RADAR_COMMON_REL * M)^2 + mean(sigma_est)^2

``sigma_fix``: the radar Mach's per-fix sigma (the prior file's
``mach_sigma``, 0.01 by default), independent from fix to fix;
:data:`RADAR_COMMON_REL` of Mach in common to every fix (the speed of sound
of a temperature known to about 1.7 K, no wind); and the estimate's own
sigma taken as fully correlated over the shot (its error is a bias more than
noise: the conservative side). Where the radar is the batch method's Mach
prior the estimate is pulled towards it, so the check can only fire less
often. ``|z| > RADAR_Z_LIMIT`` is a warning: the estimate's sigma do not
cover its disagreement with the radar (the pressure model is wrong beyond
its error family, or the radar's Mach is: wind, the temperature).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from cevkf.atmosphere import AtmosphereModel
from cevkf.core.types import FloatArray
from cevkf.pipeline.inputs.ambient import radar_fix_mach
from cevkf.shot.model import Shot

# Share of Mach in common to every radar fix (the speed of sound at a temperature known to
# about 1.7 K: 0.3 % of the speed of sound; no wind).
RADAR_COMMON_REL = 0.003
# |z| beyond this is a warning (0.3 % of consistent shots).
RADAR_Z_LIMIT = 3.0
# Fewest fixes inside the estimate's span for a check.
MIN_FIXES = 3


@dataclass(frozen=True)
class RadarAgreement:
    """The mean difference of an estimate's Mach from the radar's over the radar fixes.

    Attributes
    ----------
    fixes : int
        Radar fixes inside the estimate's span.
    mean_difference : float
        Mean of estimate minus radar Mach at the fixes.
    sigma : float
        Its standard deviation (the module docstring).
    z : float
        ``mean_difference / sigma``.
    """

    fixes: int
    mean_difference: float
    sigma: float
    z: float

    def as_dict(self) -> dict[str, Any]:
        """As ``summary.json`` stores it (with the limit it is held to)."""
        return {**asdict(self), "z_limit": RADAR_Z_LIMIT}


def radar_agreement(
    shot: Shot,
    atmosphere: AtmosphereModel,
    t_s: FloatArray,
    mach: FloatArray,
    mach_sigma: FloatArray,
    fix_sigma: float,
) -> RadarAgreement | None:
    """How an estimate's Mach (at instants ``t_s``, with sigma) agrees with the radar's.

    None without radar, or with fewer than :data:`MIN_FIXES` fixes inside the
    span of the estimate's finite values.
    """
    fixes = radar_fix_mach(shot, atmosphere)
    if fixes is None:
        return None
    t = np.asarray(t_s, dtype=float)
    m = np.asarray(mach, dtype=float)
    s = np.asarray(mach_sigma, dtype=float)
    ok = np.isfinite(t) & np.isfinite(m) & np.isfinite(s)
    if ok.sum() < 2:
        return None
    t, m, s = t[ok], m[ok], s[ok]
    tf, mf = fixes
    inside = (tf >= t[0]) & (tf <= t[-1]) & np.isfinite(mf)
    n = int(inside.sum())
    if n < MIN_FIXES:
        return None
    d = np.interp(tf[inside], t, m) - mf[inside]
    s_est = float(np.mean(np.interp(tf[inside], t, s)))
    m_mean = float(np.mean(mf[inside]))
    sigma = float(np.sqrt(fix_sigma**2 / n + (RADAR_COMMON_REL * m_mean) ** 2 + s_est**2))
    mean = float(np.mean(d))
    return RadarAgreement(n, mean, sigma, mean / sigma)


def row_radar_agreement(
    rows: list[dict[str, Any]], shot: Shot, atmosphere: AtmosphereModel, fix_sigma: float
) -> RadarAgreement | None:
    """:func:`radar_agreement` of estimate rows (``t_s``, ``mach``, ``mach_sigma``: the
    lines of ``cevkf replay`` and ``cevkf live``)."""
    if not rows or shot.radar is None:
        return None
    t, m, s = (np.array([_number(r.get(k)) for r in rows]) for k in ("t_s", "mach", "mach_sigma"))
    order = np.argsort(t, kind="stable")
    return radar_agreement(shot, atmosphere, t[order], m[order], s[order], fix_sigma)


def _number(v: Any) -> float:
    """A row's value as a float (NaN when missing)."""
    return float("nan") if v is None else float(v)


def radar_notes(agreement: RadarAgreement | None, label: str) -> list[str]:
    """A warning when the estimate's Mach disagrees with the radar's beyond its sigma."""
    if agreement is None or not abs(agreement.z) > RADAR_Z_LIMIT:
        return []
    a = agreement
    return [
        f"the {label}'s Mach differs from the radar's by {a.mean_difference:+.4f} on average over "
        f"{a.fixes} radar fixes, {abs(a.z):.1f} times the {a.sigma:.4f} its sigma and the radar's "
        "allow: its Mach sigma do not cover this (the pressure model is wrong beyond the error "
        "the estimator carries, or the radar Mach is: wind, the temperature; docs/model_error.md)"
    ]


__all__ = [
    "MIN_FIXES",
    "RADAR_COMMON_REL",
    "RADAR_Z_LIMIT",
    "RadarAgreement",
    "radar_agreement",
    "radar_notes",
    "row_radar_agreement",
]
