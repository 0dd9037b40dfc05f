"""Physics of the sequential estimators against independent computations.

The held-input kinematics against a numerical integration of the ODE; every
analytic Jacobian against central differences; the one-tap pressure fast
path against the vectorised model and eq. 5.6; the discrete process noise
of the nearly-constant-rate model against its closed-form integral.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cevkf.aerodb import bind, default_database
from cevkf.core.cpseries import tap_pressure_one
from cevkf.core.kinematics import (
    flight_from_velocity,
    flight_jacobian,
    propagate_held,
    velocity_from_flight,
)
from cevkf.estimators.statespace import (
    KIND_IMU,
    KIND_NCR,
    flight_at,
    imu_propagate,
    imu_segment,
    model_pressure,
    ncr_transition,
    tap_measurement,
)
from cevkf.layouts import load_layout
from cevkf.pressure import tap_pressures

RNG = np.random.default_rng(20261214)


def _lead_state(scales: bool = True) -> np.ndarray:
    v = velocity_from_flight(1.8, np.radians(12.0), np.radians(-7.0), 340.0)
    g = np.array([-2.0, 6.5, -7.0])
    err = np.concatenate([[0.02, -0.03, 0.01], [1.5, -2.0, 0.7]])
    if scales:
        err = np.concatenate([err, [0.004, -0.003, 0.002], [0.005, -0.002, 0.003]])
    return np.concatenate([v, g, err])


def _rhs(omega: np.ndarray, f: np.ndarray):  # type: ignore[no-untyped-def]
    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        v, g = y[:3], y[3:]
        return np.concatenate([f + g - np.cross(omega, v), -np.cross(omega, g)])

    return rhs


@pytest.mark.parametrize("tau", [1e-5, 3e-4, 2e-2, 0.5])
def test_held_propagation_is_the_ode_solution(tau: float) -> None:
    """Closed form vs DOP853 on dv/dt = f + g - w x v, dg/dt = -w x g (spin 1200 deg/s)."""
    omega = np.radians([1200.0, -350.0, 800.0])
    f = np.array([-600.0, 25.0, -40.0])
    v0 = np.array([700.0, 60.0, -150.0])
    g0 = np.array([1.0, -9.0, 3.5])
    sol = solve_ivp(_rhs(omega, f), (0.0, tau), np.concatenate([v0, g0]), method="DOP853",
                    rtol=1e-13, atol=1e-12)  # fmt: skip
    v1, g1 = propagate_held(v0, g0, omega, f, tau)
    np.testing.assert_allclose(v1, sol.y[:3, -1], rtol=0, atol=1e-8 * np.linalg.norm(v0))
    np.testing.assert_allclose(g1, sol.y[3:, -1], rtol=0, atol=1e-10 * 10)
    # The segment of the IMU-aided model is the same map with the errors removed.
    xl = np.concatenate([v0, g0, np.zeros(12)])
    u6 = np.concatenate([omega, f])
    imu_segment(xl, u6, tau, True, np.zeros((6, 18)), False)
    np.testing.assert_allclose(xl[:3], v1, rtol=1e-13)
    np.testing.assert_allclose(xl[3:6], g1, rtol=1e-13, atol=1e-13)


def test_backwards_propagation_undoes_forwards() -> None:
    omega = np.radians([1100.0, 900.0, -1500.0])
    f = np.array([-300.0, 10.0, 5.0])
    v0 = np.array([500.0, -40.0, 120.0])
    g0 = np.array([3.0, -8.0, 4.0])
    v1, g1 = propagate_held(v0, g0, omega, f, 0.01)
    v2, g2 = propagate_held(v1, g1, omega, f, -0.01)
    np.testing.assert_allclose(v2, v0, rtol=1e-12)
    np.testing.assert_allclose(g2, g0, rtol=1e-12)


def _central(fun, x: np.ndarray, steps: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    cols = []
    for i, h in enumerate(steps):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def _steps(x: np.ndarray) -> np.ndarray:
    """Difference steps matched to each state's scale (round-off ~ eps |f| / h stays small)."""
    if x.shape[0] in (12, 18):  # IMU lead block: v, g, b_g, b_a [, k_g, k_a]
        per = [1e-2] * 3 + [1e-2] * 3 + [1e-4] * 3 + [1e-2] * 3 + [1e-4] * 6
        return np.array(per[: x.shape[0]])
    return 1e-6 * np.maximum(np.abs(x), 1e-2)


