"""The batch method's data types: pressure data, a priori, options, model parameters and
the solution."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from cevkf.core.modelerror import shape_names
from cevkf.core.types import FloatArray
from cevkf.pressure import EpsilonCorrectedModel, PressureModel


class EstimationWarning(UserWarning):
    """A weak or degenerate direction the data cannot resolve on their own."""


@dataclass(frozen=True)
class PressureData:
    """Synchronised tap pressures: one row per instant.

    Attributes
    ----------
    t_s : ndarray (N,)
        Instants.
    y_pa : ndarray (N, n)
        Measured pressures.
    weight : ndarray (N, n)
        ``1 / sigma^2`` per sample (1/Pa^2); 0 marks an unusable sample
        (saturated, dropped, rejected as an outlier).
    p_inf_pa : ndarray (N,)
        Ambient static pressure at each instant.
    """

    t_s: FloatArray
    y_pa: FloatArray
    weight: FloatArray
    p_inf_pa: FloatArray

    @property
    def n_instants(self) -> int:
        """N."""
        return int(self.y_pa.shape[0])

    @property
    def n_taps(self) -> int:
        """n."""
        return int(self.y_pa.shape[1])


@dataclass(frozen=True)
class Prior:
    """A priori means and standard deviations (eq. 6.10).

    ``x_mean`` (N, 3) and ``x_sigma`` (3,) or (N, 3) are for (M, alpha, beta)
    in (1, rad, rad); ``g_mean`` and ``g_sigma`` (2n,) for (s_1..s_n, b_1..b_n).
    A sigma of ``inf`` means no prior on that parameter.
    """

    x_mean: FloatArray
    x_sigma: FloatArray
    g_mean: FloatArray
    g_sigma: FloatArray
    # The calibration's full covariance (2n, 2n) when its scales and biases are
    # correlated a priori (the transducers' static error shifts each tap's local
    # line along a correlated direction: cevkf.pipeline.models.static_error); None: the
    # diagonal of g_sigma. Its diagonal is g_sigma squared.
    g_cov: FloatArray | None = None

    def x_info(self, n: int) -> FloatArray:
        """Diagonal of ``Gamma_t^-1``, (N, 3)."""
        sig = np.broadcast_to(np.asarray(self.x_sigma, dtype=float), (n, 3))
        out: FloatArray = 1.0 / (sig * sig)
        return out

    def g_info(self) -> FloatArray:
        """Diagonal of ``G^-1``, (2n,) (of the diagonal a priori: see :meth:`g_information`)."""
        return 1.0 / (self.g_sigma * self.g_sigma)

    def g_covariance(self) -> FloatArray:
        """The calibration's a priori covariance ``G`` (2n, 2n)."""
        if self.g_cov is not None:
            return np.asarray(self.g_cov, dtype=float)
        return np.diag(np.asarray(self.g_sigma, dtype=float) ** 2)

    def g_information(self) -> FloatArray:
        """``G^-1`` (2n, 2n): by a Cholesky solve with a full ``g_cov``; zero where a
        sigma is infinite (no prior) with the diagonal one."""
        if self.g_cov is None:
            return np.diag(self.g_info())
        c = np.asarray(self.g_cov, dtype=float)
        out: FloatArray = cho_solve(cho_factor(c, lower=True), np.eye(c.shape[0]))
        return 0.5 * (out + out.T)


@dataclass(frozen=True)
class BatchOptions:
    """Iteration control.

    Convergence: every parameter's last step is below ``tol`` times its
    standard deviation (``|dx| < tol sigma_x`` and ``|dg| < tol sigma_g``),
    or the cost changed by less than ``cost_rtol`` relatively, or every step is
    at rounding level (``1e-10`` relative to the parameter).
    """

    max_iter: int = 200
    tol: float = 1e-4
    cost_rtol: float = 1e-12
    local_iter: int = 40
    outlier_sigma: float = 6.0
    estimate_global: bool = True


