"""A shot -> the sample stream of the sequential estimators (and the batch method's instants).

Epochs are the shot's telemetry frames (:mod:`cevkf.pipeline.inputs.frames`); every
pressure sample keeps its own timestamp; saturated or non-finite samples stay
in the stream marked unusable; ambient pressure and speed of sound follow
the radar altitude when there is radar, else the launch altitude.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cevkf.atmosphere import AtmosphereModel
from cevkf.errors import InputError
from cevkf.estimators.batch import PressureData
from cevkf.estimators.stream import SampleStream
from cevkf.pipeline.inputs.ambient import flight_ambient
from cevkf.pipeline.inputs.frames import FrameGroups, group_frames, tap_samples
from cevkf.pipeline.inputs.imu_inputs import DEAD_AFTER_S, ImuBuild, build_imu_inputs
from cevkf.shot.model import Shot


@dataclass(frozen=True)
class StreamBuild:
    """A shot's stream, the same instants as batch pressure data, and what was found."""

    stream: SampleStream
    instants: PressureData
    groups: FrameGroups
    imu: ImuBuild | None
    sin_flight_path: float | None
    notes: list[str] = field(default_factory=list)


def flight_path_sine(shot: Shot, t_s: float) -> float | None:
    """Sine of the radar flight-path angle (velocity above the horizontal) at ``t_s``."""
    if shot.radar is None or shot.radar.t_s.shape[0] < 2:
        return None
    r = shot.radar
    vel = np.array([np.interp(t_s, r.t_s, r.velocity_m_s[:, i]) for i in range(3)])
    speed = float(np.linalg.norm(vel))
    return float(vel[1] / speed) if speed > 0 else None


def build_stream(
    shot: Shot, atmosphere: AtmosphereModel, *, with_imu: bool = True, require_imu: bool = False
) -> StreamBuild:
    """The sample stream of a shot (see the module docstring).

    An IMU with a dead input (no usable sample for longer than
    :data:`~cevkf.pipeline.inputs.imu_inputs.DEAD_AFTER_S`: a held rate there would make
    the IMU-aided model wrong, not just uncertain) is not used: the stream is
    pressure-only, with a note saying why; with ``require_imu`` (``--imu``) that is an
    :class:`InputError` naming the input and the stretch.
    """
    layout = shot.meta.layout
    groups = group_frames(shot)
    kk, n = groups.index.shape
    notes: list[str] = []
    t_all, v_all, ok_all = tap_samples(shot, groups)
    present = groups.index >= 0
    for j, un in enumerate(groups.unmatched):
        if un:
            notes.append(f"tap {layout.tap_ids[j]}: {int(un)} samples matched no frame")
    # Flatten: epochs in order, samples of an epoch in time order.
    order_t = np.where(present, t_all, np.inf)
    within = np.argsort(order_t, axis=1, kind="stable")
    rows = np.repeat(np.arange(kk), n).reshape(kk, n)
    sel_rows = rows[np.arange(kk)[:, None], within]
    sel_cols = within
    keep = present[sel_rows, sel_cols]
    r_idx = sel_rows[keep]
    c_idx = sel_cols[keep]
    counts = present.sum(axis=1)
    first = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    amb = flight_ambient(shot, atmosphere, groups.epoch_t_s)
    p_inf = np.asarray(amb.p_pa, dtype=float).reshape(-1)
    sound = np.asarray(amb.a_m_s, dtype=float).reshape(-1)
    imu = build_imu_inputs(shot) if with_imu else None
    if imu is not None:
        notes += imu.notes
    if imu is not None and imu.dead:
        where = "; ".join(f"{n} from t = {a:.4f} s to {b:.4f} s" for n, a, b in imu.dead)
        if require_imu:
            raise InputError(
                f"--imu: IMU inputs without a usable sample for more than {DEAD_AFTER_S:g} s "
                f"({where}): the IMU-aided model cannot be used (--no-imu: pressure-only)",
                field="channels",
            )
        notes.append(
            f"IMU inputs without a usable sample for more than {DEAD_AFTER_S:g} s ({where}): "
            "the IMU is not used, the estimate is pressure-only (the ncr model)"
        )
        imu = None
    stream = SampleStream(
        groups.epoch_t_s,
        first,
        p_inf,
        sound,
        t_all[r_idx, c_idx],
        c_idx.astype(np.int64),
        v_all[r_idx, c_idx],
        ok_all[r_idx, c_idx],
        imu.inputs if imu is not None else None,
    )
    weight = np.where(ok_all, 1.0 / layout.noise_sigma_pa[None, :] ** 2, 0.0)
    # The batch method's instants: the same frames (cevkf.pipeline.offline.batch_job.pressure_data).
    instants = PressureData(groups.epoch_t_s, v_all, weight, p_inf)
    sin_fp = flight_path_sine(shot, float(groups.epoch_t_s[0]))
    return StreamBuild(stream, instants, groups, imu, sin_fp, notes)
