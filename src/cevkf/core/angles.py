"""Flight-angle relations in body axes.

Conventions (see ``docs/conventions.md``):

* Body x along the axis of symmetry, out through the heat shield; y, z
  complete a right-handed set.
* ``(u, v, w)`` is the vehicle's velocity relative to the air, in body axes.
  ``alpha = atan2(w, u)``, ``beta = asin(v / V)``, so
  ``(u, v, w) / V = (cos a cos b, sin b, sin a cos b)``.
* Total angle of attack ``alpha_t = acos(cos a cos b)``; wind clock angle
  ``phi_w = atan2(w, v)``, the direction of the cross-flow in the body y-z
  plane measured from +y towards +z. The thesis writes ``cos(phi + psi)`` where
  we write ``cos(phi - phi_w)``, with its ``psi = pi/2 - phi_w`` and its clock
  angle ``phi - pi/2`` (:mod:`cevkf.core.thesis`).
* A tap's clock angle ``phi`` is measured the same way (from +y towards +z),
  its cone angle ``lambda`` from +x; its outward normal is
  ``(cos lambda, sin lambda cos phi, sin lambda sin phi)``.

``phi_w`` is undefined at ``alpha_t = 0``; everything downstream is written in
terms of the cross-flow components ``(sin b, sin a cos b)``, which are not.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from cevkf.core.types import FloatArray


def total_angle_of_attack(alpha_rad: ArrayLike, beta_rad: ArrayLike) -> FloatArray:
    """Total angle of attack ``alpha_t = acos(cos a cos b)`` in rad, in [0, pi].

    Computed as ``atan2(sin alpha_t, cos alpha_t)`` so that it keeps full
    precision near zero, where ``acos`` loses half the digits.
    """
    a = np.asarray(alpha_rad, dtype=float)
    b = np.asarray(beta_rad, dtype=float)
    cb = np.cos(b)
    s = np.hypot(np.sin(b), np.sin(a) * cb)
    return np.asarray(np.arctan2(s, np.cos(a) * cb), dtype=float)


def wind_clock_angle(alpha_rad: ArrayLike, beta_rad: ArrayLike) -> FloatArray:
    """Wind clock angle ``phi_w = atan2(w, v)`` in rad, in (-pi, pi]; 0 at ``alpha_t = 0``."""
    a = np.asarray(alpha_rad, dtype=float)
    b = np.asarray(beta_rad, dtype=float)
    return np.asarray(np.arctan2(np.sin(a) * np.cos(b), np.sin(b)), dtype=float)


def alpha_beta_from_total(
    alpha_t_rad: ArrayLike, phi_w_rad: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Angle of attack and sideslip from total angle of attack and wind clock angle.

    Inverse of (:func:`total_angle_of_attack`, :func:`wind_clock_angle`) for
    ``alpha_t`` in [0, pi/2).

    Returns
    -------
    alpha_rad, beta_rad : ndarray
        ``beta = asin(sin alpha_t cos phi_w)``,
        ``alpha = atan2(sin alpha_t sin phi_w, cos alpha_t)``.
    """
    at = np.asarray(alpha_t_rad, dtype=float)
    pw = np.asarray(phi_w_rad, dtype=float)
    st = np.sin(at)
    beta = np.arcsin(np.clip(st * np.cos(pw), -1.0, 1.0))
    alpha = np.arctan2(st * np.sin(pw), np.cos(at))
    return np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float)


def velocity_direction(alpha_rad: ArrayLike, beta_rad: ArrayLike) -> FloatArray:
    """Unit velocity ``(u, v, w) / V`` in body axes, stacked on the last axis."""
    a = np.asarray(alpha_rad, dtype=float)
    b = np.asarray(beta_rad, dtype=float)
    cb = np.cos(b)
    return np.stack(np.broadcast_arrays(np.cos(a) * cb, np.sin(b), np.sin(a) * cb), axis=-1)


def alpha_beta_from_velocity(velocity_body: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Angle of attack and sideslip (rad) from body-axis air-relative velocity ``(..., 3)`` m/s."""
    vel = np.asarray(velocity_body, dtype=float)
    u, v, w = vel[..., 0], vel[..., 1], vel[..., 2]
    speed = np.sqrt(u * u + v * v + w * w)
    alpha = np.arctan2(w, u)
    beta = np.arcsin(np.clip(v / speed, -1.0, 1.0))
    return np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float)


def tap_normals(cone_rad: ArrayLike, clock_rad: ArrayLike) -> FloatArray:
    """Outward unit normals ``(n_taps, 3)`` of taps at cone angle ``lambda`` and clock ``phi``."""
    lam = np.asarray(cone_rad, dtype=float)
    phi = np.asarray(clock_rad, dtype=float)
    sl = np.sin(lam)
    return np.stack(np.broadcast_arrays(np.cos(lam), sl * np.cos(phi), sl * np.sin(phi)), axis=-1)