@pytest.mark.parametrize("scales", [True, False])
@pytest.mark.parametrize(
    ("rate_rad_s", "tau"), [(6.0, 8.7e-5), (20.0, 8.7e-5), (60.0, 8.7e-5), (60.0, 2.5e-4)]
)
def test_segment_jacobian_against_differences(scales: bool, rate_rad_s: float, tau: float) -> None:
    """Exact in every column, the rate errors' included: against central differences of the map,
    at the rates these shots roll at and beyond, over one frame and the longest step."""
    xl = _lead_state(scales)
    w = np.array([1150.0, -600.0, 900.0])
    u6 = np.concatenate([w / np.linalg.norm(w) * rate_rad_s, [-500.0, 30.0, -20.0]])
    lead = xl.shape[0]
    jac = np.zeros((6, lead))
    imu_segment(xl.copy(), u6, tau, scales, jac, True)

    def step(x: np.ndarray) -> np.ndarray:
        y = x.copy()
        imu_segment(y, u6, tau, scales, np.zeros((6, lead)), False)
        return y[:6]

    # Steps of 1e-2 in the IMU errors too (rad/s, m/s^2, scale): the map is a rotation by
    # |w| tau < 0.05 rad, so the differences' truncation (~(h tau)^2) stays below 1e-12
    # while their round-off (eps |v| / h) falls to 1e-12 of the columns.
    h = _steps(xl)
    h[6:] = 1e-2
    num = _central(step, xl, h)
    np.testing.assert_allclose(jac[:, :6], num[:, :6], rtol=1e-7, atol=1e-9)
    # Each rate-error column to 1e-7 of its own size (the differences' own truncation and
    # round-off; the first-order rule this replaced was off by 2e-4 to 8e-3 of it).
    col = np.max(np.abs(num[:, 6:]), axis=0, keepdims=True)
    assert np.all(np.abs(jac[:, 6:] - num[:, 6:]) <= 1e-7 * col + 1e-14)


def test_propagation_through_segments() -> None:
    """Increments over held segments, one closed-form step: the ODE to the coning level.

    The transition is checked against differences of the same map; the map
    against a piecewise integration of the ODE (error ~ tau^2 |w| |dw| |v|).
    """
    xl = _lead_state()
    xl[6:] = 0.0
    seg_t = np.array([-np.inf, 0.0, 2e-5, 5e-5, 9e-5, np.inf])
    base = np.array([20.0, -10.0, 15.0, -600.0, 30.0, -30.0])
    seg_u = base + RNG.normal(size=(5, 6)) * np.array([0.2, 0.2, 0.2, 5.0, 5.0, 5.0])
    seg_q = np.ones((5, 6))
    phi = np.zeros((18, 18))
    qbar = np.zeros(6)
    x = xl.copy()
    imu_propagate(x, 1e-5, 8e-5, seg_t, seg_u, seg_q, True, 0, phi, qbar, True)
    y = np.concatenate([xl[:3], xl[3:6]])
    for m in range(1, 4):  # segments 1..3 overlap (1e-5, 8e-5)
        lo, hi = max(seg_t[m], 1e-5), min(seg_t[m + 1], 8e-5)
        sol = solve_ivp(_rhs(seg_u[m, :3], seg_u[m, 3:]), (lo, hi), y, method="DOP853",
                        rtol=1e-13, atol=1e-12)  # fmt: skip
        y = sol.y[:, -1]
    tau = 7e-5
    bound = tau**2 * 30.0 * 0.5 * np.linalg.norm(xl[:3]) + tau**2 * 10.0
    assert np.max(np.abs(x[:6] - y)) < bound
    assert bound < 1e-3  # far below the velocity noise of one frame

    def prop(z0: np.ndarray) -> np.ndarray:
        z = z0.copy()
        imu_propagate(z, 1e-5, 8e-5, seg_t, seg_u, seg_q, True, 0, np.zeros((18, 18)),
                      np.zeros(6), False)  # fmt: skip
        return z

    num = _central(prop, xl, _steps(xl))
    np.testing.assert_allclose(phi[6:], np.eye(18)[6:], atol=0)
    np.testing.assert_allclose(phi[:6, :6], num[:6, :6], rtol=1e-6, atol=1e-9)
    # Time-averaged input noise: the segments' densities weighted by their overlap.
    np.testing.assert_allclose(qbar, np.ones(6))


