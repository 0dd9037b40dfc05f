"""The campaign's table (one row per run and estimator) and its aggregates.

Aggregates per pressure truth and estimator (and over every truth), computed
with the functions the consistency tools use (:mod:`cevkf.pipeline.quality.metrics`):

- ``rms_*``: RMS error over every epoch of every run (:func:`pooled_rms`);
- ``cover1_*``, ``cover3_*``: fraction of epochs with the truth within 1 and 3
  reported sigmas, averaged over runs (nominal 0.683 and 0.997);
- ``nees_mean``: time average of the run-averaged NEES of (M, alpha, beta), 3
  when consistent; ``nees_band``: fraction of epochs whose run average lies in
  its 95 % chi-square band with 3R degrees of freedom (Bar-Shalom et al. 2001,
  s.5.4), cut to the shortest run; the same for the filter's ``nis_per_dof`` and
  ``nis_band`` (the NIS over its degrees of freedom, 1 when consistent);
- ``cal_nees``: mean calibration NEES (2n when consistent) with its 95 % band.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from cevkf.campaign.plan import VARIABLES
from cevkf.campaign.shot_run import SCORE_COLUMNS
from cevkf.pipeline.quality.metrics import PooledChi2, pooled_chi2, pooled_rms

SPEC_COLUMNS = ("run", "seed", "truth")
ALL_TRUTHS = "all"


def results_table(records: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per run and estimator, ordered by run: the spec, the draws, the scores,
    the simulation time and the worker."""
    rows = []
    for rec in sorted(records, key=lambda r: int(r["spec"]["index"])):
        spec = rec["spec"]
        base: dict[str, Any] = {"run": int(spec["index"]), "seed": int(spec["seed"]),
                                "truth": spec["truth"]}  # fmt: skip
        for name in VARIABLES:
            base[name] = spec["draws"].get(name, float("nan"))
        for row in rec["rows"]:
            rows.append({**base, **row, "simulate_s": rec["timing"]["simulate_s"],
                         "worker_pid": rec["worker"]["pid"]})  # fmt: skip
    cols = [*SPEC_COLUMNS, *VARIABLES, "estimator", "status", *SCORE_COLUMNS, "simulate_s",
            "worker_pid"]  # fmt: skip
    return pd.DataFrame(rows, columns=cols)


def epoch_arrays(
    records: list[dict[str, Any]], truth: str, estimator: str
) -> dict[str, list[np.ndarray]]:
    """The per-epoch arrays (``nees``, and for the filter ``nis``, ``nis_dof``) of the runs
    of ``truth`` (or every run: :data:`ALL_TRUTHS`) for ``estimator``."""
    out: dict[str, list[np.ndarray]] = {}
    for rec in records:
        if truth != ALL_TRUTHS and rec["spec"]["truth"] != truth:
            continue
        arrays = rec["epochs"].get(estimator)
        if not arrays:
            continue
        for key, values in arrays.items():
            out.setdefault(key, []).append(np.asarray(values, dtype=float))
    return out


def _pool(arrays: list[np.ndarray], dof: list[np.ndarray] | float) -> PooledChi2 | None:
    if not arrays:
        return None
    k = min(a.shape[0] for a in arrays)
    if k == 0:
        return None
    stat = np.array([a[:k] for a in arrays])
    d = dof if isinstance(dof, float) else np.array([x[:k] for x in dof])
    return pooled_chi2(stat, d)


def group_summary(
    table: pd.DataFrame, records: list[dict[str, Any]], truth: str, estimator: str
) -> dict[str, Any]:
    """The aggregates (module docstring) of one truth (or :data:`ALL_TRUTHS`) and estimator."""
    sel = table[(table["estimator"] == estimator) & (table["status"] == "ok")]
    if truth != ALL_TRUTHS:
        sel = sel[sel["truth"] == truth]
    n_all = int(
        ((table["estimator"] == estimator) & ((table["truth"] == truth) | (truth == ALL_TRUTHS)))
        .to_numpy()
        .sum()
    )
    out: dict[str, Any] = {"truth": truth, "estimator": estimator, "runs": int(sel.shape[0]),
                           "failed": n_all - int(sel.shape[0])}  # fmt: skip
    for q in ("mach", "alpha_deg", "beta_deg"):
        out[f"rms_{q}"] = float(pooled_rms(sel[f"rms_{q}"].to_numpy())) if len(sel) else np.nan
    for q in ("cover1_mach", "cover1_alpha", "cover1_beta", "cover3_mach", "cover3_alpha",
              "cover3_beta", "nees_in99"):  # fmt: skip
        out[q] = float(sel[q].mean()) if len(sel) else np.nan
    arrays = epoch_arrays(records, truth, estimator)
    nees = _pool(arrays.get("nees", []), 3.0)
    out["nees_mean"] = 3.0 * nees.mean_ratio if nees else np.nan
    out["nees_band"] = nees.inside if nees else np.nan
    out["nees_band_95"] = [3.0 * float(nees.lo[0]), 3.0 * float(nees.hi[0])] if nees else None
    nis = _pool(arrays.get("nis", []), arrays.get("nis_dof", []))
    out["nis_per_dof"] = nis.mean_ratio if nis else np.nan
    out["nis_band"] = nis.inside if nis else np.nan
    cal = sel["cal_nees"].to_numpy(dtype=float)
    dof = float(sel["cal_dof"].iloc[0]) if len(sel) else np.nan
    out["cal_dof"] = dof
    out["cal_nees"] = float(np.mean(cal)) if len(sel) else np.nan
    if len(sel):
        p = pooled_chi2(cal[:, None], dof)
        out["cal_nees_band_95"] = [dof * float(p.lo[0]), dof * float(p.hi[0])]
    else:
        out["cal_nees_band_95"] = None
    out["time_s_median"] = float(sel["time_s"].median()) if len(sel) else np.nan
    return out


def campaign_summary(table: pd.DataFrame, records: list[dict[str, Any]]) -> pd.DataFrame:
    """:func:`group_summary` of every (truth, estimator), then every estimator over all truths."""
    truths = list(dict.fromkeys(table["truth"]))
    estimators = list(dict.fromkeys(table["estimator"]))
    groups = [(t, e) for t in truths for e in estimators]
    if len(truths) > 1:
        groups += [(ALL_TRUTHS, e) for e in estimators]
    return pd.DataFrame([group_summary(table, records, t, e) for t, e in groups])


__all__ = ["ALL_TRUTHS", "campaign_summary", "epoch_arrays", "group_summary", "results_table"]
