"""The bundled seven-term table against the exact modified Newtonian theory it was fitted to."""

from __future__ import annotations

import numpy as np

from cevkf.aerodb import builtin_database
from cevkf.core.angles import total_angle_of_attack
from cevkf.core.flow import cp_max
from cevkf.pressure import NewtonianPressureModel
from tests.helpers import default_series, layout_at


def test_reproduces_newtonian_within_reported_fit_error() -> None:
    db = builtin_database("series")
    reported = float(db.metadata["fit_max_error_of_cpmax"])
    assert 0.005 < reported < 0.05  # the brief expects 1-5 %
    rng = np.random.default_rng(20261212)
    # Off-grid cone angles exercise the interpolation across cone angle too.
    cones = rng.uniform(0.0, 24.0, 12)
    clocks = rng.uniform(0.0, 360.0, 12)
    lay = layout_at(list(cones), list(clocks))
    series = default_series(lay)
    exact = NewtonianPressureModel(lay)
    n = 20000
    M = rng.uniform(0.3, 3.5, n)
    A = rng.uniform(-0.7, 0.7, n)
    B = rng.uniform(-0.7, 0.7, n)
    keep = total_angle_of_attack(A, B) <= np.radians(40.0)
    M, A, B = M[keep], A[keep], B[keep]
    err = np.abs(series.cp(M, A, B)[0] - exact.cp(M, A, B)[0]) / cp_max(M)[:, None]
    # Between the fit's sample points the error may exceed its sampled maximum slightly.
    assert err.max() <= 1.05 * reported
    assert np.sqrt(np.mean(err**2)) <= 1.5 * float(db.metadata["fit_rms_error_of_cpmax"])


def _newtonian_cp_by_hand(mach: float, at: np.ndarray, dd: np.ndarray, lam: float) -> np.ndarray:
    """Modified Newtonian Cp from the BRIEF's formulas, without cevkf's code.

    cos eta = cos aT cos lambda + sin aT sin lambda cos(dphi); Cp = Cp_max max(cos eta, 0)^2;
    Cp_max from the isentropic (M < 1) or Rayleigh pitot (M > 1) stagnation pressure.
    """
    g = 1.4
    m2 = mach * mach
    if mach <= 1.0:
        ratio = (1 + 0.5 * (g - 1) * m2) ** (g / (g - 1))
    else:
        ratio = ((g + 1) ** 2 * m2 / (4 * g * m2 - 2 * (g - 1))) ** (g / (g - 1)) * (
            (1 - g + 2 * g * m2) / (g + 1)
        )
    cp_max = 2 * (ratio - 1) / (g * m2)
    ce = np.cos(at) * np.cos(lam) + np.sin(at) * np.sin(lam) * np.cos(dd)
    return np.asarray(cp_max * np.maximum(ce, 0.0) ** 2)


def test_shipped_table_is_the_least_squares_fit_of_newtonian_theory() -> None:
    # An independent refit at a few grid points: the documented fit (alpha_t in
    # [0, 40] deg at 41 points, 36 clock angles, c2 = c6 = 0), its basis and Newtonian
    # pressures written out here, solved by numpy's least squares.
    db = builtin_database("series")
    at = np.radians(np.linspace(0.0, 40.0, 41))
    dd = np.linspace(0.0, 2 * np.pi, 36, endpoint=False)
    AT, DD = (a.ravel() for a in np.meshgrid(at, dd, indexing="ij"))
    X = np.column_stack(
        [np.ones_like(AT), AT**2, AT * np.cos(DD), AT**2 * np.cos(DD), AT**2 * np.cos(2 * DD)]
    )
    for i in (0, 14, 18, 40, len(db.mach) - 1):  # Mach 0.1, 0.8, 1.0, 2.1, 4.0
        for j in (0, 7, 13, 19, len(db.cone_rad) - 1):
            y = _newtonian_cp_by_hand(float(db.mach[i]), AT, DD, float(db.cone_rad[j]))
            sol, *_ = np.linalg.lstsq(X, y, rcond=None)
            expect = np.array([sol[0], 0.0, sol[1], sol[2], sol[3], 0.0, sol[4]])
            np.testing.assert_allclose(db.coeffs[i, j], expect, atol=1e-9)
    assert db.regular
