#!/usr/bin/env python3
"""Statistics of the default simulated shots against the thesis's flight CEV-TM-4.

    python tools/shot_stats.py [--seed 0] [--shots 30] [--layout 9tap] [--config FILE] [-q]

Simulates the default shot (``--seed``, full telemetry rate) and ``--shots`` more
shots of the default distribution (seeds 1..N at one fifth of the telemetry rate:
each seed draws its own launch tip-off, see docs/simulator.md), and prints every
statistic over the record window (telemetry.record_start_s .. + duration_s) next to
the range read off the thesis, with the line of
``/work/shared/reference/000_77a37ad1542128ad.txt`` (or of BRIEF.md where the thesis
gives no number) it comes from.

Reading a figure: the thesis's plots are MATLAB figures with automatic axis limits,
so an axis limit is the plotted data's extreme rounded outwards to the next tick. A
statistic "at the limit L" then lies between L and the next tick inwards; a quarter
of a tick is added on either side for the noise of plotted measured data.

The exit code is 1 if the median over the shots of any statistic falls outside its
range, or no shot (or every shot) has clipped gyro samples.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cevkf.layouts import load_layout
from cevkf.progress import progress
from cevkf.shot.model import Shot
from cevkf.sim.config import SimConfig, load_config
from cevkf.sim.simulate import SimulationResult, simulate_shot


@dataclass(frozen=True)
class Statistic:
    """A statistic of one shot with the range the thesis gives and where it says so."""

    name: str
    lo: float
    hi: float
    source: str
    value: Callable[[Shot, SimConfig], float]


def _tick_range(limit: float, tick: float, inward: float) -> tuple[float, float]:
    """The values an autoscaled axis limit allows, widened by a quarter tick.

    ``inward`` is +1 for a lower limit (the data lie above it), -1 for an upper one.
    """
    a, b = limit, limit + inward * tick
    lo, hi = min(a, b), max(a, b)
    lo = lo - tick / 4 if limit <= 0 or lo - tick / 4 >= 0 else 0.0  # a magnitude stays >= 0
    return lo, hi + tick / 4


def _truth(shot: Shot) -> dict[str, np.ndarray]:
    assert shot.truth is not None
    return {c: shot.truth.table[c].to_numpy(dtype=float) for c in shot.truth.table.columns}


def _mach1_fraction(shot: Shot, cfg: SimConfig) -> float:
    tr = _truth(shot)
    t1 = float(np.interp(1.0, tr["mach"][::-1], tr["t_s"][::-1]))
    tel = cfg.telemetry
    return (t1 - tel.record_start_s) / tel.duration_s


def _alpha_t(shot: Shot) -> np.ndarray:
    return _truth(shot)["alpha_t_deg"]


def _max_abs(*cols: str) -> Callable[[Shot, SimConfig], float]:
    def f(shot: Shot, cfg: SimConfig) -> float:
        tr = _truth(shot)
        return float(max(np.max(np.abs(tr[c])) for c in cols))

    return f


def _mag_component_max(shot: Shot, cfg: SimConfig) -> float:
    # The 99th percentile, not the maximum: the white noise's tails grow with the rate.
    return float(max(np.percentile(np.abs(c.values), 99) for c in shot.channels_of("mag")))


def _lateral_half_range(shot: Shot, cfg: SimConfig) -> float:
    tr = _truth(shot)
    return float(max(np.ptp(tr[c]) / 2 for c in ("fy_m_s2", "fz_m_s2")))


def statistics() -> list[Statistic]:
    """The thesis's numbers for CEV-TM-4 (figures 3.3, 3.4, 3.9; text lines cited)."""
    ax0 = _tick_range(-1200.0, 200.0, +1)  # figure 3.3, a_x axis from -1200 (line 345)
    ax1 = _tick_range(-200.0, 200.0, -1)  # ... to -200 (line 347), ticks of 200
    # a_y axis -60..-20, a_z -40..20 (lines 359-375), ticks of 20: the larger span lies
    # within [60 - 2 ticks, 60], half of it in [10, 30]; a quarter tick of the span.
    lat = (10.0 - 2.5, 30.0 + 2.5)
    pmin = _tick_range(1000.0, 200.0, +1)  # figure 3.4, p axis 1000..1400 (lines 415-417)
    pmax = _tick_range(1400.0, 200.0, -1)
    qr = _tick_range(2000.0, 1000.0, -1)  # q, r axes +-2000, ticks 1000 (lines 421-429)
    amax = _tick_range(20.0, 10.0, -1)  # figure 3.9, alpha axis +-20, ticks 10 (603-605)
    bmax = _tick_range(20.0, 20.0, -1)  # beta axis +-20, ticks 20 (lines 611-613)
    atmin = _tick_range(10.0, 10.0, +1)  # alpha_t axis 10..30, ticks 10 (lines 619-621)
    atmax = _tick_range(30.0, 10.0, -1)
    bcomp = _tick_range(0.5, 0.1, -1)  # B_x axis from -0.5 G, ticks 0.1 (lines 389-391)
    return [
        Statistic(
            "Mach at muzzle exit",
            2.5,
            3.0,
            "BRIEF s.7 (not in the thesis text)",
            lambda s, c: float(s.meta.launch["mach"]),
        ),
        Statistic(
            "Mach 1 at fraction of the record",
            0.3,
            0.5,
            "l.745: 'around 0.5 seconds' of a 0.3-0.8 s record (l.345)",
            _mach1_fraction,
        ),
        Statistic(
            "Mach at end of record",
            0.5,
            0.9,
            "l.1397: the region of interest ends at Mach 0.5; subsonic after 0.5 s (l.745)",
            lambda s, c: float(_truth(s)["mach"][-1]),
        ),
        Statistic(
            "axial accel at record start (m/s^2)",
            *ax0,
            "fig. 3.3 a_x axis -1200 (l.345), ticks 200 (l.347)",
            lambda s, c: float(_truth(s)["fx_m_s2"][0]),
        ),
        Statistic(
            "axial accel at record end (m/s^2)",
            *ax1,
            "fig. 3.3 a_x axis to -200 (l.347)",
            lambda s, c: float(_truth(s)["fx_m_s2"][-1]),
        ),
        Statistic(
            "lateral accel half range (m/s^2)",
            *lat,
            "fig. 3.3 a_y axis -60..-20, a_z -40..20 (l.359-375)",
            _lateral_half_range,
        ),
        Statistic(
            "roll rate min (deg/s)",
            *pmin,
            "fig. 3.4 p axis 1000.. (l.415)",
            lambda s, c: float(np.min(_truth(s)["p_deg_s"])),
        ),
        Statistic(
            "roll rate max (deg/s)",
            *pmax,
            "fig. 3.4 p axis ..1400 (l.417)",
            lambda s, c: float(np.max(_truth(s)["p_deg_s"])),
        ),
        Statistic(
            "max |q|, |r| (deg/s)",
            *qr,
            "fig. 3.4 q, r axes +-2000 (l.421-429), clipped (l.343)",
            _max_abs("q_deg_s", "r_deg_s"),
        ),
        Statistic("max |alpha| (deg)", *amax, "fig. 3.9 (l.603-605)", _max_abs("alpha_deg")),
        Statistic("max |beta| (deg)", *bmax, "fig. 3.9 (l.611-613)", _max_abs("beta_deg")),
        Statistic(
            "alpha_t min (deg)",
            *atmin,
            "fig. 3.9 alpha_t axis 10.. (l.619)",
            lambda s, c: float(np.min(_alpha_t(s))),
        ),
        Statistic(
            "alpha_t max (deg)",
            *atmax,
            "fig. 3.9 alpha_t axis ..30 (l.621)",
            lambda s, c: float(np.max(_alpha_t(s))),
        ),
        Statistic(
            "|B component| 99th percentile (uT)",
            100.0 * bcomp[0],
            100.0 * bcomp[1],
            "fig. 3.3 B_x axis -0.5..-0.3 G (l.389-391); 1 G = 100 uT",
            _mag_component_max,
        ),
    ]


