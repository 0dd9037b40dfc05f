"""Attitude from magnetometers and gyros, and radar velocity into body axes (thesis §3.1).

The thesis's chain of frames, all right-handed:

* **range**: x downrange (the gun's azimuth), y up, z drift;
* **NED**: north, east, down;
* **B** (magnetic): z along the Earth's field, x the north axis projected onto
  the plane normal to it (eq. 3.2), so that the field is ``(0, 0, 1)``;
* **body**: x along the axis out through the heat shield (``docs/conventions.md``).

Direction cosine matrices map components: ``a_to = C @ a_from``.

* eq. 3.1, range -> NED for a gun azimuth ``gamma`` (from north towards east);
* eq. 3.2, NED -> B for declination ``delta`` (east of north) and
  inclination ``i`` (below the horizontal);
* eq. 3.3, B -> body, the 3-2-1 sequence ``psi`` (about z), ``theta`` (y),
  ``phi`` (x).

From the normalised body-axis field ``b = C_B->body (0, 0, 1)``:
``theta = asin(-b_x)``, ``phi = atan2(b_y, b_z)``; ``psi`` (the rotation about
the field) is not seen by the magnetometers and is integrated from the gyros,
``psi' = (q sin phi + r cos phi) / cos theta``, from an unknown ``psi0``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from cevkf.core.types import FloatArray


def dcm_range_to_ned(azimuth_rad: float) -> FloatArray:
    """Thesis eq. 3.1: range-frame components -> NED components, gun azimuth ``gamma`` (rad)."""
    c, s = np.cos(azimuth_rad), np.sin(azimuth_rad)
    return np.array([[c, 0.0, -s], [s, 0.0, c], [0.0, -1.0, 0.0]])


def dcm_ned_to_mag(declination_rad: float, inclination_rad: float) -> FloatArray:
    """Thesis eq. 3.2: NED components -> magnetic-frame (B) components."""
    cd, sd = np.cos(declination_rad), np.sin(declination_rad)
    ci, si = np.cos(inclination_rad), np.sin(inclination_rad)
    return np.array([[cd * si, sd * si, -ci], [-sd, cd, 0.0], [cd * ci, sd * ci, si]])


def dcm_321(psi_rad: ArrayLike, theta_rad: ArrayLike, phi_rad: ArrayLike) -> FloatArray:
    """Thesis eq. 3.3: the 3-2-1 DCM (B -> body) ``(..., 3, 3)`` of Euler angles (rad)."""
    ps, th, ph = np.broadcast_arrays(
        np.asarray(psi_rad, dtype=float),
        np.asarray(theta_rad, dtype=float),
        np.asarray(phi_rad, dtype=float),
    )
    cps, sps = np.cos(ps), np.sin(ps)
    cth, sth = np.cos(th), np.sin(th)
    cph, sph = np.cos(ph), np.sin(ph)
    out = np.empty((*ps.shape, 3, 3))
    out[..., 0, 0] = cps * cth
    out[..., 0, 1] = sps * cth
    out[..., 0, 2] = -sth
    out[..., 1, 0] = cps * sth * sph - sps * cph
    out[..., 1, 1] = sps * sth * sph + cps * cph
    out[..., 1, 2] = cth * sph
    out[..., 2, 0] = cps * sth * cph + sps * sph
    out[..., 2, 1] = sps * sth * cph - cps * sph
    out[..., 2, 2] = cth * cph
    return out


def tilt_from_field(field_body: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``theta = asin(-b_x)``, ``phi = atan2(b_y, b_z)`` (rad) of body-axis field ``(..., 3)``.

    The field is normalised first, so its magnitude and unit do not matter.
    """
    f = np.asarray(field_body, dtype=float)
    b = f / np.linalg.norm(f, axis=-1, keepdims=True)
    theta = np.arcsin(np.clip(-b[..., 0], -1.0, 1.0))
    phi = np.arctan2(b[..., 1], b[..., 2])
    return np.asarray(theta, dtype=float), np.asarray(phi, dtype=float)


def heading_rate(
    q_rad_s: ArrayLike, r_rad_s: ArrayLike, theta_rad: ArrayLike, phi_rad: ArrayLike
) -> FloatArray:
    """``psi' = (q sin phi + r cos phi) / cos theta`` (rad/s), the 3-2-1 kinematics."""
    q = np.asarray(q_rad_s, dtype=float)
    r = np.asarray(r_rad_s, dtype=float)
    th = np.asarray(theta_rad, dtype=float)
    ph = np.asarray(phi_rad, dtype=float)
    return np.asarray((q * np.sin(ph) + r * np.cos(ph)) / np.cos(th), dtype=float)


def cumulative_trapezoid(t_s: FloatArray, rate: FloatArray) -> FloatArray:
    """Integral of ``rate`` from ``t_s[0]`` to every ``t_s`` (trapezoidal rule), 0 at the start."""
    dt = np.diff(t_s)
    inc = 0.5 * dt * (rate[1:] + rate[:-1])
    out: FloatArray = np.concatenate(([0.0], np.cumsum(inc)))
    return out


def euler_from_dcm(dcm: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """3-2-1 Euler angles ``(psi, theta, phi)`` (rad) of DCMs ``(..., 3, 3)``.

    The inverse of :func:`dcm_321` for ``|theta| < pi/2``.
    """
    c = np.asarray(dcm, dtype=float)
    theta = np.arcsin(np.clip(-c[..., 0, 2], -1.0, 1.0))
    psi = np.arctan2(c[..., 0, 1], c[..., 0, 0])
    phi = np.arctan2(c[..., 1, 2], c[..., 2, 2])
    return np.asarray(psi), np.asarray(theta), np.asarray(phi)
