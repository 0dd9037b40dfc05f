"""Capsule aerodynamic force and moment in body axes, vectorised over instants.

Sign conventions (body axes, see ``docs/conventions.md``): the normal force
pushes the body away from the windward side, ``F_yz = -q S CN (v, w)/|(v, w)|``;
the static moment ``q S d Cm_alpha aT (0, sin a cos b, -sin b)/sin aT`` turns
the nose into the wind for ``Cm_alpha < 0``; a radial CG offset ``z_cg`` adds
``-r_cg x F`` and trims the vehicle at ``aT ~ -CA z_cg / (d Cm_alpha)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import PchipInterpolator

from cevkf.core.types import FloatArray
from cevkf.sim.config import AeroConfig, VehicleConfig


@dataclass(frozen=True)
class AeroModel:
    """Interpolants of the coefficient tables and the reference geometry."""

    ca0: PchipInterpolator
    ca_alpha2_per_rad2: float
    cn_alpha: PchipInterpolator
    cm_alpha: PchipInterpolator
    cmq: PchipInterpolator
    clp: float
    area_m2: float
    diameter_m: float
    cg_offset_m: FloatArray

    @classmethod
    def from_config(cls, aero: AeroConfig, vehicle: VehicleConfig) -> AeroModel:
        """Build the interpolants (PCHIP: monotone, C1, no overshoot)."""
        m = np.asarray(aero.mach, dtype=float)
        n = m.shape[0]
        for name in ("ca0", "cn_alpha_per_rad", "cm_alpha_per_rad", "cmq_per_rad"):
            if len(getattr(aero, name)) != n:
                raise ValueError(
                    f"aero.{name} has {len(getattr(aero, name))} values for {n} Mach points"
                )
        d = vehicle.diameter_m
        return cls(
            PchipInterpolator(m, aero.ca0, extrapolate=True),
            aero.ca_alpha2_per_rad2,
            PchipInterpolator(m, aero.cn_alpha_per_rad, extrapolate=True),
            PchipInterpolator(m, aero.cm_alpha_per_rad, extrapolate=True),
            PchipInterpolator(m, aero.cmq_per_rad, extrapolate=True),
            aero.clp_per_rad,
            float(np.pi * d * d / 4.0),
            d,
            np.array([0.0, 0.0, vehicle.cg_offset_z_m]),
        )

    def force_moment(
        self,
        v_air_body: ArrayLike,
        omega_body: ArrayLike,
        rho_kg_m3: ArrayLike,
        a_m_s: ArrayLike,
    ) -> tuple[FloatArray, FloatArray]:
        """Aerodynamic force (N) and moment about the CG (N m), body axes, ``(..., 3)``.

        Parameters
        ----------
        v_air_body : array_like, (..., 3)
            Vehicle velocity relative to the air, body axes (m/s).
        omega_body : array_like, (..., 3)
            Body angular velocity ``(p, q, r)`` (rad/s).
        rho_kg_m3, a_m_s : array_like
            Ambient density and speed of sound.
        """
        v = np.asarray(v_air_body, dtype=float)
        om = np.asarray(omega_body, dtype=float)
        speed = np.linalg.norm(v, axis=-1)
        mach = speed / np.asarray(a_m_s, dtype=float)
        qbar = 0.5 * np.asarray(rho_kg_m3, dtype=float) * speed * speed
        c0 = v[..., 0] / speed
        xi = v[..., 1] / speed
        zeta = v[..., 2] / speed
        s = np.hypot(xi, zeta)
        at = np.arctan2(s, c0)
        g = np.where(s > 1e-12, at / np.where(s > 1e-12, s, 1.0), 1.0)  # aT / sin aT
        ca = self.ca0(mach) * np.maximum(1.0 - self.ca_alpha2_per_rad2 * at * at, 0.05)
        cn = self.cn_alpha(mach) * g  # CN_alpha aT / sin aT, times (xi, zeta) below
        qs = qbar * self.area_m2
        force = np.stack([-qs * ca, -qs * cn * xi, -qs * cn * zeta], axis=-1)
        qsd = qs * self.diameter_m
        cm = self.cm_alpha(mach) * g
        damp = qsd * self.diameter_m / (2.0 * speed)
        moment = np.stack(
            [
                damp * self.clp * om[..., 0],
                qsd * cm * zeta + damp * self.cmq(mach) * om[..., 1],
                -qsd * cm * xi + damp * self.cmq(mach) * om[..., 2],
            ],
            axis=-1,
        )
        moment = moment - np.cross(self.cg_offset_m, force)
        return force, moment

    def trim_alpha_t(self, mach: float) -> float:
        """Static trim total angle of attack (rad) at ``mach`` (pitch-plane balance)."""
        from scipy.optimize import brentq

        z = float(self.cg_offset_m[2])
        if z == 0.0:
            return 0.0

        def balance(at: float) -> float:
            # Pitch moment per q S d at alpha = aT, beta = 0 about the CG: the axial
            # force acts along the axis, an arm z_cg from the CG; the normal force
            # (along z) passes through the CG's station and adds no pitch moment.
            ca = float(self.ca0(mach)) * max(1.0 - self.ca_alpha2_per_rad2 * at * at, 0.05)
            return float(self.cm_alpha(mach)) * at + (z / self.diameter_m) * ca

        return float(brentq(balance, 1e-9, 1.2))
