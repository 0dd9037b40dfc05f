"""State layout, process models and the tap measurement of the sequential estimators.

The augmented state is ``[lead | s_1..s_n | b_1..b_n]``: a *lead* block that
evolves (the flight, and for the IMU-aided model the IMU's own errors),
followed by every tap's scale factor and bias, which are constant (or a slow
random walk). Three process models share this layout:

``reset`` (lead ``M, alpha, beta``)
    Every epoch starts afresh from the a priori ``mu_t, Gamma_t`` of the batch
    method: the limit of infinite flight-parameter process noise. With it the
    RTS smoother reproduces batch minimum variance (BRIEF s.6).
``ncr`` (lead ``M, alpha, beta, dM/dt, dalpha/dt, dbeta/dt``)
    Nearly-constant rate, driven by white accelerations of spectral density
    ``q_flight`` (per unit Mach^2/s^3, rad^2/s^3): the pressure-only filter.
``imu`` (lead ``u, v, w, g_x, g_y, g_z, b_g (3), b_a (3)[, k_g (3), k_a (3)]``)
    Body-axis kinematics of the air-relative velocity ``(u, v, w)`` with the
    gravity vector ``g`` carried in body axes, driven by the rate gyros and
    accelerometers (see :mod:`cevkf.core.kinematics`). The IMU error model is
    ``w = (w_meas - b_g) (1 - k_g)``, ``f = (f_meas - b_a) (1 - k_a)``
    (element-wise): biases ``b`` and scale-factor errors ``k``.

Every pressure sample is its own scalar measurement at its own instant. An
*epoch* gathers the samples of one telemetry frame; the state is carried at
the epoch instant ``t_k`` and a sample taken ``delta`` seconds away is
predicted from the state shifted to first order, ``x + delta dx/dt`` (the
word offsets of a frame are < 90 us, over which the second-order term is
~1e-7 rad): so the samples keep their own timestamps and nothing is
interpolated. Tap ``j`` reads ``s_j P_j(M, alpha, beta; P_inf) + b_j`` with
``P_j`` the seven-term pressure model of :mod:`cevkf.core.cpseries`, the
same code the batch estimator evaluates.

All kernels here are numba-compiled and callable from Python; the compiled
filters and the filterpy reference use the very same functions.
"""

from __future__ import annotations

from dataclasses import dataclass

from cevkf.core.modelerror import (
    shape_names,
)
from cevkf.estimators.kinds import IMU_INPUTS, KIND_IMU, KIND_NAMES, KIND_NCR, KIND_RESET
from cevkf.estimators.measurement import (
    PressureTuple,
    flight_at,
    flight_batch,
    model_pressure,
    n_linear_terms,
    tap_measurement,
    tap_measurement_into,
)
from cevkf.estimators.process import (
    MAX_STEP_S,
    imu_apply_steps,
    imu_process_noise,
    imu_propagate,
    imu_segment,
    imu_step_inputs,
    imu_steps,
    ncr_transition,
    segment_index,
)


@dataclass(frozen=True)
class StateLayout:
    """Where everything sits in the augmented state vector.

    ``[lead | model | s_1..s_n | b_1..b_n]``: the evolving lead block, the
    pressure-model parameters calibrated in flight (FADS epsilon at each of
    ``n_eps`` Mach knots, then the stagnation-point shift ``kappa``;
    :mod:`cevkf.core.modelerror`), then the taps' scale factors and biases.

    Attributes
    ----------
    kind : int
        ``KIND_RESET``, ``KIND_NCR`` or ``KIND_IMU``.
    n_taps : int
        Number of pressure taps.
    imu_scales : bool
        IMU-aided model only: estimate gyro and accelerometer scale-factor errors.
    n_eps : int
        Mach knots of the in-flight FADS epsilon (0: none).
    kappa : bool
        Whether the stagnation-point shift is a state.
    n_shapes : int
        Shape functions of the model error (:func:`cevkf.core.modelerror.shape_one`), each
        with a coefficient at every one of ``n_shape_knots`` Mach knots, after the shift
        (shape-major: shape ``k``'s knots together).
    n_shape_knots : int
        Mach knots of the shape coefficients.
    """

    kind: int
    n_taps: int
    imu_scales: bool = True
    n_eps: int = 0
    kappa: bool = False
    n_shapes: int = 0
    n_shape_knots: int = 0

    @property
    def lead(self) -> int:
        """Size of the evolving block."""
        if self.kind == KIND_RESET:
            return 3
        if self.kind == KIND_NCR:
            return 6
        return 18 if self.imu_scales else 12

    @property
    def n_model(self) -> int:
        """Number of pressure-model parameters."""
        return self.n_eps + int(self.kappa) + self.n_shape_terms

    @property
    def n_shape_terms(self) -> int:
        """Number of shape coefficients."""
        return self.n_shapes * self.n_shape_knots if self.n_shapes else 0

    @property
    def shape_start(self) -> int:
        """Index of the first shape coefficient."""
        return self.lead + self.n_eps + int(self.kappa)

    @property
    def cal(self) -> int:
        """Index of the first tap calibration state (``s_1``)."""
        return self.lead + self.n_model

    @property
    def n(self) -> int:
        """State dimension."""
        return self.cal + 2 * self.n_taps

    def scale_index(self, j: int) -> int:
        """Index of tap ``j``'s scale factor."""
        return self.cal + j

    def bias_index(self, j: int) -> int:
        """Index of tap ``j``'s bias (Pa)."""
        return self.cal + self.n_taps + j

    def names(self, tap_ids: tuple[str, ...] | None = None) -> list[str]:
        """State names with their units, for tables and messages."""
        taps = tap_ids or tuple(f"P{j}" for j in range(self.n_taps))
        if self.kind == KIND_RESET:
            lead = ["mach", "alpha_rad", "beta_rad"]
        elif self.kind == KIND_NCR:
            lead = ["mach", "alpha_rad", "beta_rad", "mach_rate_1_s", "alpha_rate_rad_s"]
            lead.append("beta_rate_rad_s")
        else:
            lead = ["u_m_s", "v_m_s", "w_m_s", "gx_m_s2", "gy_m_s2", "gz_m_s2"]
            lead += [f"gyro_bias_{a}_rad_s" for a in "xyz"]
            lead += [f"accel_bias_{a}_m_s2" for a in "xyz"]
            if self.imu_scales:
                lead += [f"gyro_scale_error_{a}" for a in "xyz"]
                lead += [f"accel_scale_error_{a}" for a in "xyz"]
        model = [f"fads_epsilon_{b}" for b in range(self.n_eps)]
        model += ["stagnation_shift"] if self.kappa else []
        model += list(shape_names(self.n_shapes, self.n_shape_knots))
        return lead + model + [f"{t}_scale" for t in taps] + [f"{t}_bias_pa" for t in taps]


__all__ = [
    "IMU_INPUTS",
    "KIND_IMU",
    "KIND_NAMES",
    "KIND_NCR",
    "KIND_RESET",
    "MAX_STEP_S",
    "PressureTuple",
    "StateLayout",
    "flight_at",
    "flight_batch",
    "imu_apply_steps",
    "imu_process_noise",
    "imu_propagate",
    "imu_segment",
    "imu_step_inputs",
    "imu_steps",
    "model_pressure",
    "n_linear_terms",
    "ncr_transition",
    "segment_index",
    "tap_measurement",
    "tap_measurement_into",
]
