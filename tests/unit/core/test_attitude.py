"""Thesis eqs. 3.1-3.3 against closed forms and finite differences."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from cevkf.core import attitude as att


def test_dcms_are_rotations() -> None:
    for c in (
        att.dcm_range_to_ned(0.7),
        att.dcm_ned_to_mag(0.2, 1.0),
        att.dcm_321(0.3, -0.4, 2.0),
    ):
        np.testing.assert_allclose(c @ c.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(c) > 0.999


def test_field_is_the_magnetic_z_axis() -> None:
    # Field of declination d, inclination i in NED: (cos i cos d, cos i sin d, sin i).
    d, i = np.radians(10.0), np.radians(60.0)
    ned = np.array([np.cos(i) * np.cos(d), np.cos(i) * np.sin(d), np.sin(i)])
    np.testing.assert_allclose(att.dcm_ned_to_mag(d, i) @ ned, [0, 0, 1], atol=1e-14)
    # Range frame (x downrange at azimuth g, y up, z drift): north = (cos g, 0, -sin g).
    g = np.radians(45.0)
    c = att.dcm_range_to_ned(g)
    np.testing.assert_allclose(c @ [np.cos(g), 0.0, -np.sin(g)], [1, 0, 0], atol=1e-14)
    np.testing.assert_allclose(c @ [0.0, 1.0, 0.0], [0, 0, -1], atol=1e-14)  # up


def test_321_matches_an_independent_rotation_library_and_tilt_inverts_it() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        psi, theta, phi = rng.uniform(-np.pi, np.pi), rng.uniform(-1.4, 1.4), rng.uniform(-3, 3)
        # B -> body components = transpose of the body attitude's rotation matrix
        ref = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix().T
        c = att.dcm_321(psi, theta, phi)
        np.testing.assert_allclose(c, ref, atol=1e-12)
        th, ph = att.tilt_from_field(3.7 * c @ [0.0, 0.0, 1.0])
        np.testing.assert_allclose([th, ph], [theta, phi], atol=1e-12)
        np.testing.assert_allclose(att.euler_from_dcm(c), [psi, theta, phi], atol=1e-12)


def test_heading_rate_matches_finite_differences_of_a_spinning_coning_body() -> None:
    # Body rates w(t) (p spin, q and r coning); attitude from the exact exponential map.
    t = np.linspace(0.0, 0.2, 20001)
    w = np.stack([20.0 + 0 * t, 6.0 * np.cos(9 * t), 6.0 * np.sin(9 * t)], axis=-1)
    rot = [Rotation.from_euler("ZYX", [0.4, 0.3, -0.2])]
    for k in range(t.size - 1):
        mid = 0.5 * (w[k] + w[k + 1])
        rot.append(rot[-1] * Rotation.from_rotvec(mid * (t[k + 1] - t[k])))
    c = np.stack([r.as_matrix().T for r in rot])  # B -> body
    psi, theta, phi = att.euler_from_dcm(c)
    psi = np.unwrap(psi)
    rate = att.heading_rate(w[:, 1], w[:, 2], theta, phi)
    integrated = psi[0] + att.cumulative_trapezoid(t, rate)
    np.testing.assert_allclose(integrated, psi, atol=2e-5)
