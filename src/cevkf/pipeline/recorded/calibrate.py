"""Transducer calibration from static records (thesis §4.2), written as an estimator prior.

A **record** is a CSV table (``#`` lines are comments): ``t_s`` (s, increasing),
``p_ref_pa`` (the vessel's reference gauge, Pa, the same absolute scale as the
shot's pressures) and one ``<name>_pa`` column per transducer. Several
records (before and after potting, say) are fitted together. Per transducer
(:func:`cevkf.core.calibration.fit_transducer`): the best-fit straight line
through the plateau means with its least-squares uncertainty, the white
noise, the quantisation step and the peak non-linearity over the calibrated
range.

The output is a prior file (``docs/batch.md``) that ``cevkf batch`` and
``cevkf smooth`` read with ``--prior``: per tap ``scale, scale_sigma, bias_pa,
bias_sigma_pa`` (the a priori mean and covariance of the calibration states;
``scale_allowance`` and ``bias_allowance_pa`` are added in quadrature for
what may change between the calibration and the shot, e.g. the thermal zero
shift), ``noise_sigma_pa`` (white plus quantisation, the shot format's
measure) and ``static_error_pa`` (the measured non-linearity), and a
``calibration`` section with the details.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cevkf.core.calibration import TransducerFit, fit_transducer, plateaus
from cevkf.core.types import FloatArray
from cevkf.errors import InputError

NON_TAPS = ("blind",)


@dataclass(frozen=True)
class Record:
    """One static calibration record."""

    path: Path
    t_s: FloatArray
    p_ref_pa: FloatArray
    readings_pa: dict[str, FloatArray]
    spans: list[tuple[int, int]]


def read_record(path: str | Path, window_s: float = 0.5, min_plateau_s: float = 1.0) -> Record:
    """Read and check a record; find its plateaus.

    Raises
    ------
    InputError
        Unreadable file, missing ``t_s`` or ``p_ref_pa``, no transducer column,
        a non-numeric value (naming column and row), unsorted time, or fewer than
        three plateaus.
    """
    p = Path(path)
    try:
        df = pd.read_csv(p, comment="#")
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the calibration record: {exc}", path=p) from None
    for col in ("t_s", "p_ref_pa"):
        if col not in df.columns:
            raise InputError("missing column", path=p, column=col)
    names = [c[:-3] for c in df.columns if c.endswith("_pa") and c != "p_ref_pa"]
    if not names:
        raise InputError("no transducer column (<name>_pa)", path=p)
    arrays: dict[str, FloatArray] = {}
    for col in ["t_s", "p_ref_pa", *(f"{n}_pa" for n in names)]:
        v = pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(v)
        if bad.any():
            raise InputError(
                "not a number", path=p, column=col, row=int(np.flatnonzero(bad)[0]) + 2
            )
        arrays[col] = v
    t = arrays["t_s"]
    if t.shape[0] < 10 or not np.all(np.diff(t) > 0):
        raise InputError(
            "time must increase strictly (and hold 10 rows at least)", path=p, column="t_s"
        )
    spans = plateaus(t, arrays["p_ref_pa"], window_s, min_plateau_s)
    if len(spans) < 3:
        raise InputError(
            f"found {len(spans)} settled plateaus of p_ref_pa, need at least three", path=p
        )
    return Record(p, t, arrays["p_ref_pa"], {n: arrays[f"{n}_pa"] for n in names}, spans)


def fit_records(records: list[Record], degree: int = 3) -> dict[str, TransducerFit]:
    """Every transducer's fit over the plateaus of all records that have it."""
    names = sorted({n for r in records for n in r.readings_pa})
    out: dict[str, TransducerFit] = {}
    for name in names:
        recs = [r for r in records if name in r.readings_pa]
        t_parts, p_parts, y_parts, spans = [], [], [], []
        offset = 0
        for r in recs:
            t_parts.append(r.t_s)
            p_parts.append(r.p_ref_pa)
            y_parts.append(r.readings_pa[name])
            spans += [(a + offset, b + offset) for a, b in r.spans]
            offset += r.t_s.shape[0]
        try:
            out[name] = fit_transducer(
                np.concatenate(t_parts),
                np.concatenate(p_parts),
                np.concatenate(y_parts),
                spans,
                degree,
            )
        except ValueError as exc:
            raise InputError(str(exc), path=recs[0].path, column=f"{name}_pa") from None
    return out


def prior_document(
    fits: dict[str, TransducerFit],
    records: list[Record],
    *,
    taps: list[str] | None = None,
    degree: int = 3,
    scale_allowance: float = 0.0,
    bias_allowance_pa: float = 0.0,
) -> dict[str, Any]:
    """The prior file: ``taps`` for the estimators, ``calibration`` for the record."""
    chosen = taps if taps is not None else [n for n in fits if n not in NON_TAPS]
    for t in chosen:
        if t not in fits:
            raise InputError(f"no transducer {t!r} in the records", field="--taps")
    entries = {}
    for name in chosen:
        f = fits[name]
        # The line a shot sees over its own pressure range is not the calibration's: a
        # curve of peak deviation E moves a local line's level by up to E and its slope by
        # up to about 2 E over the calibrated range.
        span = float(np.ptp(f.plateau_p_pa))
        s_nl = 2.0 * f.nonlinearity_pa / span if span > 0 else 0.0
        entries[name] = {
            "scale": f.scale,
            "scale_sigma": float(np.sqrt(f.scale_sigma**2 + s_nl**2 + scale_allowance**2)),
            "bias_pa": f.bias_pa,
            "bias_sigma_pa": float(
                np.sqrt(f.bias_sigma_pa**2 + f.nonlinearity_pa**2 + bias_allowance_pa**2)
            ),
            "noise_sigma_pa": f.noise_sigma_pa,
            "static_error_pa": f.nonlinearity_pa,
        }
    details = {
        name: {
            "scale": f.scale,
            "scale_sigma_fit": f.scale_sigma,
            "bias_pa": f.bias_pa,
            "bias_sigma_fit_pa": f.bias_sigma_pa,
            "white_sigma_pa": f.white_sigma_pa,
            "lsb_pa": f.lsb_pa,
            "noise_sigma_pa": f.noise_sigma_pa,
            "nonlinearity_pa": f.nonlinearity_pa,
            "residual_rms_pa": f.residual_rms_pa,
            "plateaus": int(f.plateau_p_pa.shape[0]),
            "plateau_p_pa": [float(x) for x in f.plateau_p_pa],
            "plateau_reading_pa": [float(x) for x in f.plateau_reading_pa],
        }
        for name, f in fits.items()
    }
    rates = [float(1.0 / np.median(np.diff(r.t_s))) for r in records]
    return {
        "taps": entries,
        "calibration": {
            "records": [str(r.path) for r in records],
            "record_rate_hz": rates,
            "polynomial_degree": degree,
            "scale_allowance": scale_allowance,
            "bias_allowance_pa": bias_allowance_pa,
            "range_pa": [
                float(min(np.min(r.p_ref_pa) for r in records)),
                float(max(np.max(r.p_ref_pa) for r in records)),
            ],
            "transducers": details,
        },
    }