@pytest.mark.parametrize("delta", [0.0, -4e-5, 7e-5])
def test_flight_at_jacobian_against_differences(delta: float) -> None:
    xl = _lead_state()
    u6 = np.concatenate([np.radians([1200.0, 400.0, -300.0]), [-650.0, 20.0, 35.0]])
    jac = np.zeros((3, 18))
    m, a, b = flight_at(KIND_IMU, xl, delta, u6, 335.0, True, jac)

    def fl(x: np.ndarray) -> np.ndarray:
        return np.array(flight_at(KIND_IMU, x, delta, u6, 335.0, True, np.zeros((3, 18))))

    num = _central(fl, xl, _steps(xl))
    np.testing.assert_allclose(jac, num, rtol=1e-6, atol=1e-10)
    # And the values themselves: the first-order shift of v, through (M, alpha, beta).
    wv = (u6[:3] - xl[6:9]) * (1 - xl[12:15])
    fv = (u6[3:] - xl[9:12]) * (1 - xl[15:18])
    vt = xl[:3] + delta * (fv + xl[3:6] - np.cross(wv, xl[:3]))
    speed = np.linalg.norm(vt)
    np.testing.assert_allclose(
        [m, a, b], [speed / 335.0, np.arctan2(vt[2], vt[0]), np.arcsin(vt[1] / speed)], rtol=1e-13
    )


def test_flight_jacobian_of_velocity() -> None:
    v = np.array([610.0, -75.0, 140.0])
    num = _central(lambda x: np.array(flight_from_velocity(x, 330.0)), v, np.full(3, 1e-4))
    np.testing.assert_allclose(flight_jacobian(v, 330.0), num, rtol=1e-7, atol=1e-12)
    back = velocity_from_flight(*flight_from_velocity(v, 330.0), 330.0)
    np.testing.assert_allclose(back, v, rtol=1e-13)


def _pressure_tuple(  # type: ignore[no-untyped-def]
    eps_knots: np.ndarray, kappa: bool, shape_knots: np.ndarray | None = None, n_shapes: int = 0
):
    layout = load_layout("9tap")
    sp = bind(default_database(), layout).splines
    sk = np.zeros(0) if shape_knots is None else shape_knots
    return (sp.knots, sp.poly, np.cos(layout.clock_rad), np.sin(layout.clock_rad), 1.4,
            np.cos(layout.cone_rad), np.sin(layout.cone_rad), eps_knots, kappa, sk,
            n_shapes)  # fmt: skip


@pytest.mark.parametrize("kind", [KIND_NCR, KIND_IMU])
@pytest.mark.parametrize("model_params", [False, True])
def test_tap_measurement_gradient(kind: int, model_params: bool) -> None:
    """Every column: flight, IMU errors, FADS epsilon, stagnation shift, shape terms, scale,
    bias."""
    eps_knots = np.array([0.8, 1.2, 1.9]) if model_params else np.zeros(0)
    shape_knots = np.array([1.0, 2.2]) if model_params else np.zeros(0)
    pm = _pressure_tuple(eps_knots, model_params, shape_knots, 4 if model_params else 0)
    if kind == KIND_NCR:
        lead_x = np.array([1.6, np.radians(9.0), np.radians(-5.0), -1.2, 20.0, -15.0])
        lead_h = 1e-6 * np.maximum(np.abs(lead_x), 1e-2)
    else:
        lead_x = _lead_state()
        lead_h = _steps(lead_x)
    n = 9
    model_x = (
        np.concatenate([[0.03, 0.06, -0.02, 0.08], 0.02 * RNG.normal(size=8)])
        if model_params
        else np.zeros(0)
    )
    x = np.concatenate([lead_x, model_x, 1.0 + 0.01 * RNG.normal(size=n),
                        2000.0 * RNG.normal(size=n)])  # fmt: skip
    steps = np.concatenate([lead_h, np.full(model_x.shape[0], 1e-6), np.full(n, 1e-6),
                            np.full(n, 1.0)])  # fmt: skip
    lead = lead_x.shape[0]
    cal = lead + model_x.shape[0]
    u6 = np.concatenate([np.radians([1200.0, 400.0, -300.0]), [-650.0, 20.0, 35.0]])
    for j in (0, 3, 7):
        h = np.zeros(x.shape[0])

        def meas(z: np.ndarray, j: int = j) -> np.ndarray:
            return np.array([tap_measurement(kind, z, lead, cal, n, j, 3e-5, u6, 330.0, 8.0e4,
                                             True, pm, np.zeros(z.shape[0]), False)])  # fmt: skip

        tap_measurement(kind, x, lead, cal, n, j, 3e-5, u6, 330.0, 8.0e4, True, pm, h, True)
        num = _central(meas, x, steps)[0]
        np.testing.assert_allclose(h, num, rtol=2e-6, atol=1e-6 * np.max(np.abs(num)))


