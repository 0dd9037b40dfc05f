"""The streaming estimators' front: immutable model, initial prior, filter and smoother results.

``run_filter(model, stream, prior, method="ekf" | "ukf", engine="compiled" | "filterpy")``
returns a :class:`FilterResult`; ``run_smoother(model, stream, result)`` the
matching :class:`SmootherResult` (RTS for the EKF, the unscented RTS smoother
for the UKF); :func:`smooth` iterates the EKF smoother about its own
estimate (Gauss-Newton, the batch method's fixed point). :class:`Stepper`
drives the same compiled loop a block of epochs at a time for live use.

The a priori information is the batch method's :class:`~cevkf.estimators.batch.Prior`
(one row of flight-parameter means per epoch, calibration means and sigmas),
used the same way: calibration as the initial distribution of the tap states,
finite flight-parameter sigmas as per-epoch pseudo-measurements (the
``reset`` model instead restarts every epoch from them).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from cevkf.core.flow import mach_from_stagnation_ratio
from cevkf.core.kinematics import velocity_from_flight
from cevkf.core.linalg import unpack_upper
from cevkf.core.types import FloatArray
from cevkf.errors import EXIT_NOT_CONVERGED, CevkfError
from cevkf.estimators.batch import Prior
from cevkf.estimators.consider import Hold, condition_packed, condition_smoother_arrays
from cevkf.estimators.ekf import STATUS_GATED
from cevkf.estimators.filtermodel import (
    FilterModel,
    ForwardOutputs,
    ImuPrior,
    KernelInputs,
    ProcessNoise,
    kernel_inputs,
    kernel_tuple,
    output_tuple,
)
from cevkf.estimators.startfit import fit_starts
from cevkf.estimators.statespace import (
    KIND_IMU,
    KIND_NCR,
    KIND_RESET,
    StateLayout,
    flight_batch,
)
from cevkf.estimators.stream import SampleStream

METHODS = ("ekf", "ukf")
ENGINES = ("compiled", "filterpy")


class FilterDivergenceError(CevkfError):
    """The filter's state became non-finite or its covariance indefinite."""

    exit_code = EXIT_NOT_CONVERGED


@dataclass(frozen=True)
class FilterResult:
    """Causal estimates at every epoch.

    Attributes
    ----------
    method : str
        ``ekf`` or ``ukf``.
    engine : str
        ``compiled`` or ``filterpy``.
    state : StateLayout
        What the state vector holds.
    epoch_t_s : ndarray (K,)
    x : ndarray (K, n)
        Filtered means.
    p_packed : ndarray (K, n (n + 1) / 2)
        Filtered covariances, upper triangles.
    x_pred : ndarray (K, n)
        Predicted means (before each epoch's data).
    phi : ndarray (K, L, L), or (K, 0, 0) for the UKF
        EKF: transitions of the lead block into each epoch (zero at the first).
    q : ndarray (K, L, L)
        Process noise of the lead block into each epoch (zero at the first).
    sample_nis : ndarray (Ns,)
        Normalised innovation squared of every pressure sample (NaN if unusable).
    sample_status : ndarray of int8 (Ns,)
        0 used, 1 unusable (saturated, lost), 2 rejected by the NIS gate.
    epoch_nis : ndarray (K,)
        Sum of the NIS of the measurements used at each epoch (the epoch's
        innovation chi-square), with ``epoch_m`` (K,) their number.
    timing_s : float
    """

    method: str
    engine: str
    state: StateLayout
    epoch_t_s: FloatArray
    x: FloatArray
    p_packed: FloatArray
    x_pred: FloatArray
    phi: FloatArray
    q: FloatArray
    sample_nis: FloatArray
    sample_status: np.ndarray
    epoch_nis: FloatArray
    epoch_m: np.ndarray
    timing_s: float
    nominal: FloatArray | None = None

    def covariance(self, k: int) -> FloatArray:
        """Full filtered covariance at epoch ``k``."""
        n = self.state.n
        out = np.empty((n, n))
        unpack_upper(self.p_packed[k], out)
        return out

    def lead_covariances(self) -> FloatArray:
        """Lead blocks (K, L, L) of the filtered covariances."""
        lead, n = self.state.lead, self.state.n
        idx = np.array([[_packed_index(i, j, n) for j in range(lead)] for i in range(lead)])
        out: FloatArray = self.p_packed[:, idx]
        return out

    def calibration_covariance(self, k: int = -1) -> FloatArray:
        """Covariance of the tap scales and biases (2n, 2n) at epoch ``k``."""
        cal = self.state.cal
        return self.covariance(k)[cal:, cal:]


