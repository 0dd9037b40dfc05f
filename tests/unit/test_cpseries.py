"""The compiled series kernels (seven-term and harmonic forms) against independent evaluations."""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.aerodb import AeroDatabase, bind, builtin_database
from cevkf.core.cpseries import evaluate_coefficients, splines_from_table
from cevkf.core.flow import cp_max
from cevkf.core.newtonian import fads_epsilon, zero_epsilon
from cevkf.pressure import NewtonianPressureModel, PressureModel, tap_pressures
from tests.helpers import default_series, layout_at


def _grid() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mach including 1.0 and table knots; angles including alpha_t = 0 exactly."""
    # Knots and points between them, near the table's ends (0.1, 4.0) too, where the
    # spline's end conditions matter.
    mach = np.array([0.12, 0.3, 0.55, 0.97, 1.0, 1.03, 1.5, 2.2, 2.5, 3.1, 3.5, 3.93, 3.99])
    ang = np.radians([-25.0, -7.0, -0.5, 0.0, 0.3, 4.0, 18.0, 27.0])
    M, A, B = np.meshgrid(mach, ang, ang, indexing="ij")
    return M.ravel(), A.ravel(), B.ravel()


def _eq_5_3_by_hand(
    db: AeroDatabase, cone_deg: list[float], clock_deg: list[float], M, A, B
) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Eq. 5.3 written out, independently of the compiled kernel and its helpers.

    Angles from the BRIEF's definitions (alpha_t = acos(cos a cos b), wind clock
    angle = direction of (v, w)); coefficients from the table's columns at those
    (tabulated) cone angles through scipy's not-a-knot cubic spline in Mach,
    continued linearly (value and slope of the end knot) outside the table.
    """
    from scipy.interpolate import CubicSpline

    at = np.arccos(np.clip(np.cos(A) * np.cos(B), -1.0, 1.0))
    phi_w = np.arctan2(np.sin(A) * np.cos(B), np.sin(B))
    out = np.empty((M.shape[0], len(cone_deg)))
    lo, hi = db.mach[0], db.mach[-1]
    for j, (lam, clock) in enumerate(zip(cone_deg, clock_deg, strict=True)):
        col = int(np.flatnonzero(np.isclose(np.degrees(db.cone_rad), lam))[0])
        cs = CubicSpline(db.mach, db.coeffs[:, col, :], axis=0, bc_type="not-a-knot")
        mc = np.clip(M, lo, hi)
        c = cs(mc) + (M - mc)[:, None] * cs(mc, 1)
        d = np.radians(clock) - phi_w
        out[:, j] = (
            c[:, 0]
            + at * (c[:, 1] + at * c[:, 2])
            + at * (c[:, 3] + at * c[:, 4]) * np.cos(d)
            + at * (c[:, 5] + at * c[:, 6]) * np.cos(2 * d)
        )
    return out


def test_kernel_equals_eq_5_3_written_out() -> None:
    # Cone angles on the table's grid, so that the coefficients are its columns.
    cones, clocks = [0.0, 12.0, 12.0, 19.0, 24.0], [0.0, 90.0, 200.0, 315.0, 45.0]
    db = builtin_database("series")
    model = bind(db, layout_at(cones, clocks))
    M, A, B = _grid()
    cp = model.cp(M, A, B)[0]
    np.testing.assert_allclose(cp, _eq_5_3_by_hand(db, cones, clocks, M, A, B), atol=1e-12)


def test_kernel_with_free_c2_c6_equals_eq_5_3_written_out() -> None:
    # The thesis's free fit keeps c2 and c6: every term of eq. 5.3 is exercised.
    db = builtin_database("series")
    rng = np.random.default_rng(17)
    coeffs = db.coeffs + 0.05 * rng.standard_normal(db.coeffs.shape)
    free = AeroDatabase(db.mach, db.cone_rad, coeffs)
    cones, clocks = [3.0, 17.0], [30.0, 250.0]
    model = bind(free, layout_at(cones, clocks))
    M, A, B = _grid()
    cp = model.cp(M, A, B)[0]
    np.testing.assert_allclose(cp, _eq_5_3_by_hand(free, cones, clocks, M, A, B), atol=1e-12)


