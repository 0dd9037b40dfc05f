"""Figures of shots (matplotlib, non-interactive backend)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cevkf.shot.model import Shot
from cevkf.tables import atomic_path


def _save(fig: Any, path: str | Path, dpi: int, fmt: str | None = None) -> Path:
    """Lay out, write atomically (format ``fmt``, else from the suffix), close."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    target = Path(path)
    try:
        with atomic_path(target) as tmp:
            fig.savefig(tmp, dpi=dpi, format=fmt or target.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return target


def _decimate(t: np.ndarray, v: np.ndarray, n: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    step = max(1, t.shape[0] // n)
    return t[::step], v[::step]


def plot_shot(shot: Shot, path: str | Path, *, dpi: int = 110, fmt: str | None = None) -> Path:
    """Channels of a shot at a glance, in the manner of the thesis's figures 3.2-3.4, 7.2.

    Panels: tap pressures, accelerations, angular rates, magnetic field, and
    Mach / flight angles (truth when present, else radar speed).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(13, 10), sharex=True)
    ax = axes.ravel()
    for ch in shot.pressure_channels():
        t, v = _decimate(ch.t_s, ch.values)
        ax[0].plot(t, v / 1e3, lw=0.7, label=ch.name)
    for ch in shot.channels_of("blind_pressure"):
        t, v = _decimate(ch.t_s, ch.values)
        ax[0].plot(t, v / 1e3, lw=0.7, color="k", ls=":", label=ch.name)
    ax[0].set_ylabel("tap pressure (kPa)")
    ax[0].legend(ncol=5, fontsize=7)
    for ch in shot.channels_of("accel"):
        t, v = _decimate(ch.t_s, ch.values)
        ax[1].plot(t, v, lw=0.7, label=ch.name)
    ax[1].set_ylabel("specific force (m/s²)")
    ax[1].legend(fontsize=7)
    for ch in shot.channels_of("gyro"):
        t, v = _decimate(ch.t_s, ch.values)
        ax[2].plot(t, np.degrees(v), lw=0.7, label=ch.name)
    ax[2].set_ylabel("angular rate (deg/s)")
    ax[2].legend(fontsize=7)
    for ch in shot.channels_of("mag"):
        t, v = _decimate(ch.t_s, ch.values)
        ax[3].plot(t, v, lw=0.7, label=ch.name)
    ax[3].set_ylabel("magnetic field (µT)")
    ax[3].legend(fontsize=7)
    if shot.truth is not None:
        tr = shot.truth.table
        t, m = _decimate(tr["t_s"].to_numpy(), tr["mach"].to_numpy())
        ax[4].plot(t, m, color="C0", label="Mach (truth)")
        for col, lab in (("alpha_deg", "α"), ("beta_deg", "β"), ("alpha_t_deg", "αT")):
            t, v = _decimate(tr["t_s"].to_numpy(), tr[col].to_numpy())
            ax[5].plot(t, v, lw=0.7, label=f"{lab} (truth)")
        ax[5].set_ylabel("angle (deg)")
        ax[5].legend(fontsize=7)
    # Mach three ways: the nose tap as a stagnation probe and the radar (thesis
    # figure 7.3), and the truth when the shot is simulated.
    from cevkf.pipeline.inputs.ambient import radar_mach, shot_atmosphere
    from cevkf.pipeline.offline.batch_job import pressure_data, stagnation_mach

    atm = shot_atmosphere(shot)
    data = pressure_data(shot, atm)
    t, m = _decimate(data.t_s, stagnation_mach(shot, data))
    ax[4].plot(t, m, lw=0.6, color="C2", label="Mach, nose tap as stagnation probe")
    rm = radar_mach(shot, atm, data.t_s)
    if rm is not None:
        assert shot.radar is not None
        inside = (shot.radar.t_s >= data.t_s[0]) & (shot.radar.t_s <= data.t_s[-1])
        ax[4].plot(
            shot.radar.t_s[inside],
            rm[np.searchsorted(data.t_s, shot.radar.t_s[inside]).clip(0, data.t_s.shape[0] - 1)],
            "o",
            ms=3,
            color="C3",
            label="Mach, radar",
        )
    ax[4].set_ylabel("Mach")
    ax[4].legend(fontsize=7)
    for a in axes[-1]:
        a.set_xlabel("time after muzzle exit (s)")
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(f"{shot.meta.shot_id} ({shot.meta.source}, layout {shot.meta.layout.name})")
    return _save(fig, path, dpi, fmt)


def plot_sweep(
    sweep: pd.DataFrame, path: str | Path, *, dpi: int = 110, fmt: str | None = None
) -> Path:
    """Bounds against the swept ring's cone angle."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    c = sweep["cone_deg"]
    for label, ls in (("known", "-"), ("joint", "--")):
        ax[0].plot(c, sweep[f"alpha_sigma_deg_{label}_median"], ls, label=f"α, {label} cal.")
        ax[0].plot(c, sweep[f"beta_sigma_deg_{label}_median"], ls, label=f"β, {label} cal.")
        ax[1].plot(c, sweep[f"mach_sigma_{label}_median"], ls, label=f"M, {label} cal.")
    ax[0].set_ylabel("median bound (deg)")
    ax[1].set_ylabel("median bound of Mach")
    for a in ax:
        a.set_xlabel("cone angle of the swept ring (deg)")
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    return _save(fig, path, dpi, fmt)
