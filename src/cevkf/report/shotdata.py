"""What a report takes from the shot itself: truth (simulated shots) and the Mach sources.

Both are plain tables, so that the figures never need the shot:

- the truth of (Mach, alpha, beta) and of every tap's scale and bias, when the
  shot has ``truth.csv`` / ``truth_taps.csv``;
- Mach from the nose tap read as a stagnation probe, and Mach from the radar
  speed, per instant (the thesis's figure 7.3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from cevkf.shot.model import Shot


@dataclass(frozen=True)
class ShotTables:
    """Tables of a shot for the report.

    Attributes
    ----------
    shot_id, source, layout : str
        From ``shot.json``.
    truth : DataFrame or None
        ``t_s`` (s), ``mach``, ``alpha_deg``, ``beta_deg`` of ``truth.csv``.
    truth_taps : DataFrame or None
        ``tap``, ``scale``, ``bias_pa`` (Pa): the true calibration.
    mach_sources : DataFrame or None
        ``t_s`` (s), ``mach_nose_tap`` (the nose tap as a stagnation probe, with the
        shot's a priori calibration), ``mach_radar`` (radar speed over the speed of
        sound, interpolated to the instant; NaN without radar).
    radar_points : DataFrame or None
        ``t_s`` (s), ``mach_radar``: the radar's own samples within the record.
    """

    shot_id: str
    source: str
    layout: str
    truth: pd.DataFrame | None
    truth_taps: pd.DataFrame | None
    mach_sources: pd.DataFrame | None
    radar_points: pd.DataFrame | None = None


def shot_tables(shot: Shot) -> ShotTables:
    """Truth and Mach sources of ``shot``."""
    from cevkf.pipeline.inputs.ambient import radar_mach, shot_atmosphere
    from cevkf.pipeline.offline.batch_job import pressure_data, stagnation_mach

    truth = None
    if shot.truth is not None:
        truth = shot.truth.table[["t_s", "mach", "alpha_deg", "beta_deg"]].copy()
    taps = None
    if shot.truth_taps is not None:
        tt = shot.truth_taps
        taps = pd.DataFrame({"tap": list(tt.tap_ids), "scale": tt.scale, "bias_pa": tt.bias_pa})
    atm = shot_atmosphere(shot)
    data = pressure_data(shot, atm)
    nose = stagnation_mach(shot, data)
    radar = radar_mach(shot, atm, data.t_s)
    sources = pd.DataFrame(
        {
            "t_s": data.t_s,
            "mach_nose_tap": nose,
            "mach_radar": np.full(data.t_s.shape, np.nan) if radar is None else radar,
        }
    )
    points = None
    if radar is not None and shot.radar is not None:
        rt = shot.radar.t_s
        inside = (rt >= data.t_s[0]) & (rt <= data.t_s[-1])
        rm = radar_mach(shot, atm, rt[inside])
        if rm is not None:
            points = pd.DataFrame({"t_s": rt[inside], "mach_radar": rm})
    meta = shot.meta
    return ShotTables(meta.shot_id, meta.source, meta.layout.name, truth, taps, sources, points)


__all__ = ["ShotTables", "shot_tables"]
