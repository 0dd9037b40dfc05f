"""The bundled default table against the exact modified Newtonian theory it was fitted to."""

from __future__ import annotations

import numpy as np

from cevkf.aerodb import default_database, fit_series_table
from cevkf.core.angles import total_angle_of_attack
from cevkf.core.flow import cp_max
from cevkf.core.newtonian import newtonian_cp_total
from cevkf.pressure import NewtonianPressureModel
from tests.helpers import default_series, layout_at


def test_reproduces_newtonian_within_reported_fit_error() -> None:
    db = default_database()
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


def test_shipped_table_is_what_the_generator_makes() -> None:
    db = default_database()
    idx_m = [0, 14, 40, len(db.mach) - 1]
    idx_l = [0, 7, 19, len(db.cone_rad) - 1]
    fresh, _ = fit_series_table(
        lambda m, at, dd, lam: newtonian_cp_total(m, at, dd, lam),
        db.mach[idx_m],
        db.cone_rad[idx_l],
    )
    np.testing.assert_allclose(fresh.coeffs, db.coeffs[np.ix_(idx_m, idx_l)], atol=1e-12)
    assert db.regular