def gyro_clipped(shot: Shot) -> int:
    """Gyro samples at a rail (saturated per docs/shot_format.md)."""
    return sum(int(c.saturated().sum()) for c in shot.channels_of("gyro"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seed", type=int, default=0, help="the default shot's seed (default 0)")
    ap.add_argument(
        "--shots", type=int, default=30, help="shots of the distribution, seeds 1..N (default 30)"
    )
    ap.add_argument("--layout", default="9tap")
    ap.add_argument("--config")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    args = ap.parse_args(argv)
    cfg = load_config(args.config)
    layout = load_layout(args.layout)
    tel = cfg.telemetry
    fast = dataclasses.replace(
        cfg, telemetry=dataclasses.replace(tel, frame_rate_hz=tel.frame_rate_hz / 5)
    )
    stats = statistics()
    with progress("simulating", quiet=args.quiet) as task:
        task.update(total=1 + args.shots)
        default: SimulationResult = simulate_shot(layout, cfg, args.seed)
        task.update(advance=1)
        shots = []
        for seed in range(1, args.shots + 1):
            shots.append(simulate_shot(layout, fast, seed).shot)
            task.update(advance=1, description=f"seed {seed}")
    values = np.array([[st.value(s, fast) for st in stats] for s in shots])
    clipped = np.array([gyro_clipped(s) for s in shots])
    d_shot = default.shot
    print(
        f"record {tel.record_start_s:.2f}-{tel.record_start_s + tel.duration_s:.2f} s after "
        f"muzzle exit; default shot: seed {args.seed}, layout {args.layout}, "
        f"{gyro_clipped(d_shot)} gyro samples clipped at +-{cfg.gyro.range_deg_s:g} deg/s"
    )
    print(
        f"distribution: seeds 1..{args.shots} at {fast.telemetry.frame_rate_hz:g} Hz; "
        f"'in' = fraction of those shots inside the thesis range"
    )
    head = f"{'statistic':<36}{'thesis range':>18}{'seed ' + str(args.seed):>10}"
    print(f"{head}{'median':>9}{'10-90 %':>16}{'in':>6}  ok  source")
    bad = 0
    for k, st in enumerate(stats):
        col = values[:, k]
        med = float(np.median(col))
        ok = st.lo <= med <= st.hi
        bad += not ok
        inside = float(np.mean((col >= st.lo) & (col <= st.hi)))
        spread = f"{np.percentile(col, 10):.4g}..{np.percentile(col, 90):.4g}"
        print(
            f"{st.name:<36}{f'[{st.lo:.4g}, {st.hi:.4g}]':>18}{st.value(d_shot, cfg):>10.4g}"
            f"{med:>9.4g}{spread:>16}{inside:>6.2f}  {'yes' if ok else 'NO '} {st.source}"
        )
    frac = float(np.mean(clipped > 0))
    ok = 0.0 < frac < 1.0
    bad += not ok
    print(
        f"{'shots with clipped gyro samples':<36}{'(0, 1)':>18}{int(gyro_clipped(d_shot) > 0):>10d}"
        f"{frac:>9.2f}{'':>16}{'':>6}  {'yes' if ok else 'NO '} l.343: the gyros clipped"
    )
    if cfg.vehicle.cg_offset_z_m != 0.0:
        aero = default.trajectory.model.aero
        print(
            f"CG offset {cfg.vehicle.cg_offset_z_m * 1e3:g} mm: trim alpha_t "
            f"{np.degrees(aero.trim_alpha_t(2.5)):.2f} deg at Mach 2.5, "
            f"{np.degrees(aero.trim_alpha_t(0.7)):.2f} deg at Mach 0.7 "
            "(design: 21.46 and 12.21, l.1231)"
        )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
