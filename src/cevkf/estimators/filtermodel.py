"""The sequential estimators' immutable model and the arrays their compiled loops take.

:class:`FilterModel` is everything a filter needs to know (pressure model,
state layout, noise, priors of the IMU errors, gating, sigma-point
parameters); :func:`kernel_inputs` packs it with a sample stream and the
batch method's prior into the read-only arrays of the loops
(:func:`kernel_tuple`), and :class:`ForwardOutputs` holds what a forward pass
writes. Shared by the compiled engine (:mod:`cevkf.estimators.sequential`)
and the filterpy reference (:mod:`cevkf.estimators.reference`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from cevkf.core.types import FloatArray
from cevkf.estimators.batch import Prior
from cevkf.estimators.statespace import KIND_IMU, StateLayout
from cevkf.estimators.stream import SampleStream
from cevkf.pressure import SeriesPressureModel


@dataclass(frozen=True)
class ProcessNoise:
    """White-noise spectral densities driving the process models.

    Attributes
    ----------
    flight_q : tuple of 3 floats
        ``ncr`` model: accelerations of Mach (1/s^3), alpha and beta (rad^2/s^3).
    velocity_floor_m2_s3 : float
        ``imu`` model: extra white noise on the air-relative velocity (gusts,
        unmodelled IMU errors), m^2/s^3.
    gravity_floor_m2_s5 : float
        ``imu`` model: white noise on the body-axis gravity vector.
    gyro_bias_walk_rad2_s3, accel_bias_walk_m2_s5, scale_walk_1_s : float
        ``imu`` model: random walks of the IMU biases and scale-factor errors.
    tap_scale_walk_1_s, tap_bias_walk_pa2_s : float
        Random walks of the tap scale factors and biases (0: constants).
    """

    flight_q: tuple[float, float, float] = (1.0, 2.0e5, 2.0e5)
    velocity_floor_m2_s3: float = 0.05
    gravity_floor_m2_s5: float = 1.0e-4
    gyro_bias_walk_rad2_s3: float = 1.0e-6
    accel_bias_walk_m2_s5: float = 1.0e-2
    scale_walk_1_s: float = 1.0e-9
    tap_scale_walk_1_s: float = 0.0
    tap_bias_walk_pa2_s: float = 0.0

    def q_flight(self) -> FloatArray:
        """``ncr`` densities as an array."""
        return np.asarray(self.flight_q, dtype=float)

    def q_imu(self) -> FloatArray:
        """``imu`` densities as the kernels take them."""
        return np.array(
            [
                self.velocity_floor_m2_s3,
                self.gravity_floor_m2_s5,
                self.gyro_bias_walk_rad2_s3,
                self.accel_bias_walk_m2_s5,
                self.scale_walk_1_s,
            ]
        )

    def q_cal(self) -> FloatArray:
        """Tap calibration random walks as the kernels take them."""
        return np.array([self.tap_scale_walk_1_s, self.tap_bias_walk_pa2_s])


@dataclass(frozen=True)
class ImuPrior:
    """A priori errors of the IMU and the gravity direction at the first epoch.

    Attributes
    ----------
    gyro_bias_sigma_rad_s, accel_bias_sigma_m_s2 : float
        One-sigma biases.
    gyro_scale_sigma, accel_scale_sigma : float
        One-sigma scale-factor errors.
    gravity_m_s2 : float
        Magnitude of gravity.
    sin_flight_path : float or None
        Sine of the flight-path angle (velocity above the horizontal) at the
        first epoch, from radar: fixes gravity's component along the velocity.
        ``None``: gravity's direction is unknown (isotropic prior).
    """

    gyro_bias_sigma_rad_s: float = float(np.radians(5.0))
    accel_bias_sigma_m_s2: float = 5.0
    gyro_scale_sigma: float = 0.02
    accel_scale_sigma: float = 0.02
    gravity_m_s2: float = 9.80665
    sin_flight_path: float | None = None


@dataclass(frozen=True)
class FilterModel:
    """Everything a sequential estimator needs to know, immutable.

    Attributes
    ----------
    pressure : SeriesPressureModel
        The bound seven-term pressure model (the batch method's).
    state : StateLayout
        Process model and state layout.
    noise_sigma_pa : ndarray (n_taps,)
        Tap measurement noise.
    process : ProcessNoise
        Process noise.
    imu_prior : ImuPrior
        IMU error and gravity priors (IMU-aided model).
    gate_nis : float
        Reject a pressure sample whose normalised innovation squared exceeds
        this (25: a 5-sigma innovation); 0 disables gating.
    start_sigma : tuple of 3 floats
        Spread of the start of the flight parameters (Mach, rad, rad) around
        the first epoch's own least-squares fit (wide: the data decide).
    start_rate_sigma : tuple of 3 floats
        ``ncr`` model: spread of the initial rates (1/s, rad/s, rad/s).
    ukf_alpha, ukf_beta, ukf_kappa : float
        Merwe's scaled sigma-point parameters.
    eps_knots : tuple of float
        Mach knots of the in-flight FADS epsilon (as many as ``state.n_eps``).
    eps_sigma, kappa_sigma : float
        A priori sigma of the epsilon at each knot and of the stagnation-point
        shift (both with zero mean: the table is right until the data say not).
        The shift enters as the product kappa x alpha: kept small a priori, a
        wide one and a wide alpha make the first epochs too nonlinear for one
        unscented step.
    shape_knots : tuple of float
        Mach knots of the model error's shape coefficients (as many as
        ``state.n_shape_knots``).
    shape_sigma : float
        A priori sigma of every shape coefficient (zero mean).
    """

    pressure: SeriesPressureModel
    state: StateLayout
    noise_sigma_pa: FloatArray
    process: ProcessNoise = field(default_factory=ProcessNoise)
    imu_prior: ImuPrior = field(default_factory=ImuPrior)
    gate_nis: float = 25.0
    start_sigma: tuple[float, float, float] = (
        0.2,
        float(np.radians(10.0)),
        float(np.radians(10.0)),
    )
    start_rate_sigma: tuple[float, float, float] = (2.0, 30.0, 30.0)
    ukf_alpha: float = 1.0
    ukf_beta: float = 2.0
    ukf_kappa: float = 0.0
    eps_knots: tuple[float, ...] = ()
    eps_sigma: float = 0.05
    kappa_sigma: float = 0.05
    shape_knots: tuple[float, ...] = ()
    shape_sigma: float = 0.02

    def __post_init__(self) -> None:
        if self.pressure.layout.n_taps != self.state.n_taps:
            raise ValueError("pressure model and state layout disagree on the number of taps")
        if np.asarray(self.noise_sigma_pa).shape != (self.state.n_taps,):
            raise ValueError("one noise sigma per tap")
        if len(self.eps_knots) != self.state.n_eps:
            raise ValueError("one epsilon Mach knot per epsilon state")
        if len(self.eps_knots) > 1 and np.any(np.diff(self.eps_knots) <= 0):
            raise ValueError("epsilon Mach knots must increase")
        if self.state.n_shapes and len(self.shape_knots) != self.state.n_shape_knots:
            raise ValueError("one shape Mach knot per shape coefficient knot")
        if len(self.shape_knots) > 1 and np.any(np.diff(self.shape_knots) <= 0):
            raise ValueError("shape Mach knots must increase")

    @property
    def r_var(self) -> FloatArray:
        """Tap noise variances (Pa^2)."""
        out: FloatArray = np.asarray(self.noise_sigma_pa, dtype=float) ** 2
        return out

    def with_kind(self, kind: int) -> FilterModel:
        """The same model with another process model."""
        return replace(self, state=replace(self.state, kind=kind))


@dataclass(frozen=True)
class KernelInputs:
    """The arrays every engine passes to the physics kernels (built once per run)."""

    kind: int
    lead: int
    n_taps: int
    scales: bool
    cal: int
    ep_t: FloatArray
    ep_first: np.ndarray
    ep_pinf: FloatArray
    ep_a: FloatArray
    prior_mean: FloatArray
    prior_var: FloatArray
    s_t: FloatArray
    s_tap: np.ndarray
    s_val: FloatArray
    s_ok: np.ndarray
    r_var: FloatArray
    seg_t: FloatArray
    seg_u: FloatArray
    seg_q: FloatArray
    knots: FloatArray
    poly: FloatArray
    cos_phi: FloatArray
    sin_phi: FloatArray
    gamma: float
    cos_lam: FloatArray
    sin_lam: FloatArray
    eps_knots: FloatArray
    has_kappa: bool
    shape_knots: FloatArray
    n_shapes: int
    q_flight: FloatArray
    q_imu: FloatArray
    q_cal: FloatArray
    gate: float


def pressure_tuple(ki: KernelInputs) -> tuple[Any, ...]:
    """The pressure model as :func:`cevkf.estimators.statespace.model_pressure` takes it."""
    return (ki.knots, ki.poly, ki.cos_phi, ki.sin_phi, ki.gamma, ki.cos_lam, ki.sin_lam,
            ki.eps_knots, ki.has_kappa, ki.shape_knots, ki.n_shapes)  # fmt: skip


def measurement_tuple(ki: KernelInputs) -> tuple[Any, ...]:
    """What predicting a sample needs (``ekf.sample_reading``): epochs, samples, model, ``cal``."""
    return (ki.ep_t, ki.ep_pinf, ki.ep_a, ki.s_t, ki.s_tap, ki.s_val, ki.s_ok, ki.r_var,
            pressure_tuple(ki), ki.cal)  # fmt: skip


def kernel_tuple(ki: KernelInputs) -> tuple[Any, ...]:
    """The loops' read-only inputs, grouped: layout, epochs, samples, IMU, pressure model, noise."""
    return (
        (ki.kind, ki.lead, ki.n_taps, ki.scales, ki.cal),
        (ki.ep_t, ki.ep_first, ki.ep_pinf, ki.ep_a, ki.prior_mean, ki.prior_var),
        (ki.s_t, ki.s_tap, ki.s_val, ki.s_ok, ki.r_var),
        (ki.seg_t, ki.seg_u, ki.seg_q),
        pressure_tuple(ki),
        (ki.q_flight, ki.q_imu, ki.q_cal, ki.gate),
    )


