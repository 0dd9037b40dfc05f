"""The thesis's angle conventions (eq. 3.1, §5.3, eq. 5.3) against ours."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cevkf.anchoring import read_wind_tunnel_points
from cevkf.core import thesis
from cevkf.core.angles import total_angle_of_attack, velocity_direction, wind_clock_angle
from cevkf.errors import InputError


def _flows(n: int = 500, limit: float = 0.6):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(11)
    return rng.uniform(-limit, limit, n), rng.uniform(-limit, limit, n)


def test_conversions_round_trip() -> None:
    x = np.linspace(-3.1, 3.1, 41)
    np.testing.assert_allclose(thesis.clock_from_thesis(thesis.thesis_clock(x)), x, atol=1e-12)
    np.testing.assert_allclose(thesis.wind_clock_from_thesis(thesis.thesis_psi(x)), x, atol=1e-12)


def test_section5_relations_are_the_cross_flow_measured_from_z() -> None:
    a, b = _flows()
    v = velocity_direction(a, b)
    at = total_angle_of_attack(a, b)
    psi = thesis.thesis_psi(wind_clock_angle(a, b))
    got = thesis.section5_alpha_beta(at, psi)
    want = thesis.section5_from_velocity(v)
    np.testing.assert_allclose(got, want, atol=1e-12)
    # with psi = -phi_w (the old reading) they do not hold
    wrong = thesis.section5_alpha_beta(at, -wind_clock_angle(a, b))
    assert np.max(np.abs(wrong[0] - want[0])) > 0.1


def test_section5_angles_agree_with_eq_3_1_to_second_order() -> None:
    for scale in (0.1, 0.05):
        a, b = _flows(200, scale)
        a5, b5 = thesis.section5_from_velocity(velocity_direction(a, b))
        err = max(np.max(np.abs(a5 - a)), np.max(np.abs(b5 - b)))
        assert err < 0.6 * scale**3  # asin vs atan of the same plane: third order


def test_eq_5_3_clock_term_is_ours_tap_by_tap() -> None:
    a, b = _flows()
    phi_w = wind_clock_angle(a, b)
    psi = thesis.thesis_psi(phi_w)
    for clock in np.radians([0.0, 90.0, 180.0, 270.0, 33.0]):
        ours = np.cos(clock - phi_w)
        theirs = np.cos(thesis.thesis_clock(clock) + psi)
        np.testing.assert_allclose(theirs, ours, atol=1e-12)
        np.testing.assert_allclose(
            np.cos(2 * (thesis.thesis_clock(clock) + psi)), np.cos(2 * (clock - phi_w)), atol=1e-12
        )


def test_windward_taps_of_pure_pitch_and_pure_yaw() -> None:
    # alpha > 0, beta = 0: psi = 0 and the windward thesis clock 0 is our +z tap (phi = 90 deg)
    assert thesis.thesis_psi(wind_clock_angle(0.2, 0.0)) == pytest.approx(0.0)
    assert thesis.clock_from_thesis(0.0) == pytest.approx(np.pi / 2)
    # beta > 0, alpha = 0: psi = 90 deg, the windward thesis clock -90 deg is our +y tap
    assert thesis.thesis_psi(wind_clock_angle(0.0, 0.2)) == pytest.approx(np.pi / 2)
    assert thesis.clock_from_thesis(-np.pi / 2) == pytest.approx(0.0)


def test_anchoring_reads_points_in_the_thesis_convention(tmp_path: Path) -> None:
    ours = tmp_path / "ours.csv"
    ours.write_text(
        "mach,cone_deg,alpha_t_deg,clock_deg,cp\n0.5,19.45,10,40,1.1\n0.5,19.45,10,-170,0.4\n"
    )
    theirs = tmp_path / "theirs.csv"
    theirs.write_text(
        "mach,cone_deg,alpha_t_deg,clock_thesis_deg,psi_thesis_deg,cp\n"
        "0.5,19.45,10,30,10,1.1\n0.5,19.45,10,-180,10,0.4\n"
    )
    a = read_wind_tunnel_points(ours)[0]
    b = read_wind_tunnel_points(theirs)[0]
    np.testing.assert_allclose(b.clock_rad, a.clock_rad)
    np.testing.assert_allclose(b.cp, a.cp)
    pitch = tmp_path / "pitch.csv"  # no psi: the sting pitches nose up, psi = 0
    pitch.write_text("mach,cone_deg,alpha_t_deg,clock_thesis_deg,cp\n0.5,19.45,10,40,1.1\n")
    np.testing.assert_allclose(read_wind_tunnel_points(pitch)[0].clock_rad, np.radians([40.0]))
    both = tmp_path / "both.csv"
    both.write_text("mach,cone_deg,alpha_t_deg,clock_deg,clock_thesis_deg,cp\n0.5,19.45,10,1,1,1\n")
    with pytest.raises(InputError, match="not both"):
        read_wind_tunnel_points(both)
