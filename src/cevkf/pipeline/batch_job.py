"""The batch job: shot -> synchronised pressures -> batch estimator -> output files."""

from __future__ import annotations

import json
import platform
import resource
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cevkf.aerodb import bind, load_database
from cevkf.atmosphere import AtmosphereModel, StandardAtmosphere, read_sounding
from cevkf.core.types import FloatArray
from cevkf.errors import InputError, is_number
from cevkf.estimators.batch import (
    BatchOptions,
    BatchSolution,
    PressureData,
    Prior,
    initial_mach,
    solve_batch,
)
from cevkf.pressure import PressureModel
from cevkf.shot.model import Shot
from cevkf.tables import atomic_path, read_json_object, write_csv_atomic

# Mach sigma is per radar fix (wind makes ground speed differ from airspeed by a
# few m/s); angle of attack and sideslip have no a priori unless the user gives one.
DEFAULT_LOCAL_PRIOR = {"mach_sigma": 0.01, "alpha_sigma_deg": None, "beta_sigma_deg": None}
PRIOR_KEYS = {
    "mach_sigma",
    "alpha_sigma_deg",
    "beta_sigma_deg",
    "mach_source",
    "alpha_deg",
    "beta_deg",
    "taps",
}
TAP_PRIOR_KEYS = {"scale", "scale_sigma", "bias_pa", "bias_sigma_pa"}


def shot_atmosphere(shot: Shot, base: Path | None = None) -> AtmosphereModel:
    """The atmosphere model a shot's metadata names (standard by default)."""
    a = shot.meta.atmosphere
    if a.get("model", "standard") == "sounding" and a.get("sounding"):
        p = Path(str(a["sounding"]))
        return read_sounding(p if p.is_absolute() or base is None else base / p)
    return StandardAtmosphere(delta_t_k=float(a.get("delta_t_k", 0.0)))


def pressure_data(shot: Shot, atmosphere: AtmosphereModel) -> PressureData:
    """Synchronise the tap channels into one row per instant.

    When every tap has the same samples (one word per minor frame, dropouts
    removing whole frames) the instants are the frames, at the taps' mean
    timestamp: the word offsets within a frame (< 90 us at 11.5 kHz) are far
    shorter than the flight's time scales. Otherwise every tap is linearly
    interpolated to the first tap's timestamps. Saturated samples get zero
    weight; ambient pressure follows the radar altitude when there is radar,
    else the launch altitude.
    """
    layout = shot.meta.layout
    chans = []
    for tap in layout.tap_ids:
        if tap not in shot.channels:
            raise InputError(f"shot has no channel for tap {tap!r} of its layout")
        chans.append(shot.channels[tap])
    lengths = {c.t_s.shape[0] for c in chans}
    period = np.median(np.diff(chans[0].t_s)) if chans[0].t_s.shape[0] > 1 else np.inf
    same_frames = len(lengths) == 1 and all(
        np.max(np.abs(c.t_s - chans[0].t_s)) < 0.5 * period for c in chans
    )
    if same_frames:
        t = np.mean([c.t_s for c in chans], axis=0)
        y = np.column_stack([c.values for c in chans])
        sat = np.column_stack([c.saturated() for c in chans])
    else:
        t = chans[0].t_s
        y = np.column_stack(
            [np.interp(t, c.t_s, c.values, left=np.nan, right=np.nan) for c in chans]
        )
        sat = np.column_stack(
            [np.interp(t, c.t_s, c.saturated().astype(float)) > 0 for c in chans]
        ) | ~np.isfinite(y)
        y = np.nan_to_num(y)
    w = np.where(sat, 0.0, 1.0 / layout.noise_sigma_pa[None, :] ** 2)
    alt0 = float(shot.meta.launch.get("altitude_m", 0.0))
    h: FloatArray
    if shot.radar is not None and shot.radar.t_s.shape[0] >= 2:
        h = alt0 + np.asarray(np.interp(t, shot.radar.t_s, shot.radar.position_m[:, 1]))
    else:
        h = np.full(t.shape[0], alt0)
    p_inf = np.asarray(atmosphere.at(h).p_pa, dtype=float)
    return PressureData(t, y, w, p_inf)


