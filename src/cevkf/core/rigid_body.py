"""Quaternion kinematics and rigid-body dynamics, vectorised and unit-agnostic (SI here).

Quaternions are scalar-first ``(w, x, y, z)`` and rotate body vectors into the
reference (range) frame: ``v_ref = R(q) v_body``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from cevkf.core.types import FloatArray


def quat_multiply(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Hamilton product ``a ⊗ b`` of quaternions ``(..., 4)``."""
    qa = np.asarray(a, dtype=float)
    qb = np.asarray(b, dtype=float)
    aw, ax, ay, az = qa[..., 0], qa[..., 1], qa[..., 2], qa[..., 3]
    bw, bx, by, bz = qb[..., 0], qb[..., 1], qb[..., 2], qb[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_to_dcm(q: ArrayLike) -> FloatArray:
    """Rotation matrices ``(..., 3, 3)`` body -> reference of unit quaternions ``(..., 4)``.

    The quaternion is normalised first, so integration drift in its norm does
    not leak into the attitude.
    """
    qq = np.asarray(q, dtype=float)
    qq = qq / np.linalg.norm(qq, axis=-1, keepdims=True)
    w, x, y, z = qq[..., 0], qq[..., 1], qq[..., 2], qq[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quat_from_axis_angle(axis: ArrayLike, angle_rad: ArrayLike) -> FloatArray:
    """Unit quaternion of a rotation by ``angle_rad`` about ``axis`` (need not be unit)."""
    ax = np.asarray(axis, dtype=float)
    ax = ax / np.linalg.norm(ax, axis=-1, keepdims=True)
    half = 0.5 * np.asarray(angle_rad, dtype=float)
    return np.concatenate([np.cos(half)[..., None], np.sin(half)[..., None] * ax], axis=-1)


def body_to_ref(q: ArrayLike, v_body: ArrayLike) -> FloatArray:
    """Rotate body-frame vectors ``(..., 3)`` into the reference frame."""
    out: FloatArray = np.einsum("...ij,...j->...i", quat_to_dcm(q), np.asarray(v_body, dtype=float))
    return out


def ref_to_body(q: ArrayLike, v_ref: ArrayLike) -> FloatArray:
    """Rotate reference-frame vectors ``(..., 3)`` into the body frame."""
    out: FloatArray = np.einsum("...ji,...j->...i", quat_to_dcm(q), np.asarray(v_ref, dtype=float))
    return out


def quat_derivative(q: ArrayLike, omega_body: ArrayLike) -> FloatArray:
    """``dq/dt = q ⊗ (0, omega) / 2`` for body angular velocity ``omega`` (rad/s)."""
    om = np.asarray(omega_body, dtype=float)
    pure = np.concatenate([np.zeros((*om.shape[:-1], 1)), om], axis=-1)
    return 0.5 * quat_multiply(q, pure)


def euler_rate_derivative(
    omega_body: ArrayLike, moment_body: ArrayLike, inertia_diag: ArrayLike
) -> FloatArray:
    """Euler's equations ``I dw/dt = M - w x (I w)`` for principal inertia ``(Ix, Iy, Iz)``."""
    om = np.asarray(omega_body, dtype=float)
    inertia = np.asarray(inertia_diag, dtype=float)
    h = inertia * om
    out: FloatArray = (np.asarray(moment_body, dtype=float) - np.cross(om, h)) / inertia
    return out


def quat_to_euler_321(q: ArrayLike) -> FloatArray:
    """Yaw, pitch, roll (rad, ``(..., 3)``) of the 3-2-1 sequence, for display and truth files."""
    qq = np.asarray(q, dtype=float)
    qq = qq / np.linalg.norm(qq, axis=-1, keepdims=True)
    w, x, y, z = qq[..., 0], qq[..., 1], qq[..., 2], qq[..., 3]
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    return np.stack([yaw, pitch, roll], axis=-1)


def quat_from_dcm(dcm: ArrayLike) -> FloatArray:
    """Unit quaternion of a rotation matrix ``(3, 3)`` (Shepperd's method, stable)."""
    m = np.asarray(dcm, dtype=float)
    tr = np.trace(m)
    diag = np.diag(m)
    k = int(np.argmax([tr, *diag]))
    if k == 0:
        w = 0.5 * np.sqrt(1.0 + tr)
        q = [
            w,
            (m[2, 1] - m[1, 2]) / (4 * w),
            (m[0, 2] - m[2, 0]) / (4 * w),
            (m[1, 0] - m[0, 1]) / (4 * w),
        ]
    elif k == 1:
        x = 0.5 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [
            (m[2, 1] - m[1, 2]) / (4 * x),
            x,
            (m[0, 1] + m[1, 0]) / (4 * x),
            (m[0, 2] + m[2, 0]) / (4 * x),
        ]
    elif k == 2:
        y = 0.5 * np.sqrt(1.0 - m[0, 0] + m[1, 1] - m[2, 2])
        q = [
            (m[0, 2] - m[2, 0]) / (4 * y),
            (m[0, 1] + m[1, 0]) / (4 * y),
            y,
            (m[1, 2] + m[2, 1]) / (4 * y),
        ]
    else:
        z = 0.5 * np.sqrt(1.0 - m[0, 0] - m[1, 1] + m[2, 2])
        q = [
            (m[1, 0] - m[0, 1]) / (4 * z),
            (m[0, 2] + m[2, 0]) / (4 * z),
            (m[1, 2] + m[2, 1]) / (4 * z),
            z,
        ]
    out = np.asarray(q, dtype=float)
    out /= np.linalg.norm(out)
    return out if out[0] >= 0 else -out