@dataclass(frozen=True)
class ModelParameters:
    """Pressure-model parameters estimated as globals: the FADS epsilon at Mach knots,
    then ``n_shapes`` shape coefficients at ``shape_knots`` (shape-major).

    ``eps(M)`` and each ``c_k(M)`` pass smoothly through their knot values (see
    :class:`cevkf.pressure.EpsilonCorrectedModel`), with zero-mean a priori of
    one-sigma ``sigma`` at every epsilon knot and ``shape_sigma`` at every shape knot.
    """

    knots: FloatArray
    sigma: FloatArray
    shape_knots: FloatArray = field(default_factory=lambda: np.zeros(0))
    n_shapes: int = 0
    shape_sigma: float = 0.02

    def __post_init__(self) -> None:
        if self.knots.shape != self.sigma.shape or self.knots.ndim != 1:
            raise ValueError("one a priori sigma per Mach knot")
        for kn in (self.knots, self.shape_knots):
            if kn.shape[0] > 1 and np.any(np.diff(kn) <= 0):
                raise ValueError("Mach knots must be strictly increasing")
        if self.n_shapes and not (np.isfinite(self.shape_sigma) and self.shape_sigma > 0):
            raise ValueError("a priori sigmas must be positive and finite")
        if not np.all(np.isfinite(self.sigma) & (self.sigma > 0)):
            raise ValueError("a priori sigmas must be positive and finite")

    @property
    def n_shape_terms(self) -> int:
        """Number of shape coefficients."""
        return self.n_shapes * int(self.shape_knots.shape[0])

    @property
    def prior_sigma(self) -> FloatArray:
        """A priori one-sigma of every parameter (m,)."""
        out: FloatArray = np.concatenate([self.sigma, np.full(self.n_shape_terms,
                                                              self.shape_sigma)])  # fmt: skip
        return out

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names (as the streaming estimators' states)."""
        eps = [f"fads_epsilon_{b}" for b in range(self.knots.shape[0])]
        return (*eps, *shape_names(self.n_shapes, int(self.shape_knots.shape[0])))

    @property
    def mach(self) -> FloatArray:
        """The knot Mach of every parameter (m,)."""
        out: FloatArray = np.concatenate([self.knots, np.tile(self.shape_knots, self.n_shapes)])
        return out

    def corrected(self, model: PressureModel, theta: FloatArray) -> EpsilonCorrectedModel:
        """``model`` with these parameters at ``theta``."""
        return EpsilonCorrectedModel(model, self.knots, theta, self.shape_knots, self.n_shapes)


@dataclass(frozen=True)
class BatchSolution:
    """Result of a batch solve.

    ``x`` and ``x_cov`` are (N, 3) and (N, 3, 3) in (1, rad, rad); ``g`` and
    ``g_cov`` are (2n,) and (2n, 2n) for (s..., b...). Instants with fewer than
    three usable taps are not estimated: ``valid`` is False there and their
    values are NaN.

    Global parameters that were not estimated (``g_estimated`` False: all of
    them with ``estimate_global=False``, or a dead tap's) stay at the prior
    mean, and ``g_cov`` holds the prior variance for them — the variance the
    consider covariance of ``x_cov`` carried — with no correlation.
    """

    method: str
    x: FloatArray
    x_cov: FloatArray
    g: FloatArray
    g_cov: FloatArray
    residual_pa: FloatArray
    valid: np.ndarray
    n_used: np.ndarray
    iterations: int
    converged: bool
    criterion: str
    chi2: float
    dof: int
    timing_s: float
    n_outliers: int
    warnings: list[str] = field(default_factory=list)
    history: list[float] = field(default_factory=list)
    g_estimated: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    # Model parameters (none unless asked for): estimates (m,), covariance (m, m), and
    # their covariances with the calibration (2n, m) and with every instant (N, 3, m).
    theta: FloatArray = field(default_factory=lambda: np.zeros(0))
    theta_cov: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    g_theta_cov: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    x_theta_cov: FloatArray = field(default_factory=lambda: np.zeros((0, 3, 0)))

    @property
    def scale(self) -> FloatArray:
        """Per-tap scale factors."""
        return self.g[: self.g.shape[0] // 2]

    @property
    def bias_pa(self) -> FloatArray:
        """Per-tap biases (Pa)."""
        return self.g[self.g.shape[0] // 2 :]

    @property
    def x_sigma(self) -> FloatArray:
        """One-sigma of (M, alpha, beta), (N, 3)."""
        out: FloatArray = np.sqrt(np.maximum(np.einsum("nii->ni", self.x_cov), 0.0))
        return out

    @property
    def g_sigma(self) -> FloatArray:
        """One-sigma of the global parameters, (2n,)."""
        return np.sqrt(np.maximum(np.diag(self.g_cov), 0.0))