def kernel_inputs(model: FilterModel, stream: SampleStream, prior: Prior) -> KernelInputs:
    """Pack the model, stream and prior for the compiled kernels."""
    st = model.state
    kk = stream.n_epochs
    if prior.x_mean.shape != (kk, 3):
        raise ValueError(f"prior has {prior.x_mean.shape[0]} epochs, the stream {kk}")
    xs = np.broadcast_to(np.asarray(prior.x_sigma, dtype=float), (kk, 3))
    if st.kind == KIND_IMU:
        if stream.imu is None:
            raise ValueError("the IMU-aided model needs IMU inputs in the stream")
        seg_t, seg_u, seg_q = stream.imu.seg_t, stream.imu.seg_u, stream.imu.seg_q
    else:
        seg_t = np.array([-np.inf, np.inf])
        seg_u = np.zeros((1, 6))
        seg_q = np.zeros((1, 6))
    phi = model.pressure.layout.clock_rad
    sp = model.pressure.splines
    return KernelInputs(
        st.kind,
        st.lead,
        st.n_taps,
        st.imu_scales,
        st.cal,
        np.ascontiguousarray(stream.epoch_t_s, dtype=float),
        np.ascontiguousarray(stream.first, dtype=np.int64),
        np.ascontiguousarray(stream.p_inf_pa, dtype=float),
        np.ascontiguousarray(stream.sound_speed_m_s, dtype=float),
        np.ascontiguousarray(prior.x_mean, dtype=float),
        np.ascontiguousarray(xs * xs),
        np.ascontiguousarray(stream.t_s, dtype=float),
        np.ascontiguousarray(stream.tap, dtype=np.int64),
        np.ascontiguousarray(stream.p_pa, dtype=float),
        np.ascontiguousarray(stream.ok, dtype=np.bool_),
        np.ascontiguousarray(model.r_var),
        np.ascontiguousarray(seg_t, dtype=float),
        np.ascontiguousarray(seg_u, dtype=float),
        np.ascontiguousarray(seg_q, dtype=float),
        sp.knots,
        sp.poly,
        np.cos(phi),
        np.sin(phi),
        float(model.pressure.gamma),
        np.cos(model.pressure.layout.cone_rad),
        np.sin(model.pressure.layout.cone_rad),
        np.asarray(model.eps_knots, dtype=float),
        bool(st.kappa),
        np.asarray(model.shape_knots if st.n_shape_terms else (), dtype=float),
        int(st.n_shapes if st.n_shape_terms else 0),
        model.process.q_flight(),
        model.process.q_imu(),
        model.process.q_cal(),
        float(model.gate_nis),
    )