def test_fads_epsilon_is_the_epsilon_newtonian_difference() -> None:
    """eps sin^2(eta) Cp_max, against the epsilon-Newtonian model of core.newtonian."""
    from cevkf.core.newtonian import newtonian_cp

    layout = load_layout("9tap")
    pm = _pressure_tuple(np.array([0.7, 1.5, 2.5]), False)
    x = np.zeros(3 + 3)
    for _ in range(10):
        m = RNG.uniform(0.5, 3.0)
        a, b = RNG.uniform(-0.35, 0.35, 2)
        x[:3] = (m, a, b)
        x[3:6] = RNG.uniform(-0.1, 0.1, 3)
        # eps(M): scipy's cubic Hermite interpolant of the knot values with the
        # Catmull-Rom tangents (zero at the end knots), constant beyond them.
        from scipy.interpolate import CubicHermiteSpline

        kn, e = np.array([0.7, 1.5, 2.5]), x[3:6]
        tangents = np.array([0.0, (e[2] - e[0]) / (kn[2] - kn[0]), 0.0])
        eps = float(CubicHermiteSpline(kn, e, tangents)(np.clip(m, kn[0], kn[-1])))

        def eps_fn(mm: np.ndarray, e: float = eps) -> tuple[np.ndarray, np.ndarray]:
            return np.full_like(mm, e), np.zeros_like(mm)

        exact = newtonian_cp(m, a, b, layout.cone_rad, layout.clock_rad, epsilon=eps_fn)[0]
        base = newtonian_cp(m, a, b, layout.cone_rad, layout.clock_rad)[0]
        q = 0.5 * 1.4 * 8.0e4 * m * m
        for j in range(layout.n_taps):
            with_eps = model_pressure(x, 3, j, m, a, b, 8.0e4, pm, np.empty(3))[0]
            x0 = x.copy()
            x0[3:6] = 0.0
            without = model_pressure(x0, 3, j, m, a, b, 8.0e4, pm, np.empty(3))[0]
            assert with_eps - without == pytest.approx(q * (exact[j] - base[j]), rel=1e-10)


def test_shape_terms_are_cp_max_times_legendre_in_cos2_eta() -> None:
    """``Cp_max c_k(M) phi_k(u)``, against numpy's Legendre series, scipy's
    Hermite interpolant and core.flow's Cp_max; and the batch method's vectorised model
    (``EpsilonCorrectedModel``) against the filters' kernel."""
    from numpy.polynomial import legendre
    from scipy.interpolate import CubicHermiteSpline

    from cevkf.core.flow import cp_max_and_derivative
    from cevkf.core.newtonian import impact_cosine
    from cevkf.pressure import EpsilonCorrectedModel

    layout = load_layout("9tap")
    kn = np.array([0.9, 1.6, 2.4])
    n_sh = 4
    pm = _pressure_tuple(np.zeros(0), False, kn, n_sh)
    model = bind(default_database(), layout)
    for _ in range(10):
        m = RNG.uniform(0.5, 3.0)
        a, b = RNG.uniform(-0.5, 0.5, 2)
        c = RNG.uniform(-0.05, 0.05, (n_sh, 3))
        x = np.concatenate([[m, a, b], c.reshape(-1)])
        u = impact_cosine(a, b, layout.cone_rad, layout.clock_rad)[0]
        cmax = float(cp_max_and_derivative(np.array(m), 1.4)[0])
        expect = np.zeros(layout.n_taps)
        for k in range(n_sh):
            tangents = np.array([0.0, (c[k, 2] - c[k, 0]) / (kn[2] - kn[0]), 0.0])
            ck = float(CubicHermiteSpline(kn, c[k], tangents)(np.clip(m, kn[0], kn[-1])))
            # phi_0 = u^2 (the nose level); phi_k = u^2 (1 - u^2) P_(k-1)(2u^2 - 1).
            if k == 0:
                phi = u * u
            else:
                phi = u * u * (1 - u * u) * legendre.legval(2 * u * u - 1, np.eye(3)[k - 1])
            expect += cmax * ck * np.where(u > 0.0, phi, 0.0)
        q = 0.5 * 1.4 * 8.0e4 * m * m
        x0 = x.copy()
        x0[3:] = 0.0
        corrected = EpsilonCorrectedModel(model, np.zeros(0), c.reshape(-1), kn, n_sh)
        vec = tap_pressures(corrected, m, a, b, 8.0e4)
        for j in range(layout.n_taps):
            p, dm, da, db, _ = model_pressure(x, 3, j, m, a, b, 8.0e4, pm, np.empty(12))
            p0 = model_pressure(x0, 3, j, m, a, b, 8.0e4, pm, np.empty(12))[0]
            assert p - p0 == pytest.approx(q * expect[j], rel=1e-9, abs=1e-9 * q)
            np.testing.assert_allclose(
                [p, dm, da, db],
                [vec.p_pa[j], vec.dp_dmach_pa[j], vec.dp_dalpha_pa_per_rad[j],
                 vec.dp_dbeta_pa_per_rad[j]],
                rtol=1e-9,
            )  # fmt: skip