@dataclass(frozen=True)
class PassRecord:
    """One linearisation of the iterated smoother (``SmootherResult.history``).

    ``cost`` is the whole-trajectory cost (:mod:`cevkf.estimators.trajectory`) at the
    trajectory the pass started from and ``cost_after`` at the one it moved to,
    ``step_sigma`` the largest move of any state in its smoothed sigmas, ``step_length``
    the fraction of the Gauss-Newton step taken (1: the whole step; halved until the
    cost fell), ``gated`` the samples held out by the gate, ``regated`` whether the gated
    set was decided afresh before this pass.
    """

    cost: float
    cost_after: float
    step_sigma: float
    step_length: float
    gated: int
    regated: bool = False

    def as_dict(self) -> dict[str, float | int | bool]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class SmootherResult:
    """Smoothed estimates at every epoch.

    Attributes
    ----------
    x : ndarray (K, n)
        Smoothed means.
    p_head : ndarray (K, H, H)
        Leading blocks of the smoothed covariances: the lead states and the
        pressure-model states (``H = lead + n_model``).
    p_first, p_last : ndarray (n, n)
        Full smoothed covariances at the first and last epochs.
    iterations : int
        Linearisations (1: one filter-smoother pass).
    converged : bool
        Iterated smoother: the last pass moved every state by less than its
        tolerance in sigmas without raising the cost, on a gated set that the
        converged trajectory confirmed.
    timing_s : float
    history : tuple of PassRecord
        Iterated smoother: every pass's cost, step and line search.
    criterion : str
        Why the iteration stopped.
    """

    x: FloatArray
    p_head: FloatArray
    p_first: FloatArray
    p_last: FloatArray
    lead: int
    iterations: int = 1
    converged: bool = True
    timing_s: float = 0.0
    history: tuple[PassRecord, ...] = ()
    criterion: str = ""
    # Every epoch's full smoothed covariance, packed (K, n (n + 1) / 2), when kept.
    p_full: FloatArray | None = None

    @property
    def p_lead(self) -> FloatArray:
        """Lead blocks of the smoothed covariances (K, L, L) (a view)."""
        return self.p_head[:, : self.lead, : self.lead]

    def calibration_covariance(self, cal: int) -> FloatArray:
        """Smoothed covariance of the tap scales and biases (2n, 2n); ``cal``: ``state.cal``."""
        return self.p_first[cal:, cal:]


def hold_parameters(
    filt: FilterResult, sm: SmootherResult | None, hold: Hold
) -> tuple[FilterResult, SmootherResult | None]:
    """Filter and smoother results with model parameters held (:mod:`cevkf.estimators.consider`).

    The held run is what the estimators report had they been given the held
    values, with the held values' covariance carried as consider covariance.
    """
    if hold.index.shape[0] == 0:
        return filt, sm
    x, p = condition_packed(filt.x, filt.p_packed, hold)
    f2 = replace(filt, x=x, p_packed=p)
    if sm is None:
        return f2, None
    xs, ph, pf, pl = condition_smoother_arrays(sm.x, sm.p_head, sm.p_first, sm.p_last,
                                               filt.state, hold)  # fmt: skip
    return f2, replace(sm, x=xs, p_head=ph, p_first=pf, p_last=pl)


def _packed_index(i: int, j: int, n: int) -> int:
    if i > j:
        i, j = j, i
    return i * n - i * (i - 1) // 2 + (j - i)


@dataclass(frozen=True)
class FlightEstimate:
    """Mach, alpha, beta and their covariances at every epoch, from either result."""

    x: FloatArray  # (K, 3): Mach, rad, rad
    cov: FloatArray  # (K, 3, 3)

    @property
    def sigma(self) -> FloatArray:
        """One-sigma (K, 3)."""
        out: FloatArray = np.sqrt(np.maximum(np.einsum("kii->ki", self.cov), 0.0))
        return out