@dataclass
class ForwardOutputs:
    """Preallocated per-epoch outputs of a forward pass.

    A *lean* set (live filtering, no smoother to follow) has no predicted
    means, transitions or process noises (zero rows: the loops skip them)
    and receives covariances only at the epochs ``p_keep`` marks (empty:
    every epoch): at 11.5 kHz the full set is 12 kB an epoch written to
    memory, a tenth of the EKF's time.
    """

    x: FloatArray
    p: FloatArray
    xpred: FloatArray
    f: FloatArray
    q: FloatArray
    s_nis: FloatArray
    s_status: np.ndarray
    ep_nis: FloatArray
    ep_m: np.ndarray
    p_keep: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.bool_))

    @classmethod
    def allocate(
        cls, kk: int, n: int, lead: int, ns: int, method: str = "ekf", *, lean: bool = False
    ) -> ForwardOutputs:
        # Every epoch row is written by the loops (empty, not zeros: 100 MB a second of
        # flight need not be cleared first), but the first epoch has no transition, and
        # the UKF none at all.
        rows = 0 if lean else kk
        f = np.empty((rows, lead, lead) if method == "ekf" else (rows, 0, 0))
        q = np.empty((rows, lead, lead))
        f[:1] = 0.0
        q[:1] = 0.0
        return cls(
            np.empty((kk, n)),
            np.empty((kk, n * (n + 1) // 2)),
            np.empty((rows, n)),
            f,
            q,
            np.full(ns, np.nan),
            np.ones(ns, dtype=np.int8),
            np.zeros(kk),
            np.zeros(kk, dtype=np.int64),
            np.zeros(kk if lean else 0, dtype=np.bool_),
        )


def output_tuple(out: ForwardOutputs) -> tuple[Any, ...]:
    """What the loops write, as they take it."""
    return (out.x, out.p, out.xpred, out.f, out.q, out.s_nis, out.s_status, out.ep_nis, out.ep_m,
            out.p_keep)  # fmt: skip