def _central(
    model: PressureModel, M: np.ndarray, A: np.ndarray, B: np.ndarray, h: float = 1e-6
) -> list[np.ndarray]:
    out = []
    for dm, da, db in ((h, 0, 0), (0, h, 0), (0, 0, h)):
        hi = tap_pressures(model, M + dm, A + da, B + db, 9.0e4).p_pa
        lo = tap_pressures(model, M - dm, A - da, B - db, 9.0e4).p_pa
        out.append((hi - lo) / (2 * h))
    return out


@pytest.mark.parametrize("which", ["series", "newtonian", "fads"])
def test_pressure_derivatives_match_finite_differences(which: str) -> None:
    layout = default_series("9tap").layout
    model: PressureModel
    if which == "series":
        model = default_series("9tap")
    else:
        model = NewtonianPressureModel(layout, fads_epsilon if which == "fads" else zero_epsilon)
    M, A, B = _grid()
    res = tap_pressures(model, M, A, B, 9.0e4)
    fd = _central(model, M, A, B)
    for an, num in zip(
        (res.dp_dmach_pa, res.dp_dalpha_pa_per_rad, res.dp_dbeta_pa_per_rad), fd, strict=True
    ):
        # Relative to the size of that derivative at that instant (over the taps):
        # some taps have an exactly zero derivative at alpha_t = 0.
        scale = np.max(np.abs(an), axis=1, keepdims=True)
        assert np.all(np.abs(an - num) <= 1e-6 * scale + 1e-9)


def test_kinked_table_gives_symmetric_derivative_at_zero() -> None:
    # A table with c2 and c6 (the thesis's free fit) is not differentiable at
    # alpha_t = 0; the kernel returns the symmetric limit a central difference sees.
    db = builtin_database("series")
    coeffs = db.coeffs.copy()
    coeffs[..., 1] = 0.05
    coeffs[..., 5] = 0.03
    kinked = bind(
        AeroDatabase(db.mach, db.cone_rad, coeffs), layout_at([0, 12.59, 19.45], [0, 90, 200])
    )
    M = np.array([0.8, 2.0])
    zero = np.zeros(2)
    res = tap_pressures(kinked, M, zero, zero, 9.0e4)
    fd = _central(kinked, M, zero, zero, h=1e-7)
    np.testing.assert_allclose(res.dp_dalpha_pa_per_rad, fd[1], rtol=1e-6, atol=1e-3)
    np.testing.assert_allclose(res.dp_dbeta_pa_per_rad, fd[2], rtol=1e-6, atol=1e-3)