def radar_mach(shot: Shot, atmosphere: AtmosphereModel, t: FloatArray) -> FloatArray | None:
    """Radar speed over the local speed of sound at ``t`` (None without radar)."""
    if shot.radar is None or shot.radar.t_s.shape[0] < 2:
        return None
    r = shot.radar
    speed = np.linalg.norm(r.velocity_m_s, axis=1)
    alt0 = float(shot.meta.launch.get("altitude_m", 0.0))
    a = np.asarray(atmosphere.at(alt0 + r.position_m[:, 1]).a_m_s, dtype=float)
    # Radar speed is ground speed: with no wind estimate it is the airspeed.
    from scipy.interpolate import PchipInterpolator

    return np.asarray(PchipInterpolator(r.t_s, speed / a, extrapolate=True)(t), dtype=float)


def stagnation_mach(shot: Shot, data: PressureData) -> FloatArray:
    """Mach from the nose tap read as a stagnation pressure (thesis figure 7.3).

    Uses the shot's a priori calibration; exact at zero incidence, low at
    incidence (the nose then sees less than the stagnation pressure).
    """
    layout = shot.meta.layout
    cal = shot.meta.calibration
    return initial_mach(data, layout.cone_rad, np.concatenate([cal.scale, cal.bias_pa]))


def read_prior_file(path: str | Path | None) -> dict[str, Any]:
    """A prior file (JSON): local sigmas and optional per-tap calibration priors."""
    if path is None:
        return {}
    p = Path(path)
    doc = read_json_object(p, what="prior")
    for key, value in doc.items():
        if key not in PRIOR_KEYS:
            raise InputError(
                f"unknown key (known: {', '.join(sorted(PRIOR_KEYS))})", path=p, field=key
            )
        if key == "taps":
            if not isinstance(value, dict):
                raise InputError("expected an object of tap -> {scale, ...}", path=p, field=key)
            for tap, entry in value.items():
                if not isinstance(entry, dict):
                    raise InputError("expected an object", path=p, field=f"taps.{tap}")
                for k2, v2 in entry.items():
                    if k2 not in TAP_PRIOR_KEYS:
                        raise InputError(
                            f"unknown key (known: {', '.join(sorted(TAP_PRIOR_KEYS))})",
                            path=p,
                            field=f"taps.{tap}.{k2}",
                        )
                    if not is_number(v2):
                        raise InputError("expected a number", path=p, field=f"taps.{tap}.{k2}")
        elif key == "mach_source":
            if value not in ("radar", "nose"):
                raise InputError("expected 'radar' or 'nose'", path=p, field=key)
        elif key.endswith(("sigma", "sigma_deg")):
            # null: no a priori on that parameter.
            if value is not None and not (is_number(value) and value > 0):
                raise InputError("expected a positive number or null", path=p, field=key)
        elif not is_number(value):
            raise InputError("expected a number", path=p, field=key)
    return doc


def build_prior(
    shot: Shot,
    data: PressureData,
    atmosphere: AtmosphereModel,
    doc: dict[str, Any],
    prior_path: Path | None = None,
) -> tuple[Prior, str]:
    """A priori means and sigmas for the minimum-variance method.

    Local parameters. Mach: from radar speed over the speed of sound
    (``mach_source: radar``, the default when there is radar), with
    ``mach_sigma`` per radar fix; because one fix informs the many telemetry
    instants between fixes, the per-instant sigma is inflated by
    ``sqrt(instants / fixes)`` so that the prior counts once per fix, not once
    per instant. Without radar there is no Mach prior unless ``mach_source:
    nose`` asks for the nose tap's stagnation Mach (data used twice: weakly).
    Angle of attack and sideslip: no prior by default. A prior mean of zero
    with a finite sigma, applied independently at every instant, adds up over
    thousands of instants to a strong pull on the weakly determined common
    offset (angle offset against differential scale and bias of opposite
    taps) and biases the estimate; give ``alpha_deg``/``alpha_sigma_deg``
    only when they are real knowledge.

    Global: the shot's transducer calibration (``layout.taps[i].scale_prior``
    ...), overridden per tap by the file.
    """
    layout = shot.meta.layout
    n = layout.n_taps
    cal = shot.meta.calibration
    g_mean = np.concatenate([cal.scale, cal.bias_pa]).astype(float)
    g_sigma = np.concatenate([cal.scale_sigma, cal.bias_sigma_pa]).astype(float)
    for tap, entry in doc.get("taps", {}).items():
        if tap not in layout.tap_ids:
            raise InputError(f"unknown tap {tap!r}", path=prior_path, field=f"taps.{tap}")
        j = layout.index(tap)
        g_mean[j] = entry.get("scale", g_mean[j])
        g_sigma[j] = entry.get("scale_sigma", g_sigma[j])
        g_mean[n + j] = entry.get("bias_pa", g_mean[n + j])
        g_sigma[n + j] = entry.get("bias_sigma_pa", g_sigma[n + j])

    def sigma(key: str, scale: float = 1.0) -> float:
        value = doc.get(key, DEFAULT_LOCAL_PRIOR[key])
        return np.inf if value is None else float(value) * scale

    source = doc.get("mach_source", "radar" if shot.radar is not None else "none")
    mach_sigma = sigma("mach_sigma")
    mach: FloatArray | None = None
    if source == "radar":
        mach = radar_mach(shot, atmosphere, data.t_s)
        if mach is None:
            raise InputError(
                "mach_source 'radar' but the shot has no radar",
                path=prior_path,
                field="mach_source",
            )
        assert shot.radar is not None
        inside = np.sum((shot.radar.t_s >= data.t_s[0]) & (shot.radar.t_s <= data.t_s[-1]))
        mach_sigma *= np.sqrt(data.n_instants / max(int(inside), 1))
    elif source == "nose":
        mach = initial_mach(data, layout.cone_rad, g_mean)
    else:
        mach_sigma = np.inf
    if mach is None:
        mach = np.full(data.n_instants, 1.0)
    x_mean = np.column_stack(
        [
            mach,
            np.full(data.n_instants, np.radians(float(doc.get("alpha_deg", 0.0)))),
            np.full(data.n_instants, np.radians(float(doc.get("beta_deg", 0.0)))),
        ]
    )
    x_sigma = np.array(
        [
            mach_sigma,
            sigma("alpha_sigma_deg", np.pi / 180.0),
            sigma("beta_sigma_deg", np.pi / 180.0),
        ]
    )
    return Prior(x_mean, x_sigma, g_mean, g_sigma), source


