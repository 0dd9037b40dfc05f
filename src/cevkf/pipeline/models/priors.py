"""The a priori of every estimator: the prior file, the transducers' calibration, radar Mach.

One builder for the batch method, the smoothing job and the live filter (they
share the :class:`~cevkf.estimators.batch.Prior` it returns): the prior file
(JSON, docs/batch.md: local sigmas, a Mach source, per-tap calibration,
noise and static error) read and checked with every error naming its field;
the shot's transducer calibration overridden per tap by it; and the radar's
Mach as the Mach prior, its per-fix sigma spread over the instants between
fixes so that a fix counts once.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from cevkf.atmosphere import AtmosphereModel
from cevkf.core.types import FloatArray
from cevkf.errors import InputError, is_number
from cevkf.estimators.batch import PressureData, Prior
from cevkf.pipeline.inputs.ambient import radar_mach
from cevkf.shot.model import Shot
from cevkf.tables import read_json_object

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
    "calibration",  # written by cevkf calibrate: the record's details, not read
}
TAP_PRIOR_KEYS = {
    "scale",
    "scale_sigma",
    "bias_pa",
    "bias_sigma_pa",
    "noise_sigma_pa",
    "static_error_pa",
}
MACH_SOURCES = ("radar", "none")
NOSE_REFUSED = (
    "'nose' is no longer accepted: the nose tap read as a stagnation pressure is biased low "
    "at incidence (about -0.08 Mach on the sample shot) and its pressure is already in the "
    "fit, so as a prior it counts the same data twice and pulls Mach and alpha off while "
    "reporting small sigmas; use 'none' (no Mach prior; the fit still starts from the "
    "nose-tap Mach) or 'radar'"
)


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
                    if k2 == "noise_sigma_pa" and not v2 > 0:
                        raise InputError(
                            "expected a positive number", path=p, field=f"taps.{tap}.{k2}"
                        )
                    if k2 == "static_error_pa" and not v2 >= 0:
                        raise InputError("expected a number >= 0", path=p, field=f"taps.{tap}.{k2}")
        elif key == "calibration":
            if not isinstance(value, dict):
                raise InputError(
                    "expected an object (written by cevkf calibrate)", path=p, field=key
                )
        elif key == "mach_source":
            if value == "nose":
                raise InputError(NOSE_REFUSED, path=p, field=key)
            if value not in MACH_SOURCES:
                raise InputError("expected 'radar' or 'none'", path=p, field=key)
        elif key.endswith(("sigma", "sigma_deg")):
            # null: no a priori on that parameter.
            if value is not None and not (is_number(value) and value > 0):
                raise InputError("expected a positive number or null", path=p, field=key)
        elif not is_number(value):
            raise InputError("expected a number", path=p, field=key)
        elif not abs(value) <= (90.0 if key == "beta_deg" else 180.0):
            raise InputError(f"angle {value} deg is impossible", path=p, field=key)
    return doc


def apply_transducer_prior(
    shot: Shot, doc: dict[str, Any], prior_path: str | Path | None = None
) -> Shot:
    """The shot with the prior file's per-tap ``noise_sigma_pa`` and ``static_error_pa``.

    A calibration (``cevkf calibrate``) measures each transducer's noise and
    non-linearity; they replace the shot's ``layout.taps[i].noise_sigma_pa`` and
    ``static_error_pa`` for the estimation. Taps the file does not name keep theirs.
    """
    entries = doc.get("taps", {})
    if not any("noise_sigma_pa" in e or "static_error_pa" in e for e in entries.values()):
        return shot
    layout = shot.meta.layout
    cal = shot.meta.calibration
    noise = np.array(layout.noise_sigma_pa, dtype=float)
    static = np.array(cal.static_error_bounds(layout.full_scale_pa), dtype=float)
    for tap, entry in entries.items():
        if tap not in layout.tap_ids:
            raise InputError(
                f"unknown tap {tap!r}",
                path=None if prior_path is None else Path(prior_path),
                field=f"taps.{tap}",
            )
        j = layout.index(tap)
        noise[j] = entry.get("noise_sigma_pa", noise[j])
        static[j] = entry.get("static_error_pa", static[j])
    meta = dataclasses.replace(
        shot.meta,
        layout=dataclasses.replace(layout, noise_sigma_pa=noise),
        calibration=dataclasses.replace(cal, static_error_pa=static),
    )
    return dataclasses.replace(shot, meta=meta)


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
    per instant. Without radar, or with ``mach_source: none``, there is no Mach
    prior (the nose tap's stagnation Mach is only the starting point: its
    pressure is already in the fit, and as a prior it would count twice).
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


def radar_fix_sigma(doc: dict[str, Any]) -> float:
    """One radar fix's Mach sigma under the prior file ``doc`` (its ``mach_sigma``, or the
    default when it has none or turns the prior off)."""
    value = doc.get("mach_sigma")
    default = DEFAULT_LOCAL_PRIOR["mach_sigma"]
    assert default is not None
    return float(default if value is None else value)


__all__ = [
    "DEFAULT_LOCAL_PRIOR",
    "MACH_SOURCES",
    "NOSE_REFUSED",
    "PRIOR_KEYS",
    "TAP_PRIOR_KEYS",
    "apply_transducer_prior",
    "build_prior",
    "radar_fix_sigma",
    "read_prior_file",
]
