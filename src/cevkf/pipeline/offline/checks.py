"""Consistency checks of the streaming estimators on one shot (``cevkf check``).

What theory says must hold (BRIEF s.6), each evaluated on the shot at hand:

(a) **smoother = batch**: flight-parameter process noise taken to infinity
    (the ``reset`` model: every epoch restarts from the a priori of the batch
    method) and the same priors: the iterated RTS smoother's scales, biases
    and flight parameters equal batch minimum variance;
(b) **EKF = UKF on the model made linear** (linearised about the smoothed
    trajectory, the problem is linear-Gaussian: both are the Kalman filter);
(c) **smoothed covariance <= filtered covariance** at every epoch;
(d) **NIS** inside its chi-square bounds, and with truth (simulated shots)
    **NEES** of the flight parameters and of the calibration;
(e) **smoother = trajectory MAP** (EKF): the shot's own model, its iterated
    smoother against the maximum a posteriori problem it solves, solved directly
    over all epochs at once (:mod:`cevkf.estimators.trajectory`).

Checks (a) and (b) need a finite a priori on every flight parameter for the
reset model; the check uses the shot's priors plus ``flow_angle_sigma_deg``
on alpha and beta when the prior file gives none, identically in both.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from cevkf.estimators.batch import BatchOptions, PressureData, Prior, solve_batch
from cevkf.estimators.sequential import run_filter, run_smoother, smooth
from cevkf.estimators.statespace import KIND_RESET, StateLayout
from cevkf.estimators.stream import SampleStream
from cevkf.pipeline.offline.smooth_job import SmoothRun
from cevkf.pipeline.quality import consistency
from cevkf.pipeline.quality.consistency import nis_statistics
from cevkf.pipeline.quality.metrics import calibration_nees, chi2_ppf, score_flight, truth_flight
from cevkf.shot.model import Shot


@dataclass(frozen=True)
class CheckResult:
    """One line of the check table.

    ``value`` and ``criterion`` are the table's text; ``measured`` and ``limit`` the
    same figures as numbers (``--json``), where the check has one.
    """

    name: str
    value: str
    criterion: str
    passed: bool
    measured: float | None = None
    limit: float | None = None


def _window(run: SmoothRun, epochs: int) -> tuple[SampleStream, Prior]:
    stream = run.build.stream
    k = min(epochs, stream.n_epochs)
    return stream.slice_epochs(0, k), dataclasses.replace(run.prior, x_mean=run.prior.x_mean[:k])


def check_batch_equivalence(
    run: SmoothRun, *, epochs: int = 1000, flow_angle_sigma_deg: float = 30.0
) -> list[CheckResult]:
    """(a) on the first ``epochs`` epochs: reset-model iterated smoother vs batch minvar.

    Both solve the same problem; the smoother starts from the batch method's first
    stage (the per-instant fits with the calibration at its a priori), not from the
    batch answer, and its iteration is damped. When they disagree, both solutions'
    costs in that one problem say which side stopped short of the minimum.
    """
    from cevkf.estimators.sequential import initial_prior, trajectory_problem
    from cevkf.estimators.trajectory import cost

    stream, prior = _window(run, epochs)
    xs = np.array(np.broadcast_to(np.asarray(prior.x_sigma, dtype=float), (stream.n_epochs, 3)))
    ang = np.radians(flow_angle_sigma_deg)
    xs[:, 1:] = np.where(np.isfinite(xs[:, 1:]), xs[:, 1:], ang)
    if not np.all(np.isfinite(xs[:, 0])):
        xs[:, 0] = 0.5  # no Mach prior on this shot: a wide one, used identically in both
    prior = dataclasses.replace(prior, x_sigma=xs)
    model = run.model
    reset = dataclasses.replace(
        model, state=StateLayout(KIND_RESET, model.state.n_taps), gate_nis=0.0, eps_knots=()
    )
    k = stream.n_epochs
    weight = np.zeros((k, model.state.n_taps))
    y = np.zeros((k, model.state.n_taps))
    epoch = stream.epoch_of_sample()
    ok = stream.ok
    weight[epoch[ok], stream.tap[ok]] = 1.0 / model.noise_sigma_pa[stream.tap[ok]] ** 2
    y[epoch[ok], stream.tap[ok]] = stream.p_pa[ok]
    data = PressureData(stream.epoch_t_s, y, weight, stream.p_inf_pa)
    # Converged to rounding: no cost criterion, steps below 1e-12 sigma.
    opt = BatchOptions(outlier_sigma=0.0, tol=1e-12, cost_rtol=0.0, max_iter=200)
    sol = solve_batch(model.pressure, data, method="minvar", prior=prior, options=opt)
    fits = solve_batch(model.pressure, data, method="minvar", prior=prior,
                       options=dataclasses.replace(opt, estimate_global=False))  # fmt: skip
    n = model.state.n_taps
    nominal = np.zeros((k, reset.state.n))
    nominal[:, :3] = np.where(np.isfinite(fits.x), fits.x, prior.x_mean)
    nominal[:, 3:] = prior.g_mean
    filt, sm = smooth(reset, stream, prior, iterations=50, tol_sigma=1e-9, nominal=nominal)
    g = sm.x[0, 3:]
    ds = float(np.max(np.abs(g[:n] - sol.scale) / np.abs(sol.scale)))
    b_scale = np.maximum(np.abs(sol.bias_pa), sol.g_sigma[n:])
    db = float(np.max(np.abs(g[n:] - sol.bias_pa) / b_scale))
    dx = float(np.nanmax(np.abs(sm.x[:, :3] - sol.x) / sol.x_sigma))
    both = sol.converged and sm.converged
    passed = both and ds <= 1e-6 and db <= 1e-6 and dx <= 1e-3
    out = [
        CheckResult("(a) smoother = batch: scales", f"{ds:.2e} relative",
                    "<= 1e-6, both converged", both and ds <= 1e-6, ds, 1e-6),
        CheckResult("(a) smoother = batch: biases", f"{db:.2e} of max(|b|, sigma)",
                    "<= 1e-6", both and db <= 1e-6, db, 1e-6),
        CheckResult("(a) smoother = batch: M, alpha, beta", f"{dx:.2e} sigma",
                    "<= 1e-3", both and dx <= 1e-3, dx, 1e-3),
    ]  # fmt: skip
    if not passed:
        start = initial_prior(reset, stream, prior)
        problem = trajectory_problem(reset, stream, prior, start, stream.ok, filt.q)
        x_batch = np.zeros_like(sm.x)
        x_batch[:, :3] = sol.x
        x_batch[:, 3:] = sol.g
        c_sm, c_b = cost(problem, sm.x).total, cost(problem, x_batch).total
        off = "smoother" if c_sm > c_b else "batch"
        why = (
            []
            if both
            else [
                f"{w} did not converge"
                for w, c in (("smoother", sm.converged), ("batch", sol.converged))
                if not c
            ]
        )
        out.append(
            CheckResult("(a) costs: smoother, batch", f"{c_sm:.10g}, {c_b:.10g}",
                        f"the {off} is off (its cost is higher)" + "".join(f"; {w}" for w in why),
                        False, c_sm - c_b, 0.0)
        )  # fmt: skip
    return out


def check_trajectory_solution(
    run: SmoothRun, *, epochs: int = 1000, tol_state: float = 1e-6, tol_sigma: float = 1e-3
) -> list[CheckResult]:
    """The production model's iterated smoother against the whole-trajectory solution.

    On the first ``epochs`` epochs: the smoother (the shot's own model: IMU-aided or
    pressure-only, with the pressure-model parameters) iterated to ``1e-9`` sigma,
    and the maximum a posteriori problem it solves -- its samples after gating, its
    process noise at the converged trajectory -- solved directly by Levenberg-
    Marquardt over all epochs at once (:mod:`cevkf.estimators.trajectory`), started
    from the first, not iterated, pass. States within ``tol_state`` of their sigma,
    marginal sigmas within ``tol_sigma`` relative.

    The sigma tolerance is the arithmetic's, not the model's: the problem's normal
    matrix, equilibrated, has a condition number near 2e13 on a default 0.15-s
    shot (the IMU scale factors and the flow angles' common scale are weakly held),
    so marginal variances computed two ways -- the RTS recursion and the selected
    inverse of the normal matrix, or a dense inverse of it -- agree only to
    ``cond * eps`` at worst; measured 4e-5 to 1.2e-4 relative, a dense inverse of
    the same matrix 7e-5 from either. The states (a gradient's zero, which does not
    depend on that accuracy) agree to 1e-10 sigma.
    """
    from cevkf.estimators.sequential import converged_problem
    from cevkf.estimators.trajectory import solve_trajectory

    stream, prior = _window(run, epochs)
    model = run.model
    filt, sm = smooth(model, stream, prior, iterations=40, tol_sigma=1e-9)
    problem, first_x = converged_problem(model, stream, prior, filt)
    sol = solve_trajectory(problem, first_x, tol_sigma=1e-10)
    lead = model.state.lead
    sig = np.sqrt(np.maximum(np.einsum("kii->ki", sm.p_lead), 1e-300))
    sig_t = np.sqrt(np.maximum(np.diag(sm.p_first)[lead:], 1e-300))
    dx = float(
        max(
            np.max(np.abs(sm.x[:, :lead] - sol.x[:, :lead]) / sig),
            np.max(np.abs(sm.x[0, lead:] - sol.x[0, lead:]) / sig_t, initial=0.0),
        )
    )
    ms = np.sqrt(np.einsum("kii->ki", sol.cov_lead))
    mt = np.sqrt(np.diag(sol.cov_theta))
    dsig = float(max(np.max(np.abs(ms / sig - 1)), np.max(np.abs(mt / sig_t - 1), initial=0.0)))
    both = sol.converged and sm.converged
    state = "" if both else " (" + ", ".join(
        w for w, c in (("smoother", sm.converged), ("solution", sol.converged)) if not c
    ) + " not converged)"  # fmt: skip
    return [
        CheckResult("(e) smoother = trajectory MAP: states", f"{dx:.2e} sigma{state}",
                    f"<= {tol_state:g}, both converged", both and dx <= tol_state, dx, tol_state),
        CheckResult("(e) smoother = trajectory MAP: sigmas", f"{dsig:.2e} relative",
                    f"<= {tol_sigma:g}", both and dsig <= tol_sigma, dsig, tol_sigma),
    ]  # fmt: skip


def check_linear_equivalence(run: SmoothRun, *, epochs: int = 300) -> list[CheckResult]:
    """(b) on the first ``epochs`` epochs: EKF and UKF about the smoothed trajectory."""
    stream, prior = _window(run, epochs)
    model = dataclasses.replace(run.model, gate_nis=0.0)
    k = stream.n_epochs
    nominal = run.as_run[1].x[:k]
    a = run_filter(model, stream, prior, method="ekf", nominal=nominal)
    b = run_filter(model, stream, prior, method="ukf", nominal=nominal)
    sa = run_smoother(model, stream, prior, a)
    sb = run_smoother(model, stream, prior, b)
    lead = model.state.lead
    sig = np.sqrt(np.einsum("kii->ki", b.lead_covariances()))
    df = float(np.max(np.abs(a.x[:, :lead] - b.x[:, :lead]) / sig))
    ssig = np.sqrt(np.einsum("kii->ki", sb.p_lead))
    ds = float(np.max(np.abs(sa.x[:, :lead] - sb.x[:, :lead]) / ssig))
    return [
        CheckResult("(b) EKF = UKF, linear model: filter", f"{df:.2e} sigma", "<= 1e-9",
                    df <= 1e-9, df, 1e-9),
        CheckResult("(b) EKF = UKF, linear model: smoother", f"{ds:.2e} sigma", "<= 1e-9",
                    ds <= 1e-9, ds, 1e-9),
    ]  # fmt: skip


def check_smoother_covariance(run: SmoothRun) -> list[CheckResult]:
    """(c): ``P_filter - P_smoother`` positive semi-definite (flight block, every epoch)."""
    filt, sm = run.as_run  # a property of the RTS pass itself
    pf = filt.lead_covariances()
    ps = sm.p_lead
    d = pf - ps
    scale = np.sqrt(np.einsum("kii,kjj->kij", pf, pf))
    worst = float(np.min(np.linalg.eigvalsh(d / scale)))
    return [
        CheckResult("(c) smoothed cov <= filtered cov", f"min eigenvalue {worst:.2e}",
                    ">= -1e-9 (relative)", worst >= -1e-9, worst, -1e-9),
    ]  # fmt: skip


def nis_allowed_interval(
    run: SmoothRun, shot: Shot, nis: dict[str, Any] | None = None
) -> tuple[float, float, float]:
    """The interval the shot's NIS / dof may lie in, and the static error's share in it
    (:func:`cevkf.pipeline.quality.consistency.nis_allowed_interval` for a smoothing run)."""
    nis = nis_statistics(run.filtered) if nis is None else nis
    return consistency.nis_allowed_interval(nis, run.build.instants, shot)


def check_nis_nees(run: SmoothRun, shot: Shot) -> list[CheckResult]:
    """(d): NIS against its chi-square bounds; with truth, NEES of flight and calibration."""
    nis = nis_statistics(run.filtered)
    lo, hi, excess = nis_allowed_interval(run, shot, nis)
    frac = nis["fraction_of_epochs_in_95_bounds"]
    ratio = nis["nis_per_dof"]
    out = [
        CheckResult("(d) NIS / dof over the shot",
                    f"{ratio:.4f} (noise x{np.sqrt(ratio):.4f})",
                    f"in [{lo:.4f}, {hi:.4f}]" + (f" (static error +{excess:.1%})"
                                                  if excess else ""),
                    lo <= ratio <= hi, ratio, None),
        CheckResult("(d) epochs with NIS in 95 % bounds", f"{frac:.3f}", ">= 0.90",
                    frac >= 0.90, frac, 0.90),
    ]  # fmt: skip
    if shot.truth is None or shot.truth_taps is None:
        return out
    t = run.build.stream.epoch_t_s
    truth = truth_flight(shot, t)
    lim = float(chi2_ppf(0.99, 3))
    for label, est in (("filter", run.filtered_flight), ("smoother", run.smoothed_flight)):
        sc = score_flight(est.x, est.cov, truth, skip=t.shape[0] // 100 if label == "filter" else 0)
        inside = float(np.mean(sc.nees <= lim))
        out.append(
            CheckResult(f"(d) NEES (M, alpha, beta), {label}",
                        f"mean {sc.mean_nees:.2f}, {inside:.3f} <= chi2_3(0.99)",
                        ">= 0.95 of epochs", inside >= 0.95, inside, 0.95)
        )  # fmt: skip
    st = run.model.state
    tt = shot.truth_taps
    g, g_cov = run.calibration()
    cal = calibration_nees(g, g_cov, tt.scale, tt.bias_pa)
    dof = 2 * st.n_taps
    lim_c = float(chi2_ppf(0.99, dof))
    out.append(
        CheckResult("(d) calibration NEES, smoother", f"{cal:.1f}",
                    f"<= chi2_{dof}(0.99) = {lim_c:.1f}", cal <= lim_c, cal, lim_c)
    )  # fmt: skip
    return out


def run_checks(run: SmoothRun, shot: Shot, *, epochs: int = 1000) -> list[CheckResult]:
    """All the checks, in order."""
    out = check_batch_equivalence(run, epochs=epochs)
    out += check_linear_equivalence(run, epochs=min(epochs, 300))
    out += check_smoother_covariance(run)
    out += check_nis_nees(run, shot)
    if run.filtered.method == "ekf":
        out += check_trajectory_solution(run, epochs=epochs)
    return out


__all__ = [
    "CheckResult",
    "check_batch_equivalence",
    "check_linear_equivalence",
    "check_nis_nees",
    "check_smoother_covariance",
    "check_trajectory_solution",
    "run_checks",
]