@dataclass(frozen=True)
class BatchRun:
    """Everything a batch job produced."""

    solution: BatchSolution
    data: PressureData
    prior: Prior
    mach_source: str
    model: PressureModel


def run_batch(
    shot: Shot,
    *,
    method: str = "minvar",
    scale_bias: bool = True,
    prior_path: str | Path | None = None,
    database: str | None = None,
    options: BatchOptions | None = None,
) -> BatchRun:
    """Run the thesis's batch method on a shot."""
    atmosphere = shot_atmosphere(shot)
    data = pressure_data(shot, atmosphere)
    doc = read_prior_file(prior_path)
    prior, source = build_prior(
        shot, data, atmosphere, doc, None if prior_path is None else Path(prior_path)
    )
    model = bind(load_database(database), shot.meta.layout)
    opt = options or BatchOptions()
    if not scale_bias:
        opt = BatchOptions(**{**opt.__dict__, "estimate_global": False})
    sol = solve_batch(model, data, method=method, prior=prior, options=opt)
    return BatchRun(sol, data, prior, source, model)


def write_outputs(
    run: BatchRun, shot: Shot, out: str | Path, extra: dict[str, Any]
) -> dict[str, Any]:
    """Write ``estimates.csv``, ``taps.csv``, ``residuals.csv`` and ``summary.json``."""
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
        }
    )
    write_csv_atomic(est, out_dir / "estimates.csv")
    layout = shot.meta.layout
    gs = sol.g_sigma
    n = layout.n_taps
    taps = pd.DataFrame(
        {
            "tap": list(layout.tap_ids),
            "scale": sol.scale,
            "scale_sigma": gs[:n],
            "bias_pa": sol.bias_pa,
            "bias_sigma_pa": gs[n:],
            "residual_rms_pa": np.sqrt(np.nanmean(sol.residual_pa**2, axis=0)),
            "samples_used": np.sum(np.isfinite(sol.residual_pa), axis=0),
        }
    )
    write_csv_atomic(taps, out_dir / "taps.csv")
    res = pd.DataFrame(
        {
            "t_s": data.t_s,
            **{f"{t}_residual_pa": sol.residual_pa[:, j] for j, t in enumerate(layout.tap_ids)},
        }
    )
    write_csv_atomic(res, out_dir / "residuals.csv")
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    summary = {
        "shot": shot.meta.shot_id,
        "method": sol.method,
        "scale_bias_estimated": bool(np.any(sol.g_cov != 0)),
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
        "solve_time_s": sol.timing_s,
        "peak_rss_mb": peak_kb / 1024.0 if sys.platform != "darwin" else peak_kb / 2**20,
        "warnings": sol.warnings,
        "cost_history": sol.history,
        "python": platform.python_version(),
        **extra,
    }
    with atomic_path(out_dir / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2) + "\n")
    return summary
