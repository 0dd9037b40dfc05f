"""The iterated unscented smoother (posterior linearisation), against independent references.

- a linear process model is its own regression: the regression pass carries the
  nearly-constant-rate transition and process noise exactly, whatever the spread;
- over a vanishing posterior the regressions are the Jacobians: the regression pass
  is the EKF pass linearised about the same trajectory;
- iterated to convergence, the unscented smoother lands where the iterated EKF
  smoother does, to a small fraction of a sigma (they differ only by the
  curvature the regressions see over the tight posterior).
"""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.estimators.filtermodel import ForwardOutputs, kernel_inputs, kernel_tuple, output_tuple
from cevkf.estimators.ipls import slr_pass
from cevkf.estimators.sequential import (
    FilterResult,
    initial_prior,
    run_filter,
    run_smoother,
    smooth,
    smooth_about,
)
from cevkf.estimators.statespace import ncr_transition
from tests.unit.estimators.test_sequential import _faulty, _model, _prior


@pytest.fixture(scope="module")
def frames():  # type: ignore[no-untyped-def]
    return _faulty(white=False)


def _regression_pass(model, stream, prior, start, xs, p_full):  # type: ignore[no-untyped-def]
    st = model.state
    out = ForwardOutputs.allocate(stream.n_epochs, st.n, st.lead, stream.n_samples, "ekf")
    x, p = start[0].copy(), start[1].copy()
    state = np.zeros(4, dtype=np.int64)
    ki = kernel_inputs(model, stream, prior)
    slr_pass(kernel_tuple(ki), np.ascontiguousarray(xs), p_full, x, p, output_tuple(out), state)
    assert state[1] == 0
    f = FilterResult("ukf", "compiled", st, stream.epoch_t_s, out.x, out.p, out.xpred, out.f,
                     out.q, out.s_nis, out.s_status, out.ep_nis, out.ep_m, 0.0)  # fmt: skip
    return f, run_smoother(model, stream, prior, f, full=True, linear=True)


def test_a_linear_process_is_its_own_regression(frames) -> None:  # type: ignore[no-untyped-def]
    shot, atm, sb = frames
    model = _model("ncr", shot, sb, gate=0.0)
    prior = _prior("ncr", shot, atm, sb)
    start = initial_prior(model, sb.stream, prior)
    f0 = run_filter(model, sb.stream, prior, method="ukf", start=start)
    s0 = run_smoother(model, sb.stream, prior, f0, full=True)
    f1, _ = _regression_pass(model, sb.stream, prior, start, s0.x, s0.p_full)
    phi, q = np.zeros((6, 6)), np.zeros((6, 6))
    for k in range(1, sb.stream.n_epochs):
        ncr_transition(float(sb.stream.epoch_t_s[k] - sb.stream.epoch_t_s[k - 1]),
                       model.process.q_flight(), phi, q)  # fmt: skip
        np.testing.assert_allclose(f1.phi[k], phi, rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(f1.q[k], q, rtol=1e-7, atol=1e-9 * np.max(np.abs(q)))


@pytest.mark.parametrize("kind", ["ncr+eps+kappa", "imu+eps+kappa"])
def test_over_a_vanishing_posterior_the_regressions_are_the_jacobians(frames, kind: str) -> None:  # type: ignore[no-untyped-def]
    shot, atm, sb = frames
    model = _model(kind, shot, sb, gate=0.0)
    prior = _prior(kind, shot, atm, sb)
    stream = sb.stream
    start = initial_prior(model, stream, prior)
    s0 = run_smoother(model, stream, prior, run_filter(model, stream, prior, start=start),
                      full=True)  # fmt: skip
    assert s0.p_full is not None
    # Points a thousandth of a sigma out: the curvature they see is 1e-6 of the first-order
    # terms, their rounding (amplified by the posterior's correlations) about as small.
    _, s_r = _regression_pass(model, stream, prior, start, s0.x, 1e-6 * s0.p_full)
    _, s_e = smooth_about(model, stream, prior, s0.x, start)
    lead = model.state.lead
    sig = np.sqrt(np.einsum("kii->ki", s_e.p_lead))
    assert np.max(np.abs(s_r.x[:, :lead] - s_e.x[:, :lead]) / sig) < 5e-5
    np.testing.assert_allclose(np.sqrt(np.einsum("kii->ki", s_r.p_lead)), sig, rtol=1e-6)


@pytest.fixture(scope="module")
def longer():  # type: ignore[no-untyped-def]
    """20 ms of full-rate telemetry (230 frames): a posterior tight enough for the
    regressions to see little curvature."""
    from cevkf.pipeline.inputs.ambient import shot_atmosphere
    from cevkf.pipeline.inputs.stream_build import build_stream
    from tests.unit.estimators.test_sequential import _shot

    shot = _shot(0.02)
    atm = shot_atmosphere(shot)
    return shot, atm, build_stream(shot, atm)


def test_iterated_ukf_smoother_lands_where_the_iterated_ekf_does(longer) -> None:  # type: ignore[no-untyped-def]
    """IMU-aided: the posterior is tight, the fixed points differ by a few hundredths of a
    sigma and the sigmas by a percent (the regressions' error terms can only add)."""
    shot, atm, sb = longer
    model = _model("imu+eps+kappa", shot, sb)
    prior = _prior("imu+eps+kappa", shot, atm, sb)
    _, se = smooth(model, sb.stream, prior, method="ekf", iterations=20, tol_sigma=1e-6)
    _, su = smooth(model, sb.stream, prior, method="ukf", iterations=20, tol_sigma=1e-6)
    assert se.converged and su.converged, (se.criterion, su.criterion)
    lead = model.state.lead
    sig = np.sqrt(np.einsum("kii->ki", se.p_lead))
    assert np.max(np.abs(su.x[:, :lead] - se.x[:, :lead]) / sig) < 0.1
    ratio = np.sqrt(np.einsum("kii->ki", su.p_lead)) / sig
    assert np.all((ratio > 0.98) & (ratio < 1.05))


def test_pressure_only_iteration_settles(longer) -> None:  # type: ignore[no-untyped-def]
    """Pressure-only the posterior is wide in the rates and epsilon and successive
    regressions over-correct each other without the damping: with it they settle, and
    the sigmas are at least the EKF's (the regressions see the curvature it ignores)."""
    shot, atm, sb = longer
    model = _model("ncr+eps+kappa", shot, sb)
    prior = _prior("ncr+eps+kappa", shot, atm, sb)
    _, se = smooth(model, sb.stream, prior, method="ekf", iterations=20, tol_sigma=1e-6)
    _, su = smooth(model, sb.stream, prior, method="ukf", iterations=40, tol_sigma=1e-4)
    assert su.converged, su.criterion
    assert any(h.step_length < 1.0 for h in su.history)  # the damping acted
    ratio = np.sqrt(np.einsum("kii->ki", su.p_lead)) / np.sqrt(np.einsum("kii->ki", se.p_lead))
    assert np.all(ratio > 0.98)
