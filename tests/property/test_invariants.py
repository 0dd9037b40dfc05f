"""BRIEF s.2 invariants, for every pressure model, over random flight conditions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cevkf.core.angles import alpha_beta_from_total
from cevkf.layouts import load_layout
from cevkf.pressure import NewtonianPressureModel, PressureModel, fads_model, tap_pressures
from tests.helpers import default_series, layout_at

LAYOUT = load_layout("9tap")
MODELS: dict[str, PressureModel] = {
    "series": default_series(LAYOUT),
    "newtonian": NewtonianPressureModel(LAYOUT),
    "fads": fads_model(LAYOUT),
}
# 9tap: P1..P4 at 12.59 deg and P5..P8 at 19.45 deg, clock 0, 90, 180, 270.
PLUS_Z, MINUS_Z = [2, 6], [4, 8]
PLUS_Y, MINUS_Y = [1, 5], [3, 7]

mach = st.floats(min_value=0.3, max_value=3.5)
incidence = st.floats(min_value=np.radians(0.2), max_value=np.radians(30.0))


def _p(model: PressureModel, m: float, a: float, b: float) -> np.ndarray:
    return tap_pressures(model, m, a, b, 1.0e5).p_pa


@pytest.mark.parametrize("name", MODELS)
@given(m=mach, a=incidence)
def test_positive_alpha_loads_plus_z(name: str, m: float, a: float) -> None:
    p = _p(MODELS[name], m, a, 0.0)
    assert np.all(p[PLUS_Z] > p[MINUS_Z])


@pytest.mark.parametrize("name", MODELS)
@given(m=mach, b=incidence)
def test_positive_beta_loads_plus_y(name: str, m: float, b: float) -> None:
    p = _p(MODELS[name], m, 0.0, b)
    assert np.all(p[PLUS_Y] > p[MINUS_Y])


@pytest.mark.parametrize("name", MODELS)
@given(m=mach)
def test_zero_incidence_is_axisymmetric(name: str, m: float) -> None:
    p = _p(MODELS[name], m, 0.0, 0.0)
    for ring in ([1, 2, 3, 4], [5, 6, 7, 8]):
        np.testing.assert_allclose(p[ring], p[ring[0]], rtol=1e-13)


@pytest.mark.parametrize("name", MODELS)
@given(
    m=mach,
    clock=st.floats(min_value=-np.pi, max_value=np.pi),
    r=st.floats(min_value=1e-10, max_value=1e-3),
)
def test_continuous_through_zero_total_angle(name: str, m: float, clock: float, r: float) -> None:
    # Approaching alpha_t = 0 from any direction the pressures tend to the
    # axisymmetric value, at a rate bounded by the largest slope (Lipschitz).
    a, b = alpha_beta_from_total(r, clock)
    p0 = _p(MODELS[name], m, 0.0, 0.0)
    p = _p(MODELS[name], m, float(a), float(b))
    q = 0.7 * 1.0e5 * m * m
    assert np.all(np.abs(p - p0) <= 3.0 * q * r)


@pytest.mark.parametrize("name", MODELS)
@settings(max_examples=60)
@given(
    m=mach,
    at=st.floats(min_value=0.0, max_value=np.radians(35.0)),
    pw=st.floats(min_value=-np.pi, max_value=np.pi),
    shift=st.floats(min_value=-np.pi, max_value=np.pi),
    cone=st.floats(min_value=0.5, max_value=24.0),
    clock=st.floats(min_value=0.0, max_value=360.0),
)
def test_only_clock_relative_to_wind_matters(
    name: str, m: float, at: float, pw: float, shift: float, cone: float, clock: float
) -> None:
    # Rotating the wind and the tap by the same clock angle leaves Cp unchanged.
    lay = layout_at([cone, cone], [clock, clock + np.degrees(shift)])
    model: PressureModel
    if name == "series":
        model = default_series(lay)
    elif name == "newtonian":
        model = NewtonianPressureModel(lay)
    else:
        model = fads_model(lay)
    a1, b1 = alpha_beta_from_total(at, pw)
    a2, b2 = alpha_beta_from_total(at, pw + shift)
    cp1 = model.cp(a1 * 0 + m, a1, b1)[0]
    cp2 = model.cp(a2 * 0 + m, a2, b2)[0]
    assert abs(cp1[0] - cp2[1]) <= 1e-11
