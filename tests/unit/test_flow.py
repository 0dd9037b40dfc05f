from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cevkf.core.flow import (
    cp_max,
    cp_max_and_derivative,
    mach_from_stagnation_ratio,
    stagnation_pressure_ratio,
    stagnation_pressure_ratio_and_derivative,
)


def test_derivatives_match_central_differences() -> None:
    m = np.concatenate([np.linspace(0.3, 3.5, 65), [1.0 - 1e-3, 1.0, 1.0 + 1e-3]])
    h = 1e-6
    _, dr = stagnation_pressure_ratio_and_derivative(m)
    fd = (stagnation_pressure_ratio(m + h) - stagnation_pressure_ratio(m - h)) / (2 * h)
    np.testing.assert_allclose(dr, fd, rtol=1e-7)
    _, dc = cp_max_and_derivative(m)
    fdc = (cp_max(m + h) - cp_max(m - h)) / (2 * h)
    np.testing.assert_allclose(dc, fdc, rtol=1e-7)


def test_stagnation_ratio_smooth_through_mach_one() -> None:
    # The weak-shock total-pressure loss is O((M-1)^3): the isentropic and pitot
    # branches agree at M = 1 in value, slope and curvature.
    from cevkf.core.flow import _isentropic_ratio_and_derivative, _pitot_ratio_and_derivative

    one = np.array([1.0])
    g = np.array([1.4])
    h = 1e-5
    r_i, d_i = _isentropic_ratio_and_derivative(one, g)
    r_p, d_p = _pitot_ratio_and_derivative(one, g)
    assert r_i[0] == pytest.approx(r_p[0], rel=1e-14)
    assert d_i[0] == pytest.approx(d_p[0], rel=1e-13)
    curv_i = (
        _isentropic_ratio_and_derivative(one + h, g)[1]
        - _isentropic_ratio_and_derivative(one - h, g)[1]
    ) / (2 * h)
    curv_p = (
        _pitot_ratio_and_derivative(one + h, g)[1] - _pitot_ratio_and_derivative(one - h, g)[1]
    ) / (2 * h)
    assert curv_i[0] == pytest.approx(curv_p[0], rel=1e-6)
    # ... but not in the third derivative: the shock loss starts there.
    r, _ = stagnation_pressure_ratio_and_derivative(one)
    assert r[0] == pytest.approx(1.2**3.5, rel=1e-14)  # ((gamma+1)/2)^(gamma/(gamma-1))


@given(st.floats(min_value=0.05, max_value=8.0))
def test_mach_inversion_round_trip(mach: float) -> None:
    back = mach_from_stagnation_ratio(stagnation_pressure_ratio(mach))
    assert float(back) == pytest.approx(mach, rel=1e-11, abs=1e-12)


def test_mach_inversion_rejects_unphysical() -> None:
    out = mach_from_stagnation_ratio(np.array([0.5, np.nan, np.inf, 1.0]))
    assert np.isnan(out[:3]).all()
    assert out[3] == 0.0


def test_gamma_broadcasts() -> None:
    m = np.array([0.5, 2.0])
    g = np.array([[1.3], [1.4]])
    r = stagnation_pressure_ratio(m, g)
    assert r.shape == (2, 2)
    back = mach_from_stagnation_ratio(r, g)
    np.testing.assert_allclose(back, np.broadcast_to(m, (2, 2)), rtol=1e-11)
