"""Cramer-Rao bounds of (M, alpha, beta) for a tap layout along a flight envelope.

The same normal matrices as the batch estimator (thesis s.5.4): per instant the
Fisher information ``F_t = B_t^T W B_t``; with the calibration known the bound
is ``F_t^-1``. With every tap's scale and bias estimated jointly from the
whole record (a priori ``sigma_s``, ``sigma_b``) the bound is
``F_t^-1 + K_t Cov(g) K_t^T`` with ``Cov(g)`` the inverse of the reduced
(Schur-complement) matrix accumulated over all instants of the record.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cevkf.core.linalg import batched_cho_solve, batched_cholesky
from cevkf.core.types import FloatArray
from cevkf.estimators.batch import PressureData, arrow_step
from cevkf.estimators.batch.model import _linearise
from cevkf.pressure import PressureModel


@dataclass(frozen=True)
class LayoutBound:
    """One-sigma bounds (N, 3) in (1, rad, rad) along the envelope."""

    known_calibration: FloatArray
    joint_calibration: FloatArray


def layout_bound(
    model: PressureModel,
    mach: FloatArray,
    alpha_rad: FloatArray,
    beta_rad: FloatArray,
    p_inf_pa: FloatArray,
    *,
    instants_per_point: float,
    scale_sigma: float,
    bias_sigma_pa: float,
) -> LayoutBound:
    """Bounds for the model's layout at the envelope points.

    Parameters
    ----------
    model : PressureModel
        Layout and pressure model (noise from ``model.layout.noise_sigma_pa``).
    mach, alpha_rad, beta_rad, p_inf_pa : ndarray (N,)
        Envelope: flight conditions and ambient pressure.
    instants_per_point : float
        How many telemetry instants each envelope point stands for (record
        instants / N); it scales the information the record gives about the
        calibration, not the per-instant bound.
    scale_sigma, bias_sigma_pa : float
        A priori calibration uncertainty.
    """
    n_inst = mach.shape[0]
    n = model.layout.n_taps
    x = np.column_stack([mach, alpha_rad, beta_rad])
    g = np.concatenate([np.ones(n), np.zeros(n)])
    w = np.broadcast_to(1.0 / model.layout.noise_sigma_pa**2, (n_inst, n)).copy()
    data = PressureData(np.arange(n_inst, dtype=float), np.zeros((n_inst, n)), w, p_inf_pa)
    lin = _linearise(model, data, x, g)
    fisher = np.einsum("tik,ti,til->tkl", lin.b, w, lin.b)
    chol, ok = batched_cholesky(fisher)
    f_inv = batched_cho_solve(chol, np.broadcast_to(np.eye(3), (n_inst, 3, 3)).copy())
    f_inv[~ok] = np.inf
    known = np.sqrt(np.einsum("tkk->tk", f_inv))
    g_info = 1.0 / np.concatenate([np.full(n, scale_sigma), np.full(n, bias_sigma_pa)]) ** 2
    step = arrow_step(
        lin.p,
        lin.b,
        instants_per_point * w,
        np.zeros((n_inst, n)),
        x,
        g,
        np.zeros((n_inst, 3)),
        x,
        g_info,
        g,
        np.ones(2 * n, dtype=bool),
    )
    joint_cov = f_inv + np.einsum("tkj,jl,tml->tkm", step.gain, step.cov_g, step.gain)
    return LayoutBound(known, np.sqrt(np.einsum("tkk->tk", joint_cov)))
