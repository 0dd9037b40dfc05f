"""A pressure truth whose departure from the table has a random form (``perturbed``).

Real blunt-body pressure distributions depart from Newtonian theory, and from
any database, in shapes nobody knows in advance: shoulder expansion, sonic-line
movement, upwash, all varying with Mach. The estimators know two such forms
(the FADS epsilon and the stagnation-point shift); a truth drawn only from
those would test them against themselves. This truth adds to the estimators'
default table a smooth random function of each tap's Newtonian impact cosine
``u = cos eta`` and of Mach,

    Cp = Cp_table(M, alpha, beta) + Cp_max(M) d(u, M),
    d(u, M) = u^2 sum_ij c_ij T_i(2 u - 1) T_j(s(M)),

``T`` Chebyshev polynomials of degree 0-8 in ``u`` and 0-3 in the Mach
coordinate ``s = 2 (M - M_LO) / (M_HI - M_LO) - 1`` (clipped to [-1, 1], so the
form is constant beyond the range), ``c_ij ~ N(0, 1) / ((1 + i)^1.5 (1 + j))``
drawn from the shot's own ``model_error`` stream, and the whole scaled so that
``max |d|`` over ``u`` in [cos 60 deg, 1] and the Mach range is the size asked
for (``pressure.model_error_pct_cp_max``, % of ``Cp_max``). The factor ``u^2``
takes the departure to zero towards the shadow, where Newtonian ``Cp`` is zero.

The basis is not the estimators': their epsilon is ``sin^2 eta`` at a few
Mach knots with a cubic Hermite blend between them, and their shift a scale of
the flow angles; a draw here has components of both and of many other shapes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import chebyshev as cheb
from numpy.typing import ArrayLike

from cevkf.core.flow import cp_max_and_derivative
from cevkf.core.newtonian import impact_cosine
from cevkf.core.types import FloatArray
from cevkf.pressure import CpTuple, OverBase, PressureModel

DEGREE_U = 8
DEGREE_MACH = 3
MACH_LO, MACH_HI = 0.3, 3.0
# The impact cosines a forebody tap sees (eta up to 60 deg): where the size is set.
U_MIN = 0.5


@dataclass(frozen=True)
class Departure:
    """The random form: Chebyshev coefficients ``c_ij`` (DEGREE_U + 1, DEGREE_MACH + 1).

    ``pct_cp_max``: its size, ``max |d|`` in % of ``Cp_max`` (the coefficients are
    already scaled to it).
    """

    coefficients: FloatArray
    pct_cp_max: float

    def value(self, u: FloatArray, mach: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``d(u, M)`` with its partials ``dd/du`` and ``dd/dM`` (broadcast shapes)."""
        u = np.asarray(u, dtype=float)
        m = np.asarray(mach, dtype=float)
        span = MACH_HI - MACH_LO
        s_raw = 2.0 * (m - MACH_LO) / span - 1.0
        s = np.clip(s_raw, -1.0, 1.0)
        ds_dm = np.where(np.abs(s_raw) < 1.0, 2.0 / span, 0.0)
        x, s = np.broadcast_arrays(2.0 * u - 1.0, s)
        c = self.coefficients
        g = cheb.chebval2d(x, s, c)
        g_x = cheb.chebval2d(x, s, cheb.chebder(c, axis=0))
        g_s = cheb.chebval2d(x, s, cheb.chebder(c, axis=1))
        d = u * u * g
        d_u = 2.0 * u * g + u * u * 2.0 * g_x
        d_m = u * u * g_s * ds_dm
        return d, d_u, d_m

    def as_dict(self) -> dict[str, object]:
        """What the shot's ``simulation`` section records."""
        return {
            "model": "Cp = Cp_table + Cp_max(M) u^2 sum_ij c_ij T_i(2u - 1) T_j(s), u = cos eta, "
            f"s = 2 (M - {MACH_LO:g}) / {MACH_HI - MACH_LO:g} - 1 clipped to [-1, 1]",
            "pct_cp_max": self.pct_cp_max,
            "coefficients": self.coefficients.tolist(),
        }


def draw_departure(pct_cp_max: float, rng: np.random.Generator) -> Departure:
    """One random form of size ``pct_cp_max`` (% of Cp_max, the largest ``|d|``)."""
    i = np.arange(DEGREE_U + 1)[:, None]
    j = np.arange(DEGREE_MACH + 1)[None, :]
    c = rng.standard_normal((DEGREE_U + 1, DEGREE_MACH + 1)) / ((1.0 + i) ** 1.5 * (1.0 + j))
    unit = Departure(c, 1.0)
    uu, mm = np.meshgrid(np.linspace(U_MIN, 1.0, 101), np.linspace(MACH_LO, MACH_HI, 55))
    peak = float(np.max(np.abs(unit.value(uu, mm)[0])))
    return Departure(c * (pct_cp_max / 100.0 / peak), float(pct_cp_max))


@dataclass(frozen=True)
class PerturbedPressureModel(OverBase):
    """A pressure model plus a :class:`Departure` of random form (the ``perturbed`` truth)."""

    base: PressureModel
    departure: Departure

    def cp(self, mach: ArrayLike, alpha_rad: ArrayLike, beta_rad: ArrayLike) -> CpTuple:
        """The base model's ``Cp`` and partials plus ``Cp_max d(cos eta, M)``'s."""
        cp, dm, da, db = self.base.cp(mach, alpha_rad, beta_rad)
        m = np.asarray(mach, dtype=float)[..., None]
        lay = self.layout
        ce, ce_a, ce_b = impact_cosine(alpha_rad, beta_rad, lay.cone_rad, lay.clock_rad)
        inside = ce > 0.0
        u = np.clip(ce, 0.0, 1.0)
        d, d_u, d_m = self.departure.value(u, m)
        d_u = np.where(inside, d_u, 0.0)
        cmax, dcmax = cp_max_and_derivative(m, self.gamma)
        return (
            cp + cmax * d,
            dm + dcmax * d + cmax * d_m,
            da + cmax * d_u * ce_a,
            db + cmax * d_u * ce_b,
        )


__all__ = ["Departure", "PerturbedPressureModel", "draw_departure"]
