"""What the sequential estimators return: filtered and smoothed results, the
iterated smoother's passes, flight estimates from a state, and holding parameters.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, replace

import numpy as np

from cevkf.core.linalg import unpack_upper
from cevkf.core.types import FloatArray
from cevkf.errors import EXIT_NOT_CONVERGED, CevkfError
from cevkf.estimators.consider import Hold, condition_packed, condition_smoother_arrays
from cevkf.estimators.statespace import (
    StateLayout,
    flight_batch,
)
from cevkf.estimators.stream import SampleStream


class FilterDivergenceError(CevkfError):
    """The filter's state became non-finite or its covariance indefinite."""

    exit_code = EXIT_NOT_CONVERGED


@dataclass(frozen=True)
class FilterResult:
    """Causal estimates at every epoch.

    Attributes
    ----------
    method : str
        ``ekf`` or ``ukf``.
    engine : str
        ``compiled`` or ``filterpy``.
    state : StateLayout
        What the state vector holds.
    epoch_t_s : ndarray (K,)
    x : ndarray (K, n)
        Filtered means.
    p_packed : ndarray (K, n (n + 1) / 2)
        Filtered covariances, upper triangles.
    x_pred : ndarray (K, n)
        Predicted means (before each epoch's data).
    phi : ndarray (K, L, L), or (K, 0, 0) for the UKF
        EKF: transitions of the lead block into each epoch (zero at the first).
    q : ndarray (K, L, L)
        Process noise of the lead block into each epoch (zero at the first).
    sample_nis : ndarray (Ns,)
        Normalised innovation squared of every pressure sample (NaN if unusable).
    sample_status : ndarray of int8 (Ns,)
        0 used, 1 unusable (saturated, lost), 2 rejected by the NIS gate.
    epoch_nis : ndarray (K,)
        Sum of the NIS of the measurements used at each epoch (the epoch's
        innovation chi-square), with ``epoch_m`` (K,) their number.
    timing_s : float
    """

    method: str
    engine: str
    state: StateLayout
    epoch_t_s: FloatArray
    x: FloatArray
    p_packed: FloatArray
    x_pred: FloatArray
    phi: FloatArray
    q: FloatArray
    sample_nis: FloatArray
    sample_status: np.ndarray
    epoch_nis: FloatArray
    epoch_m: np.ndarray
    timing_s: float
    nominal: FloatArray | None = None

    def covariance(self, k: int) -> FloatArray:
        """Full filtered covariance at epoch ``k``."""
        n = self.state.n
        out = np.empty((n, n))
        unpack_upper(self.p_packed[k], out)
        return out

    def lead_covariances(self) -> FloatArray:
        """Lead blocks (K, L, L) of the filtered covariances."""
        lead, n = self.state.lead, self.state.n
        idx = np.array([[_packed_index(i, j, n) for j in range(lead)] for i in range(lead)])
        out: FloatArray = self.p_packed[:, idx]
        return out

    def calibration_covariance(self, k: int = -1) -> FloatArray:
        """Covariance of the tap scales and biases (2n, 2n) at epoch ``k``."""
        cal = self.state.cal
        return self.covariance(k)[cal:, cal:]


