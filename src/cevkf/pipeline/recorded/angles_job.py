"""``cevkf angles``: the IMU/radar flight angles of a shot, written as a result set."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cevkf.pipeline.recorded.imu_angles import ImuAngles
from cevkf.shot.checks import check_shot
from cevkf.shot.model import Shot
from cevkf.tables import atomic_path, write_csv_atomic


def angles_frame(res: ImuAngles) -> pd.DataFrame:
    """One row per preprocessed instant: the angles (degrees at this edge) and their sigmas."""
    sig = res.sigma
    bridged = np.zeros(res.t_s.shape, dtype=bool)
    repaired = np.zeros(res.t_s.shape, dtype=bool)
    for kind in ("gyro", "mag"):
        bridged |= res.pre.vector_bridged(kind)
    for n, ch in res.pre.channels.items():
        if ch.kind == "gyro":
            repaired |= res.pre.repaired[n]
    return pd.DataFrame(
        {
            "t_s": res.t_s,
            "mach": res.mach,
            "alpha_deg": np.degrees(res.alpha_rad),
            "beta_deg": np.degrees(res.beta_rad),
            "alpha_t_deg": np.degrees(res.alpha_t_rad),
            "mach_sigma": sig[:, 0],
            "alpha_sigma_deg": np.degrees(sig[:, 1]),
            "beta_sigma_deg": np.degrees(sig[:, 2]),
            "alpha_t_sigma_deg": np.degrees(sig[:, 3]),
            "psi_mag_deg": np.degrees(res.psi_rad),
            "theta_mag_deg": np.degrees(res.theta_rad),
            "phi_mag_deg": np.degrees(res.phi_rad),
            "speed_m_s": res.speed_m_s,
            "q_inf_pa": res.q_inf_pa,
            "bridged": bridged,
            "gyro_repaired": repaired,
        }
    )


def write_angles_outputs(
    res: ImuAngles, shot: Shot, out: str | Path, extra: dict[str, Any]
) -> dict[str, Any]:
    """Write ``angles.csv`` and ``summary.json`` into ``out`` (a staging directory)."""
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv_atomic(angles_frame(res), out_dir / "angles.csv")
    warnings = [*check_shot(shot), *res.notes]
    summary = {
        "shot": shot.meta.shot_id,
        "method": "imu/radar (thesis 3.1)",
        "instants": int(res.t_s.shape[0]),
        **res.summary,
        "median_sigma": {
            "mach": float(np.median(res.sigma[:, 0])),
            "alpha_deg": float(np.degrees(np.median(res.sigma[:, 1]))),
            "beta_deg": float(np.degrees(np.median(res.sigma[:, 2]))),
        },
        "warnings": warnings,
        **extra,
    }
    with atomic_path(out_dir / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return summary
