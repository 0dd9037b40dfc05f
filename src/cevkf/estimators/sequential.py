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

import time
from dataclasses import replace
from typing import Any

import numpy as np

from cevkf.core.types import FloatArray
from cevkf.estimators.batch import Prior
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
from cevkf.estimators.initial import fit_epoch, initial_prior
from cevkf.estimators.results import (
    FilterDivergenceError,
    FilterResult,
    FlightEstimate,
    PassRecord,
    SmootherResult,
    flight_estimate,
    flight_means,
    hold_parameters,
)
from cevkf.estimators.statespace import (
    KIND_IMU,
    KIND_NCR,
    KIND_RESET,
)
from cevkf.estimators.stream import SampleStream

METHODS = ("ekf", "ukf")


ENGINES = ("compiled", "filterpy")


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
    "PassRecord",
    "ProcessNoise",
    "SmootherResult",
    "fit_epoch",
    "flight_estimate",
    "flight_means",
    "hold_parameters",
    "initial_prior",
    "run_filter",
    "run_smoother",
    "smooth",
    "smooth_about",
]