@dataclass(frozen=True)
class PassRecord:
    """One linearisation of the iterated smoother (``SmootherResult.history``).

    ``cost`` is the whole-trajectory cost (:mod:`cevkf.estimators.trajectory`) at the
    trajectory the pass started from and ``cost_after`` at the one it moved to,
    ``step_sigma`` the largest move of any state in its smoothed sigmas, ``step_length``
    the fraction of the Gauss-Newton step taken (1: the whole step; halved until the
    cost fell), ``gated`` the samples held out by the gate, ``regated`` whether the gated
    set was decided afresh before this pass.
    """

    cost: float
    cost_after: float
    step_sigma: float
    step_length: float
    gated: int
    regated: bool = False

    def as_dict(self) -> dict[str, float | int | bool]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class SmootherResult:
    """Smoothed estimates at every epoch.

    Attributes
    ----------
    x : ndarray (K, n)
        Smoothed means.
    p_head : ndarray (K, H, H)
        Leading blocks of the smoothed covariances: the lead states and the
        pressure-model states (``H = lead + n_model``).
    p_first, p_last : ndarray (n, n)
        Full smoothed covariances at the first and last epochs.
    iterations : int
        Linearisations (1: one filter-smoother pass).
    converged : bool
        Iterated smoother: the last pass moved every state by less than its
        tolerance in sigmas without raising the cost, on a gated set that the
        converged trajectory confirmed.
    timing_s : float
    history : tuple of PassRecord
        Iterated smoother: every pass's cost, step and line search.
    criterion : str
        Why the iteration stopped.
    """

    x: FloatArray
    p_head: FloatArray
    p_first: FloatArray
    p_last: FloatArray
    lead: int
    iterations: int = 1
    converged: bool = True
    timing_s: float = 0.0
    history: tuple[PassRecord, ...] = ()
    criterion: str = ""
    # Every epoch's full smoothed covariance, packed (K, n (n + 1) / 2), when kept.
    p_full: FloatArray | None = None

    @property
    def p_lead(self) -> FloatArray:
        """Lead blocks of the smoothed covariances (K, L, L) (a view)."""
        return self.p_head[:, : self.lead, : self.lead]

    def calibration_covariance(self, cal: int) -> FloatArray:
        """Smoothed covariance of the tap scales and biases (2n, 2n); ``cal``: ``state.cal``."""
        return self.p_first[cal:, cal:]


def hold_parameters(
    filt: FilterResult, sm: SmootherResult | None, hold: Hold
) -> tuple[FilterResult, SmootherResult | None]:
    """Filter and smoother results with model parameters held (:mod:`cevkf.estimators.consider`).

    The held run is what the estimators report had they been given the held
    values, with the held values' covariance carried as consider covariance.
    """
    if hold.index.shape[0] == 0:
        return filt, sm
    x, p = condition_packed(filt.x, filt.p_packed, hold)
    f2 = replace(filt, x=x, p_packed=p)
    if sm is None:
        return f2, None
    xs, ph, pf, pl = condition_smoother_arrays(sm.x, sm.p_head, sm.p_first, sm.p_last,
                                               filt.state, hold)  # fmt: skip
    return f2, replace(sm, x=xs, p_head=ph, p_first=pf, p_last=pl)


def _packed_index(i: int, j: int, n: int) -> int:
    if i > j:
        i, j = j, i
    return i * n - i * (i - 1) // 2 + (j - i)


@dataclass(frozen=True)
class FlightEstimate:
    """Mach, alpha, beta and their covariances at every epoch, from either result."""

    x: FloatArray  # (K, 3): Mach, rad, rad
    cov: FloatArray  # (K, 3, 3)

    @property
    def sigma(self) -> FloatArray:
        """One-sigma (K, 3)."""
        out: FloatArray = np.sqrt(np.maximum(np.einsum("kii->ki", self.cov), 0.0))
        return out


def flight_means(
    state: StateLayout, stream: SampleStream, x: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(M, alpha, beta) (K, 3) of states ``x`` (K, n) and their Jacobians (K, 3, lead)."""
    kk = x.shape[0]
    out = np.empty((kk, 3))
    jac = np.empty((kk, 3, state.lead))
    flight_batch(state.kind, np.ascontiguousarray(x[:, : state.lead]),
                 np.ascontiguousarray(stream.sound_speed_m_s[:kk], dtype=float),
                 state.imu_scales, out, jac)  # fmt: skip
    return out, jac


def flight_estimate(
    state: StateLayout, stream: SampleStream, x: FloatArray, p_lead: FloatArray
) -> FlightEstimate:
    """(M, alpha, beta) and covariance from lead-block means and covariances."""
    out, jac = flight_means(state, stream, x)
    cov = np.einsum("kil,klm,kjm->kij", jac, p_lead, jac, optimize=True)
    return FlightEstimate(out, cov)