def test_stagnation_shift_scales_the_flow_angles() -> None:
    layout = load_layout("9tap")
    model = bind(default_database(), layout)
    pm = _pressure_tuple(np.zeros(0), True)
    x = np.array([0.0, 0.0, 0.0, 0.12])  # lead (M, a, b) unused here, then kappa
    m, a, b = 1.7, 0.21, -0.08
    tp = tap_pressures(model, m, 1.12 * a, 1.12 * b, 6.0e4)
    for j in range(layout.n_taps):
        p = model_pressure(x, 3, j, m, a, b, 6.0e4, pm, np.empty(0))[0]
        assert p == pytest.approx(tp.p_pa[j], rel=1e-13)


def test_one_tap_pressure_equals_the_model_and_eq_5_6() -> None:
    layout = load_layout("9tap")
    model = bind(default_database(), layout)
    sp = model.splines
    cos_phi, sin_phi = np.cos(layout.clock_rad), np.sin(layout.clock_rad)
    for _ in range(20):
        m = RNG.uniform(0.3, 3.5)
        a, b = RNG.uniform(-0.4, 0.4, 2)
        pinf = RNG.uniform(3e4, 1.0e5)
        tp = tap_pressures(model, m, a, b, pinf)
        cp = model.cp(m, a, b)[0]
        for j in range(layout.n_taps):
            p, dm, da, db = tap_pressure_one(sp.knots, sp.poly, cos_phi, sin_phi, j, m, a, b,
                                             pinf, 1.4)  # fmt: skip
            assert p == pytest.approx(pinf * (1 + 0.7 * cp[j] * m * m), rel=1e-13)
            np.testing.assert_allclose([p, dm, da, db], [tp.p_pa[j], tp.dp_dmach_pa[j],
                                       tp.dp_dalpha_pa_per_rad[j], tp.dp_dbeta_pa_per_rad[j]],
                                       rtol=1e-12)  # fmt: skip


def test_ncr_process_noise_is_the_integrated_white_acceleration() -> None:
    """Q = int_0^dt Phi(s) [0; q] Phi(s)^T ds for a white acceleration of density q."""
    q = np.array([0.3, 2.0e5, 1.0e5])
    dt = 8.7e-5
    phi = np.zeros((6, 6))
    qm = np.zeros((6, 6))
    ncr_transition(dt, q, phi, qm)
    s = np.linspace(0.0, dt, 20001)
    num = np.zeros((6, 6))
    for i in range(3):
        g = np.zeros((6, s.shape[0]))
        g[i] = s  # effect on the position of an impulse s before the end
        g[3 + i] = 1.0
        num += q[i] * np.einsum("is,js->ijs", g, g).sum(axis=-1) * (s[1] - s[0])
    np.testing.assert_allclose(qm, num, rtol=1e-3, atol=1e-30)
    np.testing.assert_array_equal(phi[:3, 3:], dt * np.eye(3))
