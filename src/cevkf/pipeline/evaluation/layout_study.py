"""The tap-layout study (thesis s.5.4): Cramer-Rao bounds along a flight envelope."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from cevkf.aerodb import bind, load_database
from cevkf.core.types import FloatArray
from cevkf.errors import InputError
from cevkf.estimators.crb import layout_bound
from cevkf.layouts import TapLayout
from cevkf.progress import Task
from cevkf.shot.model import Shot
from cevkf.sim.config import SimConfig
from cevkf.sim.simulate import atmosphere_from_config, simulate_trajectory


@dataclass(frozen=True)
class Envelope:
    """Flight conditions to evaluate bounds at."""

    mach: FloatArray
    alpha_rad: FloatArray
    beta_rad: FloatArray
    p_inf_pa: FloatArray
    record_instants: int
    source: str


def default_envelope(n_points: int = 200) -> Envelope:
    """The default simulated flight over its recorded window, ``n_points`` instants."""
    cfg = SimConfig()
    tel = cfg.telemetry
    atm = atmosphere_from_config(cfg)
    t_end = tel.record_start_s + tel.duration_s
    traj = simulate_trajectory(cfg, atm, t_end)
    t = np.linspace(tel.record_start_s, t_end, n_points)
    d = traj.air_data(t)
    return Envelope(
        d["mach"],
        d["alpha_rad"],
        d["beta_rad"],
        d["p_inf_pa"],
        round(tel.duration_s * tel.frame_rate_hz),
        "default simulated flight",
    )


def envelope_from_shot(shot: Shot, n_points: int = 200) -> Envelope:
    """The truth of a simulated shot as the envelope."""
    if shot.truth is None:
        raise InputError(f"shot {shot.meta.shot_id} has no truth to use as an envelope")
    tab = shot.truth.table
    idx = np.linspace(0, len(tab) - 1, n_points).round().astype(int)
    tr = tab.iloc[idx]
    return Envelope(
        tr["mach"].to_numpy(dtype=float),
        np.radians(tr["alpha_deg"].to_numpy()),
        np.radians(tr["beta_deg"].to_numpy()),
        tr["p_inf_pa"].to_numpy(dtype=float),
        len(tab),
        f"truth of {shot.meta.shot_id}",
    )


def study(
    layouts: list[TapLayout],
    env: Envelope,
    *,
    database: str | None = None,
    scale_sigma: float = 0.01,
    bias_sigma_pa: float = 6895.0,
    progress: Task | None = None,
) -> pd.DataFrame:
    """Median and worst bound of every layout, known and jointly estimated calibration.

    ``progress`` (see :mod:`cevkf.progress`) is advanced by one per layout.
    """
    db = load_database(database)
    rows = []
    for lay in layouts:
        if progress is not None:
            progress.update(description=f"bounds of {lay.name}")
        model = bind(db, lay)
        b = layout_bound(
            model,
            env.mach,
            env.alpha_rad,
            env.beta_rad,
            env.p_inf_pa,
            instants_per_point=env.record_instants / env.mach.shape[0],
            scale_sigma=scale_sigma,
            bias_sigma_pa=bias_sigma_pa,
        )
        row: dict[str, object] = {"layout": lay.name, "taps": lay.n_taps}
        for label, sig in (("known", b.known_calibration), ("joint", b.joint_calibration)):
            row[f"mach_sigma_{label}_median"] = float(np.median(sig[:, 0]))
            row[f"alpha_sigma_deg_{label}_median"] = float(np.degrees(np.median(sig[:, 1])))
            row[f"beta_sigma_deg_{label}_median"] = float(np.degrees(np.median(sig[:, 2])))
            row[f"alpha_sigma_deg_{label}_max"] = float(np.degrees(np.max(sig[:, 1])))
        rows.append(row)
        if progress is not None:
            progress.update(advance=1)
    return pd.DataFrame(rows)


def ring_layout(base: TapLayout, cone_deg: float, ring: int, name: str) -> TapLayout:
    """``base`` with the taps of one ring moved to ``cone_deg``.

    Rings are the distinct non-zero cone angles in increasing order: ring 1 is
    the inner one, ring 2 the next.
    """
    cones = np.unique(np.round(base.cone_rad, 9))
    rings = cones[cones > 0]
    if not 1 <= ring <= rings.shape[0]:
        raise InputError(f"layout {base.name} has {rings.shape[0]} ring(s); no ring {ring}")
    target = rings[ring - 1]
    lam = np.where(np.isclose(base.cone_rad, target), np.radians(cone_deg), base.cone_rad)
    return TapLayout(
        base.tap_ids, lam, base.clock_rad, base.full_scale_pa, base.noise_sigma_pa, name=name
    )
