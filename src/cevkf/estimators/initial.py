"""The sequential estimators' state before the first epoch: each epoch's own fit of
its flight condition and the initial mean and covariance built on it.
"""

from __future__ import annotations

import numpy as np

from cevkf.core.flow import mach_from_stagnation_ratio
from cevkf.core.kinematics import velocity_from_flight
from cevkf.core.types import FloatArray
from cevkf.errors import CevkfError
from cevkf.estimators.batch import Prior
from cevkf.estimators.filtermodel import (
    FilterModel,
)
from cevkf.estimators.startfit import START_ANGLES, fit_starts
from cevkf.estimators.statespace import (
    KIND_NCR,
    KIND_RESET,
)
from cevkf.estimators.stream import SampleStream


def fit_epoch(
    model: FilterModel, stream: SampleStream, k: int, g_mean: FloatArray
) -> tuple[float, float, float]:
    """Least-squares (M, alpha, beta) of one epoch's samples with the calibration at ``g_mean``.

    Several starts (the nose tap's stagnation Mach; total angle of attack 0-30
    deg in eight wind directions), each fitted by a compiled
    Levenberg-Marquardt (:func:`cevkf.estimators.startfit.fit_starts`), and
    the best fit kept: the pressure model is not convex in the flow angles.
    """
    n = model.state.n_taps
    sl = slice(int(stream.first[k]), int(stream.first[k + 1]))
    ok = stream.ok[sl]
    taps = stream.tap[sl][ok]
    if np.unique(taps).shape[0] < 3:
        raise CevkfError(
            f"epoch {k} (t = {stream.epoch_t_s[k]:.6f} s) has fewer than 3 usable taps: "
            "cannot start the filter there"
        )
    y = (stream.p_pa[sl][ok] - g_mean[n + taps]) / g_mean[taps]
    sig = np.asarray(model.noise_sigma_pa)[taps]
    pinf = float(stream.p_inf_pa[k])
    cone = model.pressure.layout.cone_rad[taps]
    nose = int(np.argmin(cone))
    m0 = float(mach_from_stagnation_ratio(np.array([max(y[nose] / pinf, 1.0 + 1e-9)]))[0])

    # All starts at once: Levenberg-Marquardt vectorised over them.
    z0 = np.column_stack([np.full(START_ANGLES.shape[0], max(m0, 0.1)), START_ANGLES])
    pm = model.pressure
    phi = pm.layout.clock_rad
    z, cost = fit_starts(
        z0,
        pm.splines.knots,
        pm.splines.poly,
        np.cos(phi),
        np.sin(phi),
        float(pm.gamma),
        np.ascontiguousarray(taps, dtype=np.int64),
        np.ascontiguousarray(y, dtype=float),
        np.ascontiguousarray(sig, dtype=float),
        pinf,
    )
    best = int(np.argmin(cost))
    # The canonical pair of the wind direction (a far start can end on an alias).
    ca, sa, cb, sb = np.cos(z[best, 1]), np.sin(z[best, 1]), np.cos(z[best, 2]), np.sin(z[best, 2])
    return float(z[best, 0]), float(np.arctan2(sa * cb, ca * cb)), float(np.arcsin(sb))


def initial_prior(
    model: FilterModel, stream: SampleStream, prior: Prior
) -> tuple[FloatArray, FloatArray]:
    """Mean and covariance of the state at the first epoch, before its data.

    Calibration: the prior's ``g_mean, g_sigma``. Pressure-model parameters:
    zero with ``eps_sigma`` and ``kappa_sigma``. Flight parameters: the
    ``reset`` model takes the prior of epoch 0 as it is (it must be finite);
    the others start at the first epoch's own least-squares fit with the wide
    ``start_sigma`` (a linearisation point: the data then decide), rates at
    zero. IMU-aided: velocity from (M, alpha, beta), gravity of known
    magnitude at its known angle to the velocity when radar gives the flight
    path (else in any direction), IMU errors zero with the ``imu_prior`` sigmas.
    """
    st = model.state
    n, lead = st.n, st.lead
    x0 = np.zeros(n)
    p0 = np.zeros((n, n))
    cal = st.cal
    x0[cal:] = prior.g_mean
    p0[cal:, cal:] = prior.g_covariance()
    for kb in range(st.n_eps):
        p0[lead + kb, lead + kb] = model.eps_sigma**2
    if st.kappa:
        p0[lead + st.n_eps, lead + st.n_eps] = model.kappa_sigma**2
    for kb in range(st.shape_start, st.shape_start + st.n_shape_terms):
        p0[kb, kb] = model.shape_sigma**2
    xs = np.broadcast_to(np.asarray(prior.x_sigma, dtype=float), (stream.n_epochs, 3))
    if st.kind == KIND_RESET:
        if not np.all(np.isfinite(xs[0])):
            raise ValueError("the reset model needs a finite a priori sigma on M, alpha and beta")
        x0[:3] = prior.x_mean[0]
        p0[:3, :3] = np.diag(xs[0] ** 2)
        return x0, p0
    m, a, b = fit_epoch(model, stream, 0, np.asarray(prior.g_mean, dtype=float))
    var = np.asarray(model.start_sigma, dtype=float) ** 2
    if st.kind == KIND_NCR:
        x0[:3] = (m, a, b)
        p0[:3, :3] = np.diag(var)
        p0[3:6, 3:6] = np.diag(np.asarray(model.start_rate_sigma, dtype=float) ** 2)
        return x0, p0
    sound = float(stream.sound_speed_m_s[0])
    v = velocity_from_flight(m, a, b, sound)
    # d v / d (M, alpha, beta)
    speed = m * sound
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    tj = np.array(
        [
            [sound * ca * cb, -speed * sa * cb, -speed * ca * sb],
            [sound * sb, 0.0, speed * cb],
            [sound * sa * cb, speed * ca * cb, -speed * sa * sb],
        ]
    )
    x0[:3] = v
    p0[:3, :3] = tj @ np.diag(var) @ tj.T
    ip = model.imu_prior
    gmag = ip.gravity_m_s2
    vhat = v / np.linalg.norm(v)
    if ip.sin_flight_path is None:
        p0[3:6, 3:6] = np.eye(3) * gmag**2 / 3.0
    else:
        par = -gmag * float(ip.sin_flight_path)
        perp_var = max(gmag**2 - par**2, 0.0) / 2.0
        x0[3:6] = par * vhat
        along = np.outer(vhat, vhat)
        # A small spread along the velocity: the angle of attack is not exact.
        p0[3:6, 3:6] = perp_var * (np.eye(3) - along) + (0.05 * gmag) ** 2 * along
    p0[6:9, 6:9] = np.eye(3) * ip.gyro_bias_sigma_rad_s**2
    p0[9:12, 9:12] = np.eye(3) * ip.accel_bias_sigma_m_s2**2
    if st.imu_scales:
        p0[12:15, 12:15] = np.eye(3) * ip.gyro_scale_sigma**2
        p0[15:18, 15:18] = np.eye(3) * ip.accel_scale_sigma**2
    return x0, p0