def flight_means(
    state: StateLayout, stream: SampleStream, x: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(M, alpha, beta) (K, 3) of states ``x`` (K, n) and their Jacobians (K, 3, lead)."""
    kk = x.shape[0]
    out = np.empty((kk, 3))
    jac = np.empty((kk, 3, state.lead))
    flight_batch(state.kind, np.ascontiguousarray(x[:, : state.lead]),
                 np.ascontiguousarray(stream.sound_speed_m_s[:kk], dtype=float),
                 state.imu_scales, out, jac)  # fmt: skip
    return out, jac


def flight_estimate(
    state: StateLayout, stream: SampleStream, x: FloatArray, p_lead: FloatArray
) -> FlightEstimate:
    """(M, alpha, beta) and covariance from lead-block means and covariances."""
    out, jac = flight_means(state, stream, x)
    cov = np.einsum("kil,klm,kjm->kij", jac, p_lead, jac, optimize=True)
    return FlightEstimate(out, cov)


# --- the initial distribution ------------------------------------------------------------------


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
    starts = [(0.0, 0.0)]
    for at_deg in (10.0, 20.0, 30.0):
        for cw_deg in range(0, 360, 45):
            at, cw = np.radians(at_deg), np.radians(cw_deg)
            starts.append(
                (float(np.arctan2(np.sin(at) * np.sin(cw), np.cos(at))),
                 float(np.arcsin(np.sin(at) * np.cos(cw))))
            )  # fmt: skip
    z0 = np.array([[max(m0, 0.1), a0, b0] for a0, b0 in starts])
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


# --- running the estimators ------------------------------------------------------------------


def _check_state(state: np.ndarray, ep_t: FloatArray, what: str) -> None:
    from cevkf.estimators.ekf import ERR_INDEFINITE, ERR_NONE

    code, k = int(state[1]), int(state[2])
    if code == ERR_NONE:
        return
    why = (
        "its covariance is not positive definite"
        if code == ERR_INDEFINITE
        else ("its state or covariance became non-finite")
    )
    raise FilterDivergenceError(f"{what} diverged at epoch {k} (t = {ep_t[k]:.6f} s): {why}")


def _forward(
    model: FilterModel,
    method: str,
    ki: KernelInputs,
    x: FloatArray,
    p: FloatArray,
    k0: int,
    k1: int,
    nominal: FloatArray | None,
    out: ForwardOutputs,
    state: np.ndarray,
) -> None:
    """One call of the compiled EKF or UKF loop over epochs ``k0 .. k1 - 1``, in place."""
    nom = np.zeros((0, model.state.n)) if nominal is None else np.ascontiguousarray(nominal)
    kernel: Any  # a numba dispatcher, called with the packed arguments
    if method == "ekf":
        from cevkf.estimators.ekf import ekf_run

        kernel = ekf_run
        kernel(k0, k1, x, p, kernel_tuple(ki), nom, output_tuple(out), state)
    else:
        from cevkf.estimators.ukf import ukf_run

        kernel = ukf_run
        kernel(k0, k1, x, p, kernel_tuple(ki), nom, model.ukf_alpha, model.ukf_beta,
               model.ukf_kappa, output_tuple(out), state)  # fmt: skip


def run_filter(
    model: FilterModel,
    stream: SampleStream,
    prior: Prior,
    *,
    method: str = "ekf",
    engine: str = "compiled",
    nominal: FloatArray | None = None,
    start: tuple[FloatArray, FloatArray] | None = None,
) -> FilterResult:
    """Run the EKF or UKF over the whole stream.

    Parameters
    ----------
    model, stream, prior
        The model, the samples and the batch method's a priori information.
    method : {"ekf", "ukf"}
    engine : {"compiled", "filterpy"}
        The production engine, or filterpy's filters driven through the same
        physics (slow; the reference).
    nominal : ndarray (K, n), optional
        EKF only: linearise about this trajectory instead of the running
        estimate (the iterated smoother).
    start : (x0, P0), optional
        Initial distribution at the first epoch before its data; by default
        :func:`initial_prior`.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}")
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}")
    t0 = time.perf_counter()
    ki = kernel_inputs(model, stream, prior)
    x0, p0 = start if start is not None else initial_prior(model, stream, prior)
    st = model.state
    out = ForwardOutputs.allocate(stream.n_epochs, st.n, st.lead, stream.n_samples, method)
    if engine == "filterpy":
        from cevkf.estimators.reference import filterpy_forward

        filterpy_forward(method, model, ki, x0, p0, out, nominal)
    else:
        state = np.zeros(4, dtype=np.int64)
        x = np.array(x0, dtype=float)
        p = np.array(p0, dtype=float)
        _forward(model, method, ki, x, p, 0, stream.n_epochs, nominal, out, state)
        _check_state(state, ki.ep_t, method.upper())
    return FilterResult(
        method,
        engine,
        st,
        stream.epoch_t_s,
        out.x,
        out.p,
        out.xpred,
        out.f,
        out.q,
        out.s_nis,
        out.s_status,
        out.ep_nis,
        out.ep_m,
        time.perf_counter() - t0,
        nominal,
    )


