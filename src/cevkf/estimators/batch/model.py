"""The pressure model at a batch iterate: predictions, their linearisation and the cost."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cevkf.core.types import FloatArray
from cevkf.estimators.batch.types import PressureData, Prior
from cevkf.pressure import EpsilonCorrectedModel, PressureModel, tap_pressures

MACH_MIN = 0.05


# Rounding of the cost: sum of w |r| dh with dh ~ this many ulp of the predicted pressure
# (both the current and the trial point carry it).
COST_ROUNDING_ULPS = 32.0


@dataclass(frozen=True)
class _Linearisation:
    h: FloatArray  # (N, n) predicted measurement
    p: FloatArray  # (N, n) model pressure (dh/ds)
    b: FloatArray  # (N, n, 3) dh/dx
    e: FloatArray | None = None  # (N, n, m) dh/dtheta of the model parameters


def _model_at(
    model: PressureModel,
    p_inf_pa: FloatArray,
    x: FloatArray,
    g: FloatArray,
    with_theta: bool = False,
) -> _Linearisation:
    """Predicted measurements ``s P + b``, ``P`` and ``dh/dx`` at the instants' ``x`` (M, 3).

    ``with_theta`` (an :class:`~cevkf.pressure.EpsilonCorrectedModel`): also
    ``dh/dtheta = s dP/dtheta``.
    """
    n = g.shape[0] // 2
    s, bias = g[:n], g[n:]
    tp = tap_pressures(model, x[:, 0], x[:, 1], x[:, 2], p_inf_pa)
    jac = tp.jacobian()
    jac *= s[None, :, None]
    e = None
    if with_theta:
        assert isinstance(model, EpsilonCorrectedModel)
        q = 0.5 * model.gamma * np.asarray(p_inf_pa, dtype=float) * x[:, 0] ** 2
        e = model.cp_theta(x[:, 0], x[:, 1], x[:, 2])
        e *= (q[:, None] * s[None, :])[..., None]
    return _Linearisation(s * tp.p_pa + bias, tp.p_pa, jac, e)


def _linearise(
    model: PressureModel,
    data: PressureData,
    x: FloatArray,
    g: FloatArray,
    with_theta: bool = False,
) -> _Linearisation:
    return _model_at(model, data.p_inf_pa, x, g, with_theta)


def _cost(
    r: FloatArray,
    w: FloatArray,
    x: FloatArray,
    g: FloatArray,
    prior: Prior | None,
    x_info: FloatArray | None,
    g_info: FloatArray | None,
) -> FloatArray:
    """Per-instant cost (N,) plus the global prior term spread evenly."""
    c = np.sum(w * r * r, axis=1)
    if prior is not None and x_info is not None:
        dx = x - prior.x_mean
        c = c + np.sum(x_info * dx * dx, axis=1)
    if prior is not None and g_info is not None:
        dg = g - prior.g_mean
        quad = dg @ g_info @ dg if g_info.ndim == 2 else np.sum(g_info * dg * dg)
        c = c + float(quad) / max(c.shape[0], 1)
    out: FloatArray = c
    return out
