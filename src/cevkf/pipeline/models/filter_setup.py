"""The sequential estimators' model of a shot: what the smoothing job and the live filter run.

One builder for both: the process model (IMU-aided when the shot has a full
IMU), the taps' noise, and with model calibration the pressure-model states
(FADS epsilon at its Mach knots, the stagnation-point shift, the shape terms)
with their a priori from the database's uncertainty model.
"""

from __future__ import annotations

from cevkf.aerodb import ModelUncertainty
from cevkf.core.types import FloatArray
from cevkf.errors import InputError
from cevkf.estimators.sequential import FilterModel, ImuPrior, ProcessNoise
from cevkf.estimators.statespace import KIND_IMU, KIND_NCR, StateLayout
from cevkf.pipeline.inputs.stream_build import StreamBuild
from cevkf.pipeline.models.model_error import SHAPE_KNOT_SPACING, epsilon_knots
from cevkf.pressure import SeriesPressureModel
from cevkf.shot.model import Shot


def imu_aided(build: StreamBuild, imu: bool | None = None) -> bool:
    """Whether the filter of :func:`filter_model` is IMU-aided: when the stream has the
    IMU inputs, unless ``imu`` says (``--imu`` on a shot without them is bad input)."""
    has_imu = build.imu is not None
    if imu is True and not has_imu:
        raise InputError(
            "--imu: the shot has no gyro and accelerometer on all three axes", field="channels"
        )
    return has_imu if imu is None else bool(imu)


def filter_model(
    pressure: SeriesPressureModel,
    shot: Shot,
    build: StreamBuild,
    *,
    imu: bool | None = None,
    process: ProcessNoise | None = None,
    gate_nis: float = 25.0,
    model_cal: bool = False,
    stagnation_shift: bool = False,
    prior_mach: FloatArray | None = None,
    uncertainty: ModelUncertainty | None = None,
    shapes: int = 0,
) -> FilterModel:
    """The filter model of a shot: IMU-aided when it has a full IMU (unless ``imu`` says).

    With ``model_cal`` the pressure model's FADS epsilon (at the knots of
    :func:`epsilon_knots`) is estimated too, with ``stagnation_shift`` also the
    stagnation-point shift (:mod:`cevkf.core.modelerror`), their a priori
    from ``uncertainty`` (the database's, by default the table's own); with ``shapes``
    that many shape functions of the model error, each with coefficients at Mach
    knots :data:`~cevkf.pipeline.models.model_error.SHAPE_KNOT_SPACING` apart.
    """
    kind = KIND_IMU if imu_aided(build, imu) else KIND_NCR
    imu = kind == KIND_IMU
    layout = shot.meta.layout
    knots = epsilon_knots(build.instants, prior_mach) if model_cal else ()
    s_knots = (
        epsilon_knots(build.instants, prior_mach, SHAPE_KNOT_SPACING)
        if model_cal and shapes
        else ()
    )
    unc = uncertainty or ModelUncertainty()
    return FilterModel(
        pressure,
        # The shift is a state only where the kinematics can tell it: pressure-only, the
        # pressures see (1 + kappa) (alpha, beta), and kappa is the flow angles' own scale
        # (considered instead, as in the batch method: SmoothRun.shift_sigma).
        StateLayout(
            kind,
            layout.n_taps,
            n_eps=len(knots),
            kappa=model_cal and stagnation_shift and imu,
            n_shapes=shapes if s_knots else 0,
            n_shape_knots=len(s_knots),
        ),
        layout.noise_sigma_pa,
        process=process or ProcessNoise(),
        imu_prior=ImuPrior(sin_flight_path=build.sin_flight_path),
        gate_nis=gate_nis,
        eps_knots=knots,
        eps_sigma=unc.epsilon_sigma,
        kappa_sigma=unc.stagnation_shift_sigma,
        shape_knots=s_knots,
        shape_sigma=unc.shape_sigma,
    )


__all__ = ["filter_model"]