def run_smoother(
    model: FilterModel,
    stream: SampleStream,
    prior: Prior,
    filt: FilterResult,
    *,
    full: bool = False,
    linear: bool = False,
) -> SmootherResult:
    """RTS smoother for an EKF result, unscented RTS smoother for a UKF result.

    ``full``: also keep every epoch's full smoothed covariance (``p_full``).
    ``linear``: the result of a linear pass with stored transitions (an EKF
    pass, or an iterated unscented smoother's regression pass): the RTS smoother.
    """
    t0 = time.perf_counter()
    st = model.state
    kk, n, lead = stream.n_epochs, st.n, st.lead
    xs = np.zeros((kk, n))
    hd = lead + st.n_model
    ps_head = np.zeros((kk, hd, hd))
    p_first = np.zeros((n, n))
    p_last = np.zeros((n, n))
    ps_full = np.zeros((kk if full else 0, n * (n + 1) // 2))
    state = np.zeros(4, dtype=np.int64)
    if filt.method == "ekf" or linear:
        from cevkf.estimators.ekf import rts_run

        rts_run(
            lead,
            st.n_taps,
            filt.epoch_t_s,
            filt.x,
            filt.p_packed,
            filt.x_pred,
            filt.phi,
            filt.q,
            model.process.q_cal(),
            xs,
            ps_head,
            p_first,
            p_last,
            state,
            ps_full,
        )
    else:
        from cevkf.estimators.ukf import urts_run as _urts

        urts_run: Any = _urts

        ki = kernel_inputs(model, stream, prior)
        nom = np.zeros((0, st.n)) if filt.nominal is None else np.ascontiguousarray(filt.nominal)
        urts_run(
            kernel_tuple(ki),
            nom,
            model.ukf_alpha,
            model.ukf_beta,
            model.ukf_kappa,
            filt.x,
            filt.p_packed,
            xs,
            ps_head,
            p_first,
            p_last,
            state,
            ps_full,
        )
    _check_state(state, filt.epoch_t_s, "smoother")
    return SmootherResult(xs, ps_head, p_first, p_last, lead, timing_s=time.perf_counter() - t0,
                          p_full=ps_full if full else None)  # fmt: skip


# Re-decisions of the gated sample set on a converged trajectory (each followed by a new
# convergence) before the smoother settles for the last one.
MAX_REGATES = 2


def smooth(
    model: FilterModel,
    stream: SampleStream,
    prior: Prior,
    *,
    method: str = "ekf",
    engine: str = "compiled",
    iterations: int = 1,
    tol_sigma: float = 1e-3,
    nominal: FloatArray | None = None,
) -> tuple[FilterResult, SmootherResult]:
    """Filter and smooth; with ``iterations > 1`` (EKF) re-linearise about the smoothed estimate.

    The iterated EKF smoother is damped Gauss-Newton on the whole-trajectory problem
    (:mod:`cevkf.estimators.trajectory`): each pass solves the problem linearised
    about the current trajectory exactly (an EKF and RTS pass about it), and the step
    to its solution is halved until the problem's cost falls (a line search with a
    cost check). The samples the gate holds out are decided by the first pass and
    frozen, so that every pass minimises the same cost; once converged the gate is
    decided again on the converged trajectory and, if that changes the set, the
    iteration converges again (at most :data:`MAX_REGATES` times). It stops when a
    whole step moved no state by more than ``tol_sigma`` of its smoothed standard
    deviation and did not raise the cost. Its fixed point is the maximum a
    posteriori estimate of that problem.

    ``nominal`` (K, n): linearise the first pass about this trajectory instead of
    running the filter about its own estimate (a start from another solution).
    ``iterations`` counts the passes (linearisations), the first included.
    """
    t0 = time.perf_counter()
    start = initial_prior(model, stream, prior)
    unscented = method == "ukf"
    if nominal is None or unscented:
        filt = run_filter(model, stream, prior, method=method, engine=engine, start=start)
        sm = run_smoother(model, stream, prior, filt, full=unscented and iterations > 1)
    else:
        filt, sm = smooth_about(model, stream, prior, nominal, start, engine=engine)
    if iterations <= 1:
        return filt, replace(sm, timing_s=time.perf_counter() - t0)
    if unscented:
        filt, sm = _iterate_unscented(model, stream, prior, start, filt, sm, iterations, tol_sigma)
        return filt, replace(sm, timing_s=time.perf_counter() - t0, p_full=None)
    gated = filt.sample_status == STATUS_GATED
    gate_nis = filt.sample_nis
    history: list[PassRecord] = []
    x_bar = sm.x
    done = 1
    regates = 0
    converged = False
    criterion = "pass limit"
    settled: tuple[FilterResult, SmootherResult, np.ndarray, FloatArray] | None = None
    while True:
        filt, sm, x_bar, ok, why, used_passes = _converge(
            model, stream, prior, start, x_bar, gated, iterations - done, tol_sigma, engine,
            history, regated=regates > 0,
        )  # fmt: skip
        done += used_passes
        criterion = why
        if not ok:
            if settled is not None:
                # A new gated set that does not converge within the passes left: the last
                # converged solution stands, with its gated set.
                filt, sm, gated, gate_nis = settled
                converged = True
                criterion = f"converged; the re-decided gate ({why}) was not followed"
            break
        settled = (filt, sm, gated, gate_nis)
        if model.gate_nis <= 0.0 or regates >= MAX_REGATES or iterations - done < 2:
            converged = True
            break
        # Converged with this gated set: decide the gate afresh on the converged trajectory.
        new_gated, new_nis = regate(model, stream, prior, x_bar)
        if np.array_equal(new_gated, gated):
            converged = True
            break
        gated, gate_nis = new_gated, new_nis
        regates += 1
    status = filt.sample_status.copy()
    status[gated & stream.ok] = STATUS_GATED
    nis = np.where(gated, gate_nis, filt.sample_nis)
    filt = replace(filt, sample_status=status, sample_nis=nis)
    return filt, replace(
        sm, iterations=done, converged=converged, timing_s=time.perf_counter() - t0,
        history=tuple(history), criterion=criterion,
    )  # fmt: skip


def _iterate_unscented(
    model: FilterModel,
    stream: SampleStream,
    prior: Prior,
    start: tuple[FloatArray, FloatArray],
    filt: FilterResult,
    sm: SmootherResult,
    iterations: int,
    tol_sigma: float,
) -> tuple[FilterResult, SmootherResult]:
    """The unscented smoother iterated by posterior linearisation (:mod:`cevkf.estimators.ipls`).

    Each pass regresses the models over the previous pass's smoothed posterior and
    solves the linearised problem (a Kalman filter and RTS smoother); the samples
    the first pass's gate held out stay out. Stops when a pass's solution lies
    within ``tol_sigma`` of every state's sigma of the trajectory it was linearised
    about. A pass that moves the states more than the one before halves the part
    of its move the next linearisation takes (to 1/16): posterior linearisation
    has no cost to descend, and in a weakly determined direction successive
    regressions can over-correct each other.
    """
    from cevkf.estimators.ipls import slr_pass

    gated = filt.sample_status == STATUS_GATED
    gate_nis = filt.sample_nis
    frozen = replace(stream, ok=stream.ok & ~gated)
    ki = kernel_inputs(model, frozen, prior)
    st = model.state
    lead = st.lead
    history: list[PassRecord] = []
    done, converged, why = 1, False, "pass limit"
    last_step = np.inf
    x_lin = sm.x
    p_lin = sm.p_full
    damping = 1.0
    while done < iterations:
        assert p_lin is not None
        out = ForwardOutputs.allocate(frozen.n_epochs, st.n, lead, frozen.n_samples, "ekf")
        x = np.array(start[0], dtype=float)
        p = np.array(start[1], dtype=float)
        state = np.zeros(4, dtype=np.int64)
        slr_pass(kernel_tuple(ki), np.ascontiguousarray(x_lin), p_lin, x, p,
                 output_tuple(out), state)  # fmt: skip
        _check_state(state, ki.ep_t, "iterated UKF")
        filt = FilterResult("ukf", "compiled", st, frozen.epoch_t_s, out.x, out.p,
                            out.xpred, out.f, out.q, out.s_nis, out.s_status, out.ep_nis,
                            out.ep_m, 0.0)  # fmt: skip
        sm = run_smoother(model, frozen, prior, filt, full=True, linear=True)
        done += 1
        sig_lead = np.sqrt(np.maximum(np.einsum("kii->ki", sm.p_lead), 1e-300))
        sig_rest = np.sqrt(np.maximum(np.diag(sm.p_first)[lead:], 1e-300))
        d = sm.x - x_lin
        step = float(max(np.max(np.abs(d[:, :lead]) / sig_lead),
                         np.max(np.abs(d[0, lead:]) / sig_rest, initial=0.0)))  # fmt: skip
        if step > last_step and done > 2:
            # Not contracting (a weakly determined direction the regressions over-correct):
            # the next linearisation moves only part of the way.
            damping = max(damping / 2.0, 1.0 / 16.0)
        elif step < 0.5 * last_step:
            damping = min(2.0 * damping, 1.0)
        history.append(PassRecord(np.nan, np.nan, step, damping, int(gated.sum())))
        last_step = step
        if step <= tol_sigma:
            converged, why = True, "step below tolerance"
            break
        x_lin = x_lin + damping * d
        p_lin = sm.p_full
    status = filt.sample_status.copy()
    status[gated & stream.ok] = STATUS_GATED
    filt = replace(filt, sample_status=status, sample_nis=np.where(gated, gate_nis,
                                                                    filt.sample_nis))  # fmt: skip
    return filt, replace(sm, iterations=done, converged=converged, history=tuple(history),
                         criterion=why)  # fmt: skip


def regate(
    model: FilterModel, stream: SampleStream, prior: Prior, x: FloatArray
) -> tuple[np.ndarray, FloatArray]:
    """The samples the gate holds out on the smoothed trajectory ``x`` (K, n), and their
    statistics.

    A sample is held out when its residual from the smoothed trajectory exceeds
    ``sqrt(gate)`` times the larger of its noise sigma and its tap's own robust
    scatter (1.4826 times the median absolute residual of the tap's usable
    samples): a word that stands out of its tap's residuals, not a tap whose
    residuals all carry the pressure model's or the transducer's static error. The
    statistic is the squared residual over that scale squared.
    """
    from cevkf.estimators.ekf import sample_residuals
    from cevkf.estimators.filtermodel import measurement_tuple

    ki = kernel_inputs(model, stream, prior)
    res = np.empty(stream.n_samples)
    sample_residuals(ki.kind, ki.lead, ki.n_taps, ki.scales, measurement_tuple(ki), ki.ep_first,
                     ki.seg_t, ki.seg_u, np.ascontiguousarray(x), res)  # fmt: skip
    var = np.array(model.r_var, dtype=float)
    for j in range(model.state.n_taps):
        rj = res[(stream.tap == j) & stream.ok]
        if rj.size:
            mad = 1.4826 * float(np.median(np.abs(rj - np.median(rj))))
            var[j] = max(var[j], mad * mad)
    stat = np.where(stream.ok, res * res / var[stream.tap], np.nan)
    return stream.ok & (stat > model.gate_nis), stat


def trajectory_problem(
    model: FilterModel,
    stream: SampleStream,
    prior: Prior,
    start: tuple[FloatArray, FloatArray],
    used: np.ndarray,
    q: FloatArray,
) -> Any:
    """The whole-trajectory problem a pass solves: its samples ``used``, its process noise
    ``q`` (K, L, L) (a pass's ``FilterResult.q``), the filters' initial distribution."""
    from cevkf.estimators.trajectory import TrajectoryProblem

    return TrajectoryProblem(kernel_inputs(model, stream, prior), start[0], start[1],
                             np.asarray(used, dtype=bool), q)  # fmt: skip


def converged_problem(
    model: FilterModel, stream: SampleStream, prior: Prior, filt: FilterResult
) -> tuple[Any, FloatArray]:
    """The whole-trajectory problem a converged smoother's last pass ``filt`` solves, and
    the first (not iterated) filter-smoother pass's trajectory to start its solution from.

    The problem has the samples that pass used (its gating fixed, no gate of its own)
    and that pass's process noise.
    """
    from cevkf.estimators.ekf import STATUS_USED

    used = filt.sample_status == STATUS_USED
    start = initial_prior(model, stream, prior)
    frozen = replace(model, gate_nis=0.0)
    problem = trajectory_problem(frozen, replace(stream, ok=used), prior, start, used, filt.q)
    first = run_smoother(model, stream, prior, run_filter(model, stream, prior, start=start))
    return problem, first.x


def _converge(
    model: FilterModel,
    stream: SampleStream,
    prior: Prior,
    start: tuple[FloatArray, FloatArray],
    x_bar: FloatArray,
    gated: np.ndarray,
    budget: int,
    tol_sigma: float,
    engine: str,
    history: list[PassRecord],
    *,
    regated: bool,
) -> tuple[FilterResult, SmootherResult, FloatArray, bool, str, int]:
    """Damped Gauss-Newton passes with the gated set ``gated`` held out, from ``x_bar``.

    Returns the last pass's filter and smoother results, the trajectory reached,
    whether it converged, why it stopped, and the passes made.
    """
    from cevkf.core.linesearch import line_search
    from cevkf.estimators.trajectory import cost

    frozen_stream = replace(stream, ok=stream.ok & ~gated)
    frozen = replace(model, gate_nis=0.0)
    lead = model.state.lead
    filt: FilterResult | None = None
    sm: SmootherResult | None = None
    passes = 0
    why = "pass limit"
    ok = False
    for _ in range(max(budget, 0)):
        filt, sm = smooth_about(frozen, frozen_stream, prior, x_bar, start, engine=engine)
        passes += 1
        problem = trajectory_problem(frozen, frozen_stream, prior, start, frozen_stream.ok, filt.q)
        j0 = cost(problem, x_bar).total
        d = sm.x - x_bar

        def along(t: float, d: FloatArray = d, x0: FloatArray = x_bar, pr: Any = problem) -> float:
            return float(cost(pr, x0 + t * d).total)

        t, j1 = line_search(along, j0)
        sig_lead = np.sqrt(np.maximum(np.einsum("kii->ki", sm.p_lead), 1e-300))
        sig_rest = np.sqrt(np.maximum(np.diag(sm.p_first)[lead:], 1e-300))
        full = float(max(np.max(np.abs(d[:, :lead]) / sig_lead),
                         np.max(np.abs(d[0, lead:]) / sig_rest, initial=0.0)))  # fmt: skip
        if t == 0.0:
            history.append(PassRecord(j0, j0, 0.0, 0.0, int(gated.sum()), regated))
            # No fraction of the step lowers the cost: converged if the step was already
            # below the tolerance, a failed iteration otherwise.
            ok = full <= tol_sigma
            why = "cost at its minimum to rounding" if ok else "line search failed"
            break
        history.append(PassRecord(j0, j1, t * full, t, int(gated.sum()), regated and passes == 1))
        x_bar = x_bar + t * d
        if full <= tol_sigma:
            ok = True
            why = "step below tolerance"
            break
    if filt is None or sm is None:  # no pass left: the trajectory as it is
        filt, sm = smooth_about(frozen, frozen_stream, prior, x_bar, start, engine=engine)
        passes += 1
    return filt, sm, x_bar, ok, why, passes


def smooth_about(
    model: FilterModel,
    stream: SampleStream,
    prior: Prior,
    nominal: FloatArray,
    start: tuple[FloatArray, FloatArray],
    *,
    engine: str = "compiled",
) -> tuple[FilterResult, SmootherResult]:
    """One EKF and RTS pass linearised about the trajectory ``nominal`` (K, n).

    The step of the iterated smoother, and the linear map of the data it
    solves: two passes about the same ``nominal`` and ``start`` (from
    :func:`initial_prior`) on different data differ by exactly the linearised
    problem's response to the difference (the consider runs rely on it).
    """
    filt = run_filter(model, stream, prior, method="ekf", engine=engine, nominal=nominal,
                      start=start)  # fmt: skip
    return filt, run_smoother(model, stream, prior, filt)


@dataclass
class Stepper:
    """Drive the compiled EKF or UKF a block of epochs at a time (live replay).

    ``advance(k1)`` processes epochs up to ``k1`` (exclusive) of ``stream``,
    which may grow between calls as telemetry arrives; the state is carried
    in between. Create it with :meth:`start`.

    With ``reuse_outputs`` the arrays of the result are the stepper's own,
    overwritten by the next :meth:`advance` (copy what is kept): a block then
    allocates nothing, which spares a live run the cost of touching fresh
    memory for every block (a page fault per 4 KiB, more than the filter's
    own work on some machines). With ``lean`` the result has no predicted
    means, transitions or process noises (zero rows: no smoother can follow)
    and covariances only at the epochs :meth:`advance` is asked for (and the
    last one): :class:`~cevkf.estimators.filtermodel.ForwardOutputs`.
    """

    model: FilterModel
    method: str
    x: FloatArray
    p: FloatArray
    k: int = 0
    state: np.ndarray = field(default_factory=lambda: np.zeros(4, dtype=np.int64))
    reuse_outputs: bool = False
    lean: bool = False
    _out: ForwardOutputs | None = field(default=None, repr=False)

    @classmethod
    def start(
        cls,
        model: FilterModel,
        stream: SampleStream,
        prior: Prior,
        method: str = "ekf",
        *,
        reuse_outputs: bool = False,
        lean: bool = False,
    ) -> Stepper:
        """A stepper positioned before the first epoch."""
        x0, p0 = initial_prior(model, stream, prior)
        return cls(model, method, x0.copy(), p0.copy(), reuse_outputs=reuse_outputs, lean=lean)

    def _outputs(self, kk: int, ns: int) -> ForwardOutputs:
        """Outputs for ``kk`` epochs and ``ns`` samples: new, or the kept ones (cleared as
        :meth:`ForwardOutputs.allocate` leaves them) when they are large enough."""
        st = self.model.state
        if not self.reuse_outputs:
            return ForwardOutputs.allocate(kk, st.n, st.lead, ns, self.method, lean=self.lean)
        buf = self._out
        if buf is None or buf.x.shape[0] < kk or buf.s_nis.shape[0] < ns:
            k_cap = kk if buf is None else max(kk, buf.x.shape[0])
            s_cap = ns if buf is None else max(ns, buf.s_nis.shape[0])
            buf = self._out = ForwardOutputs.allocate(
                k_cap, st.n, st.lead, s_cap, self.method, lean=self.lean
            )
        out = ForwardOutputs(
            buf.x[:kk], buf.p[:kk], buf.xpred[:kk], buf.f[:kk], buf.q[:kk],
            buf.s_nis[:ns], buf.s_status[:ns], buf.ep_nis[:kk], buf.ep_m[:kk],
            buf.p_keep[:kk],
        )  # fmt: skip
        out.p_keep.fill(False)
        out.f[:1] = 0.0
        out.q[:1] = 0.0
        out.s_nis.fill(np.nan)
        out.s_status.fill(1)
        out.ep_nis.fill(0.0)
        out.ep_m.fill(0)
        return out

    def advance(
        self, stream: SampleStream, prior: Prior, k1: int, p_rows: np.ndarray | None = None
    ) -> FilterResult:
        """Process epochs ``self.k .. k1 - 1``; returns their filtered estimates.

        ``p_rows`` (lean steppers): the rows of the result (epoch minus
        ``self.k``) whose covariance is wanted; the last row's always is.
        """
        k0 = self.k
        if k1 <= k0:
            raise ValueError("nothing to advance")
        t0 = time.perf_counter()
        ki = kernel_inputs(self.model, stream, prior)
        st = self.model.state
        # Epoch outputs for this block only (rows k - k0); sample outputs by sample.
        out = self._outputs(k1 - k0, stream.n_samples)
        if self.lean:
            if p_rows is not None:
                out.p_keep[p_rows] = True
            out.p_keep[-1] = True
        self.state[3] = k0
        _forward(self.model, self.method, ki, self.x, self.p, k0, k1, None, out, self.state)
        _check_state(self.state, ki.ep_t, self.method.upper())
        self.k = k1
        a, b = int(stream.first[k0]), int(stream.first[k1])
        return FilterResult(
            self.method, "compiled", st, stream.epoch_t_s[k0:k1], out.x, out.p, out.xpred,
            out.f, out.q, out.s_nis[a:b], out.s_status[a:b], out.ep_nis, out.ep_m,
            time.perf_counter() - t0,
        )  # fmt: skip


__all__ = [
    "ENGINES",
    "KIND_IMU",
    "KIND_NCR",
    "KIND_RESET",
    "METHODS",
    "FilterDivergenceError",
    "FilterModel",
    "FilterResult",
    "FlightEstimate",
    "ImuPrior",
    "ProcessNoise",
    "SmootherResult",
    "Stepper",
    "flight_estimate",
    "initial_prior",
    "run_filter",
    "run_smoother",
    "smooth",
    "smooth_about",
]
