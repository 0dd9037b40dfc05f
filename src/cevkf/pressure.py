"""Tap-pressure models: one interface, several sources of ``Cp``.

* :class:`SeriesPressureModel` — the thesis's seven-term series (eq. 5.3) with
  coefficients interpolated from an aero database; what the estimators use.
* :class:`NewtonianPressureModel` — exact (epsilon-)Newtonian theory; the truth
  of simulated shots.

Both return ``Cp`` and its analytic partial derivatives for arrays of
``(M, alpha, beta)`` of any shape ``S`` (instants, sigma points, ...), with the
tap axis last. :func:`tap_pressures` turns them into pascals (eq. 5.6).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import ArrayLike

from cevkf.core.flow import GAMMA_AIR
from cevkf.core.newtonian import EpsilonFn, fads_epsilon, newtonian_cp, zero_epsilon
from cevkf.core.pressure import pressure_from_cp_inplace
from cevkf.core.types import FloatArray
from cevkf.layouts import TapLayout

if TYPE_CHECKING:  # the compiled kernel (numba) is loaded only by the series model
    from cevkf.core.cpseries import MachSplines

CpTuple = tuple[FloatArray, FloatArray, FloatArray, FloatArray]


class PressureModel(Protocol):
    """What every pressure model offers."""

    @property
    def layout(self) -> TapLayout:
        """The taps this model predicts, in order."""
        ...

    @property
    def gamma(self) -> float:
        """Ratio of specific heats the model was built for."""
        ...

    def cp(self, mach: ArrayLike, alpha_rad: ArrayLike, beta_rad: ArrayLike) -> CpTuple:
        """``(cp, dcp_dmach, dcp_dalpha, dcp_dbeta)``, each of shape ``S + (n_taps,)``.

        The arrays are new and belong to the caller: :func:`tap_pressures`
        overwrites the three derivative arrays in place.
        """
        ...


@dataclass(frozen=True)
class SeriesPressureModel:
    """Eq. 5.3 with per-tap coefficient splines bound from an aero database."""

    layout: TapLayout
    splines: MachSplines
    gamma: float = GAMMA_AIR
    source: str = "custom"

    def cp(self, mach: ArrayLike, alpha_rad: ArrayLike, beta_rad: ArrayLike) -> CpTuple:
        """Seven-term series ``Cp`` and its partials; see :func:`cevkf.core.cpseries.cp_series`."""
        from cevkf.core.cpseries import cp_series

        return cp_series(self.splines, self.layout.clock_rad, mach, alpha_rad, beta_rad)

    @property
    def mach_range(self) -> tuple[float, float]:
        """Tabulated Mach interval; outside it the coefficients are extended linearly."""
        return self.splines.mach_range


@dataclass(frozen=True)
class NewtonianPressureModel:
    """Exact epsilon-Newtonian ``Cp`` (``eps = 0``: modified Newtonian)."""

    layout: TapLayout
    epsilon: EpsilonFn = field(default=zero_epsilon)
    gamma: float = GAMMA_AIR
    source: str = "newtonian"

    def cp(self, mach: ArrayLike, alpha_rad: ArrayLike, beta_rad: ArrayLike) -> CpTuple:
        """Exact Newtonian ``Cp`` and partials; see :func:`cevkf.core.newtonian.newtonian_cp`."""
        return newtonian_cp(
            mach,
            alpha_rad,
            beta_rad,
            self.layout.cone_rad,
            self.layout.clock_rad,
            gamma=self.gamma,
            epsilon=self.epsilon,
        )


class OverBase:
    """A model built on another: its taps and gas are the base model's (subclasses are
    frozen dataclasses with a ``base`` field)."""

    base: PressureModel

    @property
    def layout(self) -> TapLayout:
        """The base model's taps."""
        return self.base.layout

    @property
    def gamma(self) -> float:
        """The base model's ratio of specific heats."""
        return self.base.gamma


