"""One campaign run: simulate the shot of a :class:`RunSpec`, run the estimators, score them.

:func:`execute_run` is what a dask worker executes. It returns a plain,
JSON-ready record (the run file of :mod:`cevkf.campaign.store`): the spec, one
row of scores per estimator, the per-epoch NEES and NIS the summary pools over
runs, where and how long it ran. An estimator that fails on the shot (does not
converge, a singular system, a bad input) gives a row with its status and no
numbers; the run itself still succeeds. Only a bug raises.

``CEVKF_CAMPAIGN_TRACE=FILE`` in a worker's environment makes every execution
append one line ``seed pid`` to FILE (``O_APPEND``, one ``write``): a record of
what the workers ran, independent of the client (the restart test uses it).
"""

from __future__ import annotations

import os
import socket
import time
import warnings
from typing import Any

import numpy as np

from cevkf.campaign.plan import RunSpec
from cevkf.core.types import FloatArray
from cevkf.errors import CevkfError
from cevkf.pipeline.evaluation.scoring import EstimatorScore
from cevkf.pipeline.quality.metrics import chi2_ppf

RUN_FORMAT = 1
TRACE_ENV = "CEVKF_CAMPAIGN_TRACE"

# The columns of a row besides the estimator's name and status (units in the names).
SCORE_COLUMNS = (
    "rms_mach",
    "rms_alpha_deg",
    "rms_beta_deg",
    "cover1_mach",
    "cover1_alpha",
    "cover1_beta",
    "cover3_mach",
    "cover3_alpha",
    "cover3_beta",
    "nees_mean",
    "nees_in99",
    "cal_nees",
    "cal_dof",
    "nis_per_dof",
    "epochs",
    "time_s",
)


def _trace(spec: RunSpec) -> None:
    path = os.environ.get(TRACE_ENV)
    if not path:
        return
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, f"{spec.seed} {os.getpid()}\n".encode())
    finally:
        os.close(fd)


def score_row(name: str, score: EstimatorScore, time_s: float) -> dict[str, Any]:
    """The table row of one estimator's :class:`EstimatorScore` (angles in degrees).

    ``nees_in99`` is the fraction of epochs whose NEES is within the chi-square
    (3 dof) 99 % quantile; ``nis_per_dof`` the filter's NIS summed over the shot
    over its degrees of freedom (NaN for the others).
    """
    f = score.flight
    deg = np.degrees
    nis = float("nan")
    if score.nis is not None and score.nis_dof is not None and np.sum(score.nis_dof) > 0:
        nis = float(np.sum(score.nis) / np.sum(score.nis_dof))
    lim = float(chi2_ppf(0.99, 3))
    return {
        "estimator": name,
        "status": "ok",
        "rms_mach": float(f.rms[0]),
        "rms_alpha_deg": float(deg(f.rms[1])),
        "rms_beta_deg": float(deg(f.rms[2])),
        "cover1_mach": float(f.within_1sigma[0]),
        "cover1_alpha": float(f.within_1sigma[1]),
        "cover1_beta": float(f.within_1sigma[2]),
        "cover3_mach": float(f.within_3sigma[0]),
        "cover3_alpha": float(f.within_3sigma[1]),
        "cover3_beta": float(f.within_3sigma[2]),
        "nees_mean": f.mean_nees,
        "nees_in99": float(np.mean(f.nees <= lim)),
        "cal_nees": float(score.calibration_nees),
        "cal_dof": int(score.calibration_dof),
        "nis_per_dof": nis,
        "epochs": int(f.nees.shape[0]),
        "time_s": float(time_s),
    }


def failed_row(name: str, exc: BaseException, time_s: float) -> dict[str, Any]:
    """The row of an estimator that failed on the shot: its status, no numbers."""
    row: dict[str, Any] = {c: float("nan") for c in SCORE_COLUMNS}
    row.update(estimator=name, status=f"failed: {type(exc).__name__}: {exc}", time_s=time_s)
    row["epochs"] = 0
    row["cal_dof"] = 0
    return row


def _floats(a: FloatArray | None) -> list[float]:
    return [] if a is None else [float(v) for v in np.asarray(a, dtype=float)]


def execute_run(spec: RunSpec) -> dict[str, Any]:
    """Simulate, estimate and score one run (see the module docstring).

    Parameters
    ----------
    spec : RunSpec
        The run (:func:`cevkf.campaign.plan.plan_run`).

    Returns
    -------
    dict
        ``format``, ``spec`` (``RunSpec.to_dict``), ``rows`` (one per estimator,
        :data:`SCORE_COLUMNS`), ``epochs`` (per estimator: ``nees``; the filter also
        ``nis`` and ``nis_dof``), ``worker`` (host, pid) and ``timing`` (s).
    """
    from cevkf.estimators.batch import EstimationWarning
    from cevkf.layouts import load_layout
    from cevkf.pipeline.evaluation.scoring import score_batch, score_filter, score_smoother
    from cevkf.pipeline.models.model_error import ModelErrorOptions
    from cevkf.pipeline.offline.batch_job import run_batch
    from cevkf.pipeline.offline.smooth_job import run_smooth
    from cevkf.sim.simulate import simulate_shot

    _trace(spec)
    t_start = time.time()
    t0 = time.perf_counter()
    shot = simulate_shot(
        load_layout(spec.layout), spec.sim_config(), spec.seed, pressure_truth=spec.truth
    ).shot
    t_sim = time.perf_counter() - t0
    opt = ModelErrorOptions(calibrate=spec.model_cal, consider=spec.consider,
                            shapes=spec.model_shapes)  # fmt: skip
    rows: list[dict[str, Any]] = []
    epochs: dict[str, dict[str, list[float]]] = {}
    failures = (CevkfError, np.linalg.LinAlgError, ValueError)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EstimationWarning)
        if "batch" in spec.estimators:
            t0 = time.perf_counter()
            try:
                sc = score_batch(run_batch(shot, model_error=opt), shot)
            except failures as exc:
                rows.append(failed_row("batch", exc, time.perf_counter() - t0))
            else:
                rows.append(score_row("batch", sc, time.perf_counter() - t0))
                epochs["batch"] = {"nees": _floats(sc.flight.nees)}
        wanted = [e for e in ("filter", "smoother") if e in spec.estimators]
        if wanted:
            t0 = time.perf_counter()
            try:
                run = run_smooth(shot, method=spec.method, model_error=opt)
            except failures as exc:
                dt = time.perf_counter() - t0
                rows += [failed_row(e, exc, dt) for e in wanted]
            else:
                dt = time.perf_counter() - t0
                if "filter" in wanted:
                    sf = score_filter(run, shot)
                    rows.append(score_row("filter", sf, float(run.filtered.timing_s)))
                    epochs["filter"] = {"nees": _floats(sf.flight.nees),
                                        "nis": _floats(sf.nis),
                                        "nis_dof": _floats(sf.nis_dof)}  # fmt: skip
                if "smoother" in wanted:
                    ss = score_smoother(run, shot)
                    rows.append(score_row("smoother", ss, dt))
                    epochs["smoother"] = {"nees": _floats(ss.flight.nees)}
    return {
        "format": RUN_FORMAT,
        "spec": spec.to_dict(),
        "rows": rows,
        "epochs": epochs,
        "worker": {"host": socket.gethostname(), "pid": os.getpid()},
        "timing": {
            "started_unix_s": t_start,
            "simulate_s": t_sim,
            "total_s": time.time() - t_start,
        },
    }


__all__ = ["RUN_FORMAT", "SCORE_COLUMNS", "TRACE_ENV", "execute_run", "failed_row", "score_row"]