def test_splines_interpolate_knots_and_extend_linearly() -> None:
    rng = np.random.default_rng(3)
    knots = np.linspace(0.3, 3.5, 9)
    values = rng.normal(size=(9, 2, 7))
    sp = splines_from_table(knots, values)
    v, _ = evaluate_coefficients(sp, knots)
    np.testing.assert_allclose(v, values, atol=1e-13)
    # Outside: linear, continuous, C1 at the end knots.
    e = 1e-7
    for end, out in ((knots[0], knots[0] - 0.5), (knots[-1], knots[-1] + 0.5)):
        (v_in, d_in), (v_out, d_out) = (
            evaluate_coefficients(sp, np.array([end])),
            evaluate_coefficients(sp, np.array([out])),
        )
        np.testing.assert_allclose(d_out, d_in, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(v_out, v_in + (out - end) * d_in, rtol=1e-12, atol=1e-12)
        vs, ds = evaluate_coefficients(sp, np.array([end - e, end + e]))
        assert np.all(np.abs(vs[0] - vs[1]) <= 2 * e * np.abs(ds).max(axis=0) + 1e-14)
        np.testing.assert_allclose(ds[0], ds[1], rtol=1e-5, atol=1e-5)


def test_kernel_extension_is_linear_beyond_the_table() -> None:
    db = builtin_database("series")
    cones, clocks = [0.0, 10.0], [0.0, 45.0]
    model = bind(db, layout_at(cones, clocks))
    M = np.array([0.02, 0.05, 4.3, 5.0])  # below 0.1 and above 4.0, the table's ends
    A = np.full(4, 0.2)
    B = np.full(4, -0.1)
    cp = model.cp(M, A, B)[0]
    np.testing.assert_allclose(cp, _eq_5_3_by_hand(db, cones, clocks, M, A, B), atol=1e-12)


def test_output_shapes_broadcast() -> None:
    model = default_series("5tap")
    res = tap_pressures(model, np.full((3, 4), 2.0), np.zeros((1, 4)), 0.1, 1e5)
    assert res.p_pa.shape == (3, 4, 5)
    assert res.jacobian().shape == (3, 4, 5, 3)
    scalar = tap_pressures(model, 2.0, 0.1, 0.0, 1e5)
    assert scalar.p_pa.shape == (5,)


def test_series_tracks_newtonian_at_nose_stagnation() -> None:
    # Nose tap at alpha_t = 0 sees the stagnation pressure: Cp = Cp_max exactly
    # in Newtonian theory, and within the table's fit error in the series.
    model = default_series("5tap")
    M = np.linspace(0.3, 3.5, 33)
    cp = model.cp(M, 0.0, 0.0)[0][:, 0]
    err = float(builtin_database("series").metadata["fit_max_error_of_cpmax"])
    assert np.all(np.abs(cp / cp_max(M) - 1.0) <= err)


# --- the harmonic form ----------------------------------------------------------------------


def _random_harmonic(seed: int = 23) -> AeroDatabase:
    """A harmonic table with every coefficient non-zero and Mach-dependent."""
    db = builtin_database("harmonic")
    rng = np.random.default_rng(seed)
    coeffs = db.coeffs + 0.2 * rng.standard_normal(db.coeffs.shape)
    return AeroDatabase(db.mach, db.cone_rad, coeffs, form="harmonic")


def _harmonic_by_hand(
    db: AeroDatabase, cone_deg: list[float], clock_deg: list[float], M, A, B
) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The harmonic form written out in total angle and relative clock angle.

    ``Cp = h1 + h2 s^2 + h3 c0 s cosD + h4 s^2 cos2D + h5 s^4 + h6 s cosD
    + h7 s^3 cosD + h8 c0 s^2 cos2D + h9 s^3 cos3D + h10 s^4 cos2D`` with
    ``s = sin aT``, ``c0 = cos aT``, ``D = phi - phi_w``; coefficients through
    scipy's not-a-knot spline in Mach, as in :func:`_eq_5_3_by_hand`.
    """
    from scipy.interpolate import CubicSpline

    at = np.arccos(np.clip(np.cos(A) * np.cos(B), -1.0, 1.0))
    phi_w = np.arctan2(np.sin(A) * np.cos(B), np.sin(B))
    s, c0 = np.sin(at), np.cos(at)
    out = np.empty((M.shape[0], len(cone_deg)))
    for j, (lam, clock) in enumerate(zip(cone_deg, clock_deg, strict=True)):
        col = int(np.flatnonzero(np.isclose(np.degrees(db.cone_rad), lam))[0])
        cs = CubicSpline(db.mach, db.coeffs[:, col, :], axis=0, bc_type="not-a-knot")
        h = cs(M)
        d = np.radians(clock) - phi_w
        c1, c2, c3 = np.cos(d), np.cos(2 * d), np.cos(3 * d)
        terms = [np.ones_like(s), s**2, c0 * s * c1, s**2 * c2, s**4, s * c1, s**3 * c1,
                 c0 * s**2 * c2, s**3 * c3, s**4 * c2]  # fmt: skip
        out[:, j] = sum(h[:, q] * terms[q] for q in range(10))
    return out


def test_harmonic_kernel_equals_the_form_written_out() -> None:
    db = _random_harmonic()
    cones, clocks = [0.0, 7.0, 12.0, 19.0, 24.0], [0.0, 33.0, 200.0, 315.0, 100.0]
    model = bind(db, layout_at(cones, clocks))
    M, A, B = _grid()
    inside = (db.mach[0] < M) & (db.mach[-1] > M)
    cp = model.cp(M[inside], A[inside], B[inside])[0]
    expect = _harmonic_by_hand(db, cones, clocks, M[inside], A[inside], B[inside])
    np.testing.assert_allclose(cp, expect, atol=1e-12)


def test_harmonic_derivatives_match_finite_differences() -> None:
    # Random coefficients exercise every term's gradient, through alpha_t = 0 too.
    model = bind(_random_harmonic(), default_series("9tap").layout)
    M, A, B = _grid()
    res = tap_pressures(model, M, A, B, 9.0e4)
    fd = _central(model, M, A, B)
    for an, num in zip(
        (res.dp_dmach_pa, res.dp_dalpha_pa_per_rad, res.dp_dbeta_pa_per_rad), fd, strict=True
    ):
        scale = np.max(np.abs(an), axis=1, keepdims=True)
        assert np.all(np.abs(an - num) <= 1e-6 * scale + 1e-9)


@pytest.mark.parametrize("epsilon", [zero_epsilon, fads_epsilon])
def test_harmonic_form_holds_epsilon_newtonian_theory_exactly(epsilon) -> None:  # type: ignore[no-untyped-def]
    # Compared at angles off the fit's samples, at Mach and cone angles on the grid (the
    # splines in Mach and cone angle are the only other approximations, tested elsewhere).
    from cevkf.aerodb import fit_series_table
    from cevkf.core.newtonian import newtonian_cp_total

    mach = np.linspace(0.3, 3.6, 23)
    cones = [0.0, 8.0, 12.0, 16.0, 20.0]
    db, report = fit_series_table(
        lambda m, at, dd, lam: newtonian_cp_total(m, at, dd, lam, epsilon=epsilon),
        mach, np.radians(cones), form="harmonic",
    )  # fmt: skip
    assert report.max_error.max() < 1e-12
    lay = layout_at(cones, [0.0, 45.0, 90.0, 200.0, 300.0])
    M = mach[[1, 9, 10, 15, 21]]
    A = np.radians([-31.0, -3.0, 0.0, 11.0, 29.0])
    M, A, B = (x.ravel() for x in np.meshgrid(M, A, A, indexing="ij"))
    exact = NewtonianPressureModel(lay, epsilon).cp(M, A, B)
    got = bind(db, lay).cp(M, A, B)
    scale = cp_max(M)[:, None]
    for q in (0, 2, 3):  # Cp and its angle partials
        assert np.max(np.abs(got[q] - exact[q]) / scale) < 1e-11


def test_bundled_harmonic_table_reproduces_newtonian_theory() -> None:
    from cevkf.core.angles import total_angle_of_attack

    db = builtin_database("harmonic")
    assert db.form == "harmonic" and float(db.metadata["fit_max_error_of_cpmax"]) < 1e-12
    rng = np.random.default_rng(8)
    cones = rng.uniform(0.0, 24.0, 10)  # off the grid: through the cone spline too
    lay = layout_at(list(cones), list(rng.uniform(0.0, 360.0, 10)))
    n = 5000
    M = rng.uniform(0.3, 3.5, n)
    A = rng.uniform(-0.7, 0.7, n)
    B = rng.uniform(-0.7, 0.7, n)
    keep = total_angle_of_attack(A, B) <= np.radians(40.0)
    M, A, B = M[keep], A[keep], B[keep]
    err = np.abs(bind(db, lay).cp(M, A, B)[0] - NewtonianPressureModel(lay).cp(M, A, B)[0])
    # Seven-term table: 1.8 % of Cp_max. Here the Mach spline of Cp_max (0.05 steps)
    # and the cone spline (1 deg steps) are all that is left.
    assert np.max(err / cp_max(M)[:, None]) < 1e-5
