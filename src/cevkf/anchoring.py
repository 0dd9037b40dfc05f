"""Anchoring a fitted table to wind-tunnel points (thesis eq. 5.4).

At each wind-tunnel Mach ``M_w`` the coefficients at the points' cone angle are
corrected by the least-squares solution of

    B dc = Cp_WT - Cp_model,     B = dCp/dc (the form's basis functions)

(the thesis writes it with the pseudo-inverse of the partials; the model is
linear in ``c``, so one step is exact). Corrections are interpolated linearly
in Mach between wind-tunnel Machs and held below the first. Above the last
wind-tunnel Mach the thesis applies half of the correction found there; we
blend from the full to the half correction with a C1 smoothstep over
``blend_mach`` so that the table stays C1 in Mach (a step would ring in the
cubic spline). Coefficients the table holds at zero for regularity
(``c2, c6``) stay zero.

A seven-term table needs points that determine every free coefficient. A
harmonic table has ten, more than sparse wind-tunnel points (three clock
angles, as in the thesis) can tell apart: its terms are taken in order and a
term the points cannot distinguish from the earlier ones is left uncorrected
(reported). The four Newtonian terms ``h1..h4`` must be determined.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.interpolate import CubicSpline

from cevkf.aerodb import AeroDatabase, irregular_terms
from cevkf.core.cpseries import series_basis
from cevkf.core.flow import cp_max
from cevkf.core.types import FloatArray
from cevkf.errors import InputError
from cevkf.tables import read_csv_table

WT_COLUMNS = ("mach", "cone_deg", "alpha_t_deg", "clock_deg", "cp")
_MACH_TOL = 1e-9


# The smallest epsilon sigma anchoring writes: the wind tunnel's own repeatability
# (about 0.005 of Cp_max), so a table that matches its points is not taken as exact.
MIN_ANCHORED_EPSILON_SIGMA = 0.005


@dataclass(frozen=True)
class WindTunnelPoints:
    """Wind-tunnel pressure coefficients at one cone angle.

    ``clock_rad`` is the tap's clock angle relative to the wind, ``phi - phi_w``
    (the sting pitches the model, so the windward ray is at 0).
    """

    mach: FloatArray
    cone_rad: float
    alpha_t_rad: FloatArray
    clock_rad: FloatArray
    cp: FloatArray


@dataclass(frozen=True)
class AnchorReport:
    """Corrections found at the wind-tunnel Machs and the residuals before/after."""

    mach: FloatArray
    correction: FloatArray  # (n_wt_mach, n_coeffs)
    rms_before: FloatArray
    rms_after: FloatArray
    uncorrected: tuple[tuple[int, ...], ...] = ()  # per wind-tunnel Mach: terms left alone
    # The table's discrepancy from the wind tunnel in units of the FADS epsilon's shape.
    epsilon_sigma: float = float("nan")
    # ... and in units of Cp_max: the size of the model-error shape coefficients.
    shape_sigma: float = float("nan")


def epsilon_equivalent(
    resid: FloatArray, mach: FloatArray, cone_rad: float, alpha_t_rad: FloatArray,
    clock_rad: FloatArray, gamma: float,
) -> float:  # fmt: skip
    """RMS of a Cp discrepancy in units of the FADS epsilon term ``Cp_max sin^2 eta``.

    ``sqrt(sum r^2 / sum t^2)``: the epsilon that spreads as much pressure error as
    the discrepancy does, where ``cos eta = cos lam cos aT + sin lam sin aT cos D``.
    """
    cos_eta = np.cos(cone_rad) * np.cos(alpha_t_rad) + np.sin(cone_rad) * np.sin(
        alpha_t_rad
    ) * np.cos(clock_rad)
    t = cp_max(mach, gamma) * (1.0 - cos_eta**2)
    den = float(np.sum(t * t))
    return float(np.sqrt(np.sum(resid * resid) / den)) if den > 0.0 else float("nan")


def shape_equivalent(resid: FloatArray, mach: FloatArray, gamma: float) -> float:
    """RMS of a Cp discrepancy in units of ``Cp_max``: the size of the model-error shape
    coefficients (:mod:`cevkf.core.modelerror`) that spreads as much pressure error."""
    r = np.asarray(resid, dtype=float) / cp_max(mach, gamma)
    return float(np.sqrt(np.mean(r * r))) if r.size else float("nan")


THESIS_CLOCK_COLUMNS = ("clock_thesis_deg", "psi_thesis_deg")


def read_wind_tunnel_points(path: str | Path) -> list[WindTunnelPoints]:
    """Read wind-tunnel points (``mach, cone_deg, alpha_t_deg, clock_deg, cp``).

    Instead of ``clock_deg`` (the tap's clock angle relative to the wind, ours),
    the points may give the thesis's convention (:mod:`cevkf.core.thesis`):
    ``clock_thesis_deg`` (the tap's clock angle, from the body's +z axis) and
    optionally ``psi_thesis_deg`` (the wind angle psi of eq. 5.3, 0 when absent:
    the sting pitches the model nose up, alpha = alpha_t > 0); the clock angle
    relative to the wind is then ``clock_thesis_deg + psi_thesis_deg``.

    Returns one :class:`WindTunnelPoints` per cone angle.
    """
    p = Path(path)
    base = ("mach", "cone_deg", "alpha_t_deg", "cp")
    head = read_csv_table(
        p, required=base, optional=("clock_deg", *THESIS_CLOCK_COLUMNS), what="wind-tunnel points"
    ).columns
    thesis = "clock_thesis_deg" in head
    if thesis and "clock_deg" in head:
        raise InputError(
            "give clock_deg (relative to the wind) or clock_thesis_deg, not both",
            path=p,
            column="clock_thesis_deg",
        )
    if "psi_thesis_deg" in head and not thesis:
        raise InputError("psi_thesis_deg needs clock_thesis_deg", path=p, column="psi_thesis_deg")
    clock_cols = [c for c in ("clock_thesis_deg", "psi_thesis_deg") if c in head] if thesis else []
    required = (*base, *(clock_cols or ["clock_deg"]))
    df = read_csv_table(p, required=required, numeric=required, what="wind-tunnel points")
    if thesis:
        rel = df["clock_thesis_deg"].to_numpy(dtype=float)
        if "psi_thesis_deg" in df.columns:
            rel = rel + df["psi_thesis_deg"].to_numpy(dtype=float)
    else:
        rel = df["clock_deg"].to_numpy(dtype=float)
    out = []
    cones = df["cone_deg"].to_numpy(dtype=float)
    for cone in np.unique(cones):
        sel = cones == cone
        grp = df[sel]
        out.append(
            WindTunnelPoints(
                grp["mach"].to_numpy(dtype=float),
                float(np.radians(cone)),
                np.radians(grp["alpha_t_deg"].to_numpy(dtype=float)),
                np.radians(rel[sel]),
                grp["cp"].to_numpy(dtype=float),
            )
        )
    return out


# Harmonic form: the Newtonian terms h1..h4, which the points must determine.
_HARMONIC_CORE = 4


def _determined_terms(X: FloatArray, candidates: list[int], form: str) -> list[int] | None:
    """The candidate terms the points determine (``None``: not enough for the form).

    Series: all or nothing. Harmonic: in order, each term kept if it adds to
    the rank of the columns kept so far; the first four must all be kept.
    """
    if form == "series":
        return candidates if np.linalg.matrix_rank(X[:, candidates]) == len(candidates) else None
    kept: list[int] = []
    for q in candidates:
        if np.linalg.matrix_rank(X[:, [*kept, q]]) == len(kept) + 1:
            kept.append(q)
        elif q < _HARMONIC_CORE:
            return None
    return kept


def _smoothstep(x: FloatArray) -> FloatArray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def anchor(
    db: AeroDatabase,
    points: WindTunnelPoints,
    *,
    blend_mach: float = 0.25,
    high_mach_fraction: float = 0.5,
) -> tuple[AeroDatabase, AnchorReport]:
    """Correct ``db`` at ``points.cone_rad`` so that the model passes through the points.

    Parameters
    ----------
    db : AeroDatabase
        Table to anchor (e.g. the CFD- or Newtonian-fitted one).
    points : WindTunnelPoints
        Wind-tunnel Cp at one cone angle, at one or more Mach numbers. Each
        Mach needs enough points to determine the free coefficients (three
        total angles of attack and three clock angles suffice).
    blend_mach : float
        Width in Mach of the blend from the full to the partial correction
        above the last wind-tunnel Mach.
    high_mach_fraction : float
        Fraction of the last correction applied far above it (thesis: 1/2).

    Returns
    -------
    AeroDatabase
        Anchored copy; if the cone angle is not on the grid it is inserted.
    AnchorReport
    """
    lam = float(points.cone_rad)
    n_q = db.n_coeffs
    free = [q for q in range(n_q) if not (db.regular and q in irregular_terms(db.form))]
    # Insert the cone angle into the grid if needed (values from the cone spline).
    hit = np.flatnonzero(np.abs(db.cone_rad - lam) <= np.radians(1e-6))
    if hit.size:
        j = int(hit[0])
        cone = db.cone_rad
        coeffs = db.coeffs.copy()
    else:
        col = db.cone_coefficients(np.array([lam]))
        j = int(np.searchsorted(db.cone_rad, lam))
        cone = np.insert(db.cone_rad, j, lam)
        coeffs = np.insert(db.coeffs, j, col[:, 0], axis=1)
    wt_mach = np.unique(np.round(points.mach, 9))
    corrections = np.zeros((wt_mach.shape[0], n_q))
    rms_before = np.empty(wt_mach.shape[0])
    rms_after = np.empty(wt_mach.shape[0])
    uncorrected: list[tuple[int, ...]] = []
    before = np.empty(points.cp.shape[0])
    # The table at this cone angle (now a grid column), through the same C2 spline
    # in Mach that the model uses.
    table_at_cone = CubicSpline(db.mach, coeffs[:, j, :], axis=0)
    for w, mw in enumerate(wt_mach):
        sel = np.abs(points.mach - mw) <= 1e-6
        B = series_basis(points.alpha_t_rad[sel], points.clock_rad[sel], db.form)
        c_model = table_at_cone(mw)
        resid = points.cp[sel] - B @ c_model
        before[sel] = resid
        used = _determined_terms(B, free, db.form)
        if used is None:
            need = len(free) if db.form == "series" else _HARMONIC_CORE
            raise InputError(
                f"wind-tunnel points at Mach {mw:g}, cone {np.degrees(lam):g} deg cannot "
                f"determine the {need} {'free' if db.form == 'series' else 'Newtonian'} "
                "coefficients: add total angles of attack or clock angles"
            )
        uncorrected.append(tuple(q for q in free if q not in used))
        X = B[:, used]
        dc, *_ = np.linalg.lstsq(X, resid, rcond=None)
        corrections[w, used] = dc
        rms_before[w] = float(np.sqrt(np.mean(resid**2)))
        rms_after[w] = float(np.sqrt(np.mean((resid - X @ dc) ** 2)))
    # Corrections on the table's Mach grid.
    m = db.mach
    delta = np.empty((m.shape[0], n_q))
    for q in range(n_q):
        delta[:, q] = np.interp(m, wt_mach, corrections[:, q])  # held outside
    last = wt_mach[-1]
    above = m > last + _MACH_TOL
    w_full = 1.0 - (1.0 - high_mach_fraction) * _smoothstep((m - last) / blend_mach)
    delta[above] *= w_full[above, None]
    coeffs[:, j, :] += delta
    meta = dict(db.metadata)
    prev = meta.get("anchored", "")
    entry = f"cone {np.degrees(lam):g} deg at Mach {', '.join(f'{x:g}' for x in wt_mach)}"
    meta["anchored"] = f"{prev}; {entry}" if prev else entry
    # The uncertainty model: the tables at the cone angles not anchored are as wrong as
    # this one was, so the discrepancy found here becomes the epsilon sigma and the shape
    # sigma (the largest over the anchorings), unless the table's author gave them.
    eps_sigma = epsilon_equivalent(before, points.mach, lam, points.alpha_t_rad,
                                   points.clock_rad, db.gamma)  # fmt: skip
    given = "uncertainty_epsilon_sigma" in db.metadata
    if not given or "uncertainty_epsilon_sigma_anchoring" in db.metadata:
        old_sigma = float(meta.get("uncertainty_epsilon_sigma_anchoring", 0.0))
        new_sigma = max(old_sigma, eps_sigma, MIN_ANCHORED_EPSILON_SIGMA)
        meta["uncertainty_epsilon_sigma_anchoring"] = f"{new_sigma:.6g}"
        meta["uncertainty_epsilon_sigma"] = f"{new_sigma:.6g}"
    # The shape coefficients' a priori likewise, in units of Cp_max.
    shape_sigma = shape_equivalent(before, points.mach, db.gamma)
    if "uncertainty_shape_sigma" not in db.metadata or (
        "uncertainty_shape_sigma_anchoring" in db.metadata
    ):
        old_shape = float(meta.get("uncertainty_shape_sigma_anchoring", 0.0))
        new_shape = max(old_shape, shape_sigma, MIN_ANCHORED_EPSILON_SIGMA)
        meta["uncertainty_shape_sigma_anchoring"] = f"{new_shape:.6g}"
        meta["uncertainty_shape_sigma"] = f"{new_shape:.6g}"
    anchored = AeroDatabase(m.copy(), cone.copy(), coeffs, db.gamma, meta, form=db.form)
    return anchored, AnchorReport(
        wt_mach, corrections, rms_before, rms_after, tuple(uncorrected), eps_sigma, shape_sigma
    )


def points_frame(points: WindTunnelPoints) -> pd.DataFrame:
    """Wind-tunnel points as a table in file units."""
    return pd.DataFrame(
        {
            "mach": points.mach,
            "cone_deg": np.full(points.mach.shape, np.degrees(points.cone_rad)),
            "alpha_t_deg": np.degrees(points.alpha_t_rad),
            "clock_deg": np.degrees(points.clock_rad),
            "cp": points.cp,
        }
    )
