"""The thesis's angle conventions and their mapping onto ``docs/conventions.md``.

The thesis uses two sets of flight-angle relations:

* eq. 3.1 (the IMU/radar path): ``alpha = atan(w / u)``, ``beta = asin(v / V)``
  — exactly ours;
* §5.3 (the pressure model): ``alpha = asin(cos psi sin aT)``,
  ``beta = atan(tan aT sin psi)``, with the clock term ``cos(phi + psi)`` of
  eq. 5.3.

Reading the §5 relations as components of the cross-flow, ``sin aT cos psi``
is ``w / V`` and ``tan aT sin psi`` is ``v / u``: ``psi`` is measured from the
body's +z axis towards +y, and §5's alpha is ``asin(w / V)`` where eq. 3.1's
is ``atan(w / u)`` (and the other way round for beta) — the same pitch and
yaw planes, but the roles of arcsine and arctangent swapped; they agree to
second order in the angles.

With ``phi_w = atan2(w, v)`` (ours, from +y towards +z), ``psi = pi/2 - phi_w``.
The tap's clock angle: the wind tunnel varied alpha only, and the thesis's
figure 5.11 shows that pitch plane as "clock angle 0° and 180°" (the
horizontal plane as 90° and 270°), so its clock angle is measured from the
z axis; the windward tap is at ``phi + psi = 0``, i.e. at clock 0 for
``alpha > 0`` (the +z tap, ``docs/conventions.md``'s invariant) and at
``-pi/2`` for ``beta > 0`` (+y). Hence ``phi_thesis = phi - pi/2`` (from +z
towards -y, the same sense of rotation as ours), and
``phi_thesis + psi = phi - phi_w``: eq. 5.3's clock term is ours, term by
term. (``psi = -phi_w`` with an unshifted clock angle gives the same sum and
the same pressures; it contradicts the §5 relations, whose ``psi`` is zero in
pure pitch.)

All angles in radians.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from cevkf.core.types import FloatArray

HALF_PI = 0.5 * np.pi


def _wrap(x: FloatArray) -> FloatArray:
    """Into (-pi, pi]."""
    out: FloatArray = np.pi - np.mod(np.pi - np.asarray(x, dtype=float), 2.0 * np.pi)
    return out


def thesis_clock(clock_rad: ArrayLike) -> FloatArray:
    """The thesis's tap clock angle of a tap at our clock angle ``phi``: ``phi - pi/2``."""
    return _wrap(np.asarray(clock_rad, dtype=float) - HALF_PI)


def clock_from_thesis(thesis_clock_rad: ArrayLike) -> FloatArray:
    """Our clock angle of a tap at the thesis's clock angle: ``phi_thesis + pi/2``."""
    return _wrap(np.asarray(thesis_clock_rad, dtype=float) + HALF_PI)


def thesis_psi(phi_w_rad: ArrayLike) -> FloatArray:
    """The thesis's wind angle ``psi`` of our wind clock angle ``phi_w``: ``pi/2 - phi_w``."""
    return _wrap(HALF_PI - np.asarray(phi_w_rad, dtype=float))


def wind_clock_from_thesis(psi_rad: ArrayLike) -> FloatArray:
    """Our wind clock angle ``phi_w`` of the thesis's ``psi``: ``pi/2 - psi``."""
    return _wrap(HALF_PI - np.asarray(psi_rad, dtype=float))


def section5_alpha_beta(
    alpha_t_rad: ArrayLike, psi_rad: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """§5.3's ``alpha = asin(cos psi sin aT)``, ``beta = atan(tan aT sin psi)`` (rad)."""
    at = np.asarray(alpha_t_rad, dtype=float)
    ps = np.asarray(psi_rad, dtype=float)
    a = np.arcsin(np.clip(np.cos(ps) * np.sin(at), -1.0, 1.0))
    b = np.arctan2(np.sin(at) * np.sin(ps), np.cos(at))
    return np.asarray(a, dtype=float), np.asarray(b, dtype=float)


def section5_from_velocity(velocity_body: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """§5.3's angles of a body-axis velocity ``(..., 3)``: ``asin(w / V)``, ``atan(v / u)``."""
    vel = np.asarray(velocity_body, dtype=float)
    u, v, w = vel[..., 0], vel[..., 1], vel[..., 2]
    speed = np.sqrt(u * u + v * v + w * w)
    a = np.arcsin(np.clip(w / speed, -1.0, 1.0))
    b = np.arctan2(v, u)
    return np.asarray(a, dtype=float), np.asarray(b, dtype=float)