@dataclass(frozen=True)
class EpsilonCorrectedModel(OverBase):
    """A model plus the in-flight model-error terms of :mod:`cevkf.core.modelerror`.

    ``Cp + Cp_max(M) (eps(M) sin^2 eta + sum_k c_k(M) phi_k(cos eta))``: ``eps(M)``
    passes through ``theta[:m]`` at the Mach ``knots``, a continuously differentiable
    interpolant between them (:func:`cevkf.core.modelerror.band_weight`, constant
    beyond the end knots); each of the ``n_shapes`` shape coefficients ``c_k(M)``
    passes through the next ``len(shape_knots)`` entries of ``theta`` at the
    ``shape_knots`` (shape-major) the same way; ``eta`` is each tap's Newtonian impact
    angle. The streaming estimators' model states are the same parameters, evaluated
    the same way.
    """

    base: PressureModel
    knots: FloatArray
    theta: FloatArray
    shape_knots: FloatArray = field(default_factory=lambda: np.zeros(0))
    n_shapes: int = 0

    def _columns(
        self, mach: ArrayLike, alpha_rad: ArrayLike, beta_rad: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``dCp/dtheta`` (S, n, m) and its Mach, alpha and beta partials."""
        from cevkf.core.flow import cp_max_and_derivative
        from cevkf.core.modelerror import band_weights, shape_values
        from cevkf.core.newtonian import impact_cosine

        lay = self.layout
        m = np.asarray(mach, dtype=float)
        g1 = newtonian_cp(mach, alpha_rad, beta_rad, lay.cone_rad, lay.clock_rad,
                          gamma=self.gamma, epsilon=_unit_epsilon)  # fmt: skip
        g0 = newtonian_cp(mach, alpha_rad, beta_rad, lay.cone_rad, lay.clock_rad,
                          gamma=self.gamma)  # fmt: skip
        t, tm, ta, tb = (g1[i] - g0[i] for i in range(4))
        w, dw = band_weights(self.knots, m)
        cols = [t[..., None] * w[..., None, :]]
        cm = [tm[..., None] * w[..., None, :] + t[..., None] * dw[..., None, :]]
        ca = [ta[..., None] * w[..., None, :]]
        cb = [tb[..., None] * w[..., None, :]]
        if self.n_shapes and self.shape_knots.shape[0]:
            ce, ce_a, ce_b = impact_cosine(alpha_rad, beta_rad, lay.cone_rad, lay.clock_rad)
            cmax, dcmax = cp_max_and_derivative(m[..., None], self.gamma)
            sw, sdw = band_weights(self.shape_knots, m)
            for k in range(self.n_shapes):
                phi, dphi = shape_values(k, ce)
                cols.append((cmax * phi)[..., None] * sw[..., None, :])
                cm.append((dcmax * phi)[..., None] * sw[..., None, :]
                          + (cmax * phi)[..., None] * sdw[..., None, :])  # fmt: skip
                ca.append((cmax * dphi * ce_a)[..., None] * sw[..., None, :])
                cb.append((cmax * dphi * ce_b)[..., None] * sw[..., None, :])
        return (np.concatenate(cols, axis=-1), np.concatenate(cm, axis=-1),
                np.concatenate(ca, axis=-1), np.concatenate(cb, axis=-1))  # fmt: skip

    def cp(self, mach: ArrayLike, alpha_rad: ArrayLike, beta_rad: ArrayLike) -> CpTuple:
        """The base model's ``Cp`` and partials plus the model-error terms'."""
        cp, dm, da, db = self.base.cp(mach, alpha_rad, beta_rad)
        e, em, ea, eb = self._columns(mach, alpha_rad, beta_rad)
        th = np.asarray(self.theta, dtype=float)
        return cp + e @ th, dm + em @ th, da + ea @ th, db + eb @ th

    def cp_theta(self, mach: ArrayLike, alpha_rad: ArrayLike, beta_rad: ArrayLike) -> FloatArray:
        """``dCp/dtheta``, shape ``S + (n_taps, m)``."""
        return self._columns(mach, alpha_rad, beta_rad)[0]


@dataclass(frozen=True)
class ShiftedPressureModel(OverBase):
    """A model whose stagnation point lies ``kappa`` further than the flow direction.

    ``Cp(M, alpha, beta) = base.Cp(M, (1 + kappa) alpha, (1 + kappa) beta)``: the
    stagnation-point shift of :mod:`cevkf.core.modelerror` (a flow-angle
    calibration error such as a FADS sees from upwash), as a truth to simulate.
    """

    base: PressureModel
    kappa: float

    def cp(self, mach: ArrayLike, alpha_rad: ArrayLike, beta_rad: ArrayLike) -> CpTuple:
        """The base model at the scaled flow angles, with the chain rule on the partials."""
        f = 1.0 + self.kappa
        a = f * np.asarray(alpha_rad, dtype=float)
        b = f * np.asarray(beta_rad, dtype=float)
        cp, dm, da, db = self.base.cp(mach, a, b)
        return cp, dm, f * da, f * db


# The simulator's ``shifted`` truth: Newtonian with the stagnation point 10 % further.
SHIFTED_TRUTH_KAPPA = 0.1


def _unit_epsilon(mach: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``eps = 1``: with ``eps = 0`` subtracted, the epsilon term's shape ``Cp_max sin^2 eta``."""
    m = np.asarray(mach, dtype=float)
    return np.ones_like(m), np.zeros_like(m)


def fads_model(layout: TapLayout, gamma: float = GAMMA_AIR) -> NewtonianPressureModel:
    """The default simulation truth: epsilon-Newtonian with :func:`fads_epsilon`."""
    return NewtonianPressureModel(layout, fads_epsilon, gamma, source="fads")


@dataclass(frozen=True)
class TapPressures:
    """Tap pressures and their partials, each of shape ``S + (n_taps,)``."""

    p_pa: FloatArray
    dp_dmach_pa: FloatArray
    dp_dalpha_pa_per_rad: FloatArray
    dp_dbeta_pa_per_rad: FloatArray
    cp: FloatArray

    def jacobian(self) -> FloatArray:
        """``dP/d(M, alpha, beta)`` stacked on a new last axis: ``S + (n_taps, 3)``."""
        return np.stack(
            [self.dp_dmach_pa, self.dp_dalpha_pa_per_rad, self.dp_dbeta_pa_per_rad], axis=-1
        )


def tap_pressures(
    model: PressureModel,
    mach: ArrayLike,
    alpha_rad: ArrayLike,
    beta_rad: ArrayLike,
    p_inf_pa: ArrayLike,
    gamma: ArrayLike | None = None,
) -> TapPressures:
    """Pressure at every tap, ``P = P_inf (1 + gamma/2 Cp M^2)``, with partials.

    Parameters
    ----------
    model : PressureModel
        Source of ``Cp``.
    mach, alpha_rad, beta_rad : array_like
        Flight condition (shape ``S`` after broadcasting).
    p_inf_pa : array_like
        Ambient static pressure (Pa), broadcastable to ``S``.
    gamma : array_like, optional
        Ratio of specific heats; the model's by default.
    """
    g = model.gamma if gamma is None else gamma
    cp, dm, da, db = model.cp(mach, alpha_rad, beta_rad)
    # The Cp derivative arrays are fresh, so convert them in place.
    p = pressure_from_cp_inplace(cp, dm, da, db, mach, p_inf_pa, g)
    return TapPressures(p, dm, da, db, cp)
