from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from cevkf.core.angles import (
    alpha_beta_from_total,
    alpha_beta_from_velocity,
    tap_normals,
    total_angle_of_attack,
    velocity_direction,
    wind_clock_angle,
)

angle = st.floats(min_value=-1.2, max_value=1.2)


@given(angle, angle)
def test_total_angle_matches_acos_definition(a: float, b: float) -> None:
    at = total_angle_of_attack(a, b)
    assert abs(np.cos(at) - np.cos(a) * np.cos(b)) < 1e-14


@given(angle, angle)
def test_round_trip_through_total_and_clock(a: float, b: float) -> None:
    at = total_angle_of_attack(a, b)
    pw = wind_clock_angle(a, b)
    a2, b2 = alpha_beta_from_total(at, pw)
    assert abs(a2 - a) < 1e-12
    assert abs(b2 - b) < 1e-12


@given(angle, angle, st.floats(min_value=1.0, max_value=2000.0))
def test_velocity_round_trip(a: float, b: float, speed: float) -> None:
    v = speed * velocity_direction(a, b)
    a2, b2 = alpha_beta_from_velocity(v)
    assert abs(a2 - a) < 1e-12
    assert abs(b2 - b) < 1e-12
    # alpha = atan2(w, u), beta = asin(v / V)
    assert abs(np.arctan2(v[2], v[0]) - a) < 1e-12


def test_small_total_angle_keeps_precision() -> None:
    # acos(cos a cos b) loses half the digits near zero; atan2 does not.
    assert total_angle_of_attack(1e-9, 0.0) == 1e-9
    assert abs(total_angle_of_attack(3e-9, 4e-9) - 5e-9) < 1e-22


def test_clock_angle_convention() -> None:
    # Positive alpha puts the wind on +z (clock 90 deg); positive beta on +y (clock 0).
    assert np.isclose(wind_clock_angle(0.2, 0.0), np.pi / 2)
    assert np.isclose(wind_clock_angle(0.0, 0.2), 0.0)
    n = tap_normals(np.radians([0.0, 20.0, 20.0]), np.radians([0.0, 0.0, 90.0]))
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    assert n[1, 1] > 0 and abs(n[1, 2]) < 1e-15
    assert n[2, 2] > 0 and abs(n[2, 1]) < 1e-15
