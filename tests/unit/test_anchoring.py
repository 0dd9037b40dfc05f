"""Anchoring (eq. 5.4) recovers known coefficients from synthetic wind-tunnel points."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cevkf.aerodb import AeroDatabase, builtin_database
from cevkf.anchoring import WindTunnelPoints, anchor, points_frame, read_wind_tunnel_points
from cevkf.core.cpseries import series_basis
from cevkf.errors import InputError

WT_MACH = [0.5, 0.8, 1.2, 2.0, 2.5]  # on the default grid


def _perturbation(mach: np.ndarray) -> np.ndarray:
    # A smooth, known error of the CFD-like table, zero in c2 and c6.
    d = np.zeros((mach.shape[0], 7))
    d[:, 0] = 0.02 * np.sin(mach)
    d[:, 2] = -0.05 * mach / 3
    d[:, 3] = 0.01 + 0.01 * mach
    d[:, 4] = -0.03
    d[:, 6] = 0.02 * np.cos(mach)
    return d


def _wt_points(db: AeroDatabase, j: int) -> WindTunnelPoints:
    at = np.radians([0.0, 5.0, 10.0, 20.0, 32.5])
    clock = np.radians([0.0, 90.0, 180.0])  # sparse in clock angle, as in the thesis
    M, A, C = np.meshgrid(WT_MACH, at, clock, indexing="ij")
    k = np.searchsorted(db.mach, np.array(WT_MACH) - 1e-9)
    true = db.coeffs[k, j] + _perturbation(np.array(WT_MACH))
    cp = np.einsum("mack,mk->mac", series_basis(A, C), true)
    return WindTunnelPoints(M.ravel(), float(db.cone_rad[j]), A.ravel(), C.ravel(), cp.ravel())


def test_anchoring_recovers_perturbed_coefficients() -> None:
    db = builtin_database("series")
    j = 19
    pts = _wt_points(db, j)
    anchored, rep = anchor(db, pts)
    np.testing.assert_allclose(rep.correction, _perturbation(np.array(WT_MACH)), atol=1e-12)
    assert np.all(rep.rms_after < 1e-12)
    k = np.searchsorted(db.mach, np.array(WT_MACH) - 1e-9)
    np.testing.assert_allclose(
        anchored.coeffs[k, j] - db.coeffs[k, j], _perturbation(np.array(WT_MACH)), atol=1e-12
    )
    # Other cone angles untouched; regularity kept.
    np.testing.assert_array_equal(anchored.coeffs[:, :j], db.coeffs[:, :j])
    assert anchored.regular
    # Far above the last WT Mach: half the correction found there (thesis).
    far = db.mach > 2.5 + 0.25 + 1e-9
    half = 0.5 * _perturbation(np.array([2.5]))[0]
    np.testing.assert_allclose(
        anchored.coeffs[far, j] - db.coeffs[far, j],
        np.broadcast_to(half, (far.sum(), 7)),
        atol=1e-12,
    )
    # Between WT Machs: linear in Mach.
    mid = int(np.argmin(np.abs(db.mach - 1.6)))
    lin = _perturbation(np.array([1.2]))[0] + (db.mach[mid] - 1.2) / 0.8 * (
        _perturbation(np.array([2.0]))[0] - _perturbation(np.array([1.2]))[0]
    )
    np.testing.assert_allclose(anchored.coeffs[mid, j] - db.coeffs[mid, j], lin, atol=1e-12)
    assert "anchored" in anchored.metadata


def test_off_grid_cone_is_inserted() -> None:
    db = builtin_database("series")
    pts = _wt_points(db, 19)
    moved = WindTunnelPoints(
        pts.mach, float(np.radians(19.45)), pts.alpha_t_rad, pts.clock_rad, pts.cp
    )
    anchored, _ = anchor(db, moved)
    assert anchored.cone_rad.shape[0] == db.cone_rad.shape[0] + 1
    assert np.any(np.isclose(anchored.cone_rad, np.radians(19.45)))


def test_underdetermined_points_are_refused() -> None:
    db = builtin_database("series")
    pts = _wt_points(db, 10)
    keep = pts.alpha_t_rad <= np.radians(5.0)  # only two total angles of attack
    thin = WindTunnelPoints(
        pts.mach[keep], pts.cone_rad, pts.alpha_t_rad[keep], pts.clock_rad[keep], pts.cp[keep]
    )
    with pytest.raises(InputError, match="cannot determine"):
        anchor(db, thin)


def test_points_file_round_trip(tmp_path: Path) -> None:
    db = builtin_database("series")
    pts = _wt_points(db, 12)
    path = tmp_path / "wt.csv"
    points_frame(pts).to_csv(path, index=False, float_format="%.17g")
    (back,) = read_wind_tunnel_points(path)
    np.testing.assert_allclose(back.cp, pts.cp, rtol=1e-15)
    np.testing.assert_allclose(back.alpha_t_rad, pts.alpha_t_rad, rtol=1e-14)


def test_anchoring_a_harmonic_table_recovers_all_ten_coefficients() -> None:
    db = builtin_database("harmonic")
    j = 12
    rng = np.random.default_rng(4)
    true_delta = 0.01 * rng.standard_normal((len(WT_MACH), 10))
    at = np.radians([0.0, 5.0, 10.0, 20.0, 32.5])
    # Three clock angles 90 deg apart cannot tell cos 3D from cos D: five are needed here.
    clock = np.radians([0.0, 50.0, 90.0, 180.0, 290.0])
    M, A, C = np.meshgrid(WT_MACH, at, clock, indexing="ij")
    k = np.searchsorted(db.mach, np.array(WT_MACH) - 1e-9)
    cp = np.einsum("mack,mk->mac", series_basis(A, C, "harmonic"), db.coeffs[k, j] + true_delta)
    pts = WindTunnelPoints(M.ravel(), float(db.cone_rad[j]), A.ravel(), C.ravel(), cp.ravel())
    anchored, rep = anchor(db, pts)
    assert anchored.form == "harmonic"
    np.testing.assert_allclose(rep.correction, true_delta, atol=1e-11)
    np.testing.assert_allclose(anchored.coeffs[k, j] - db.coeffs[k, j], true_delta, atol=1e-11)
    sparse = WindTunnelPoints(
        M[..., [0, 2, 3]].ravel(), pts.cone_rad, A[..., [0, 2, 3]].ravel(),
        C[..., [0, 2, 3]].ravel(), cp[..., [0, 2, 3]].ravel(),
    )  # fmt: skip
    # Three clock angles 90 deg apart (the thesis's): cos 3D is cos D there, so h9 is
    # left alone and the rest still pass through the points.
    _, rep = anchor(db, sparse)
    assert rep.uncorrected == ((8,),) * len(WT_MACH)
    assert np.all(rep.rms_after < 1e-12)
    assert np.all(rep.correction[:, 8] == 0.0)
    lonely = WindTunnelPoints(
        M[:, :2, :1].ravel(), pts.cone_rad, A[:, :2, :1].ravel(), C[:, :2, :1].ravel(),
        cp[:, :2, :1].ravel(),
    )  # fmt: skip
    with pytest.raises(InputError, match="cannot determine the 4 Newtonian coefficients"):
        anchor(db, lonely)


def test_anchoring_turns_the_wind_tunnel_discrepancy_into_the_epsilon_sigma(
    tmp_path: Path,
) -> None:
    # "Wind tunnel" = epsilon-Newtonian with a constant epsilon of 0.04; the table is
    # Newtonian theory (harmonic, exact), so the discrepancy is exactly 0.04 times the
    # epsilon term's shape and its epsilon-equivalent RMS is 0.04.
    from cevkf.core.newtonian import newtonian_cp, zero_epsilon

    db = builtin_database("harmonic")
    lam = float(db.cone_rad[10])
    at = np.radians([0.0, 5.0, 10.0, 15.0, 20.0])
    clock = np.radians(np.arange(0.0, 360.0, 30.0))
    M, A = (g.ravel() for g in np.meshgrid(WT_MACH, at, indexing="ij"))

    def const(m):  # type: ignore[no-untyped-def]
        return np.full_like(m, 0.04), np.zeros_like(m)

    def points(eps):  # type: ignore[no-untyped-def]
        # Pitch only (beta = 0): one tap per clock angle. The wind's clock angle is then
        # 90 deg (docs/conventions.md), so the relative clock angle is the tap's - 90 deg.
        cp = newtonian_cp(M, A, 0.0 * A, np.full(clock.shape, lam), clock, epsilon=eps)[0]
        n = clock.shape[0]
        rel = np.tile(clock - np.pi / 2, M.shape[0])
        return WindTunnelPoints(np.repeat(M, n), lam, np.repeat(A, n), rel, cp.ravel())

    # The table is the theory (same clock convention): no discrepancy without epsilon.
    matched, exact = anchor(db, points(zero_epsilon))
    assert np.all(exact.rms_before < 1e-9)
    # A table that matches its points is not taken as exact: the tunnel's repeatability.
    assert matched.uncertainty.epsilon_sigma == pytest.approx(0.005)
    anchored, rep = anchor(db, points(const))
    assert "uncertainty_epsilon_sigma" not in db.metadata
    assert rep.epsilon_sigma == pytest.approx(0.04, rel=1e-6)
    assert anchored.uncertainty.epsilon_sigma == pytest.approx(0.04, rel=1e-5)
    # It travels with the table's file.
    from cevkf.aerodb import load_database, write_database

    write_database(anchored, tmp_path / "anchored.csv")
    back = load_database(str(tmp_path / "anchored.csv"))
    assert back.uncertainty.epsilon_sigma == pytest.approx(0.04, rel=1e-5)


def test_anchoring_sets_the_shape_sigma_as_the_discrepancy_in_units_of_cp_max() -> None:
    """A tunnel whose Cp is the table's plus a constant 0.015 Cp_max: the shape sigma is
    0.015 exactly (closed form), and a table that matches keeps the repeatability floor."""
    from cevkf.core.flow import cp_max
    from cevkf.core.newtonian import newtonian_cp

    db = builtin_database("harmonic")
    lam = float(db.cone_rad[8])
    at = np.radians([0.0, 6.0, 12.0, 18.0])
    clock = np.radians(np.arange(0.0, 360.0, 45.0))
    M, A = (g.ravel() for g in np.meshgrid(WT_MACH, at, indexing="ij"))
    n = clock.shape[0]
    cp = newtonian_cp(M, A, 0.0 * A, np.full(clock.shape, lam), clock)[0].ravel()
    mach = np.repeat(M, n)
    rel = np.tile(clock - np.pi / 2, M.shape[0])
    matched, _ = anchor(db, WindTunnelPoints(mach, lam, np.repeat(A, n), rel, cp))
    assert matched.uncertainty.shape_sigma == pytest.approx(0.005)
    off = cp + 0.015 * cp_max(mach, db.gamma)
    anchored, rep = anchor(db, WindTunnelPoints(mach, lam, np.repeat(A, n), rel, off))
    assert rep.shape_sigma == pytest.approx(0.015, rel=1e-6)
    assert anchored.uncertainty.shape_sigma == pytest.approx(0.015, rel=1e-5)
