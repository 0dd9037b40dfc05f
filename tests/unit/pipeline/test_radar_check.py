"""The check of an estimate's Mach against the radar's (cevkf.pipeline.quality.radar_check).

The statistic against its closed form on a radar track of known speed, and
through the batch job with the radar kept out of its prior: a radar whose
speed is 6 % off the flight's is disagreed with by the pressures' Mach, and
said so; the true radar is not.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from cevkf.atmosphere import StandardAtmosphere
from cevkf.layouts import load_layout
from cevkf.pipeline.inputs.ambient import radar_fix_mach
from cevkf.pipeline.offline.batch_job import run_batch
from cevkf.pipeline.quality.radar_check import (
    RADAR_COMMON_REL,
    RADAR_Z_LIMIT,
    radar_agreement,
    radar_notes,
)
from cevkf.shot.model import RadarTrack, Shot
from cevkf.sim.config import SimConfig
from cevkf.sim.simulate import simulate_shot


def _with_radar(shot: Shot, speed_m_s: float, n: int = 12) -> Shot:
    """``shot`` with a level radar track at constant speed, fixes every 10 ms from t = 0."""
    t = 0.01 * np.arange(n)
    vel = np.tile([speed_m_s, 0.0, 0.0], (n, 1))
    pos = np.column_stack([speed_m_s * t, np.zeros(n), np.zeros(n)])
    return dataclasses.replace(shot, radar=RadarTrack(t, pos, vel))


@pytest.fixture(scope="module")
def radar_shot(short_sim) -> Shot:  # type: ignore[no-untyped-def]
    return _with_radar(short_sim.shot, 700.0)


def test_radar_fix_mach_is_speed_over_the_sound_speed(radar_shot: Shot) -> None:
    atm = StandardAtmosphere()
    t, m = radar_fix_mach(radar_shot, atm)  # type: ignore[misc]
    alt = float(radar_shot.meta.launch.get("altitude_m", 0.0))
    a = float(np.asarray(atm.at(np.array([alt])).a_m_s)[0])
    assert np.allclose(m, 700.0 / a, rtol=1e-12, atol=0)
    assert t.shape == (12,)


def test_the_statistic_is_its_closed_form(radar_shot: Shot) -> None:
    atm = StandardAtmosphere()
    _, m_fix = radar_fix_mach(radar_shot, atm)  # type: ignore[misc]
    m0 = float(m_fix[0])
    t = np.linspace(0.0, 0.105, 50)  # fixes 0 .. 10 inside (0.11 is past the end)
    sig = np.full(t.shape, 0.004)
    fix_sigma = 0.01
    for offset in (0.0, 0.02, -0.05):
        a = radar_agreement(radar_shot, atm, t, np.full(t.shape, m0 + offset), sig, fix_sigma)
        assert a is not None
        n = 11
        expect = np.sqrt(fix_sigma**2 / n + (RADAR_COMMON_REL * m0) ** 2 + 0.004**2)
        assert a.fixes == n
        assert a.mean_difference == pytest.approx(offset, abs=1e-12)
        assert a.sigma == pytest.approx(expect, rel=1e-12, abs=0)
        assert a.z == pytest.approx(offset / expect, rel=1e-12, abs=1e-12)
        notes = radar_notes(a, "smoother")
        assert bool(notes) == (abs(offset / expect) > RADAR_Z_LIMIT)
        if notes:
            assert "smoother" in notes[0] and f"{offset:+.4f}" in notes[0]


def test_no_check_without_radar_or_enough_fixes(radar_shot: Shot) -> None:
    atm = StandardAtmosphere()
    t = np.linspace(0.0, 0.015, 10)  # two fixes inside
    m = np.full(t.shape, 2.0)
    s = np.full(t.shape, 0.01)
    assert radar_agreement(radar_shot, atm, t, m, s, 0.01) is None
    no_radar = dataclasses.replace(radar_shot, radar=None)
    assert radar_agreement(no_radar, atm, np.linspace(0, 0.1, 10), m, s, 0.01) is None
    assert radar_notes(None, "batch solution") == []


@pytest.fixture(scope="module")
def batch_shot() -> Shot:
    """0.3 s at 2300 Hz (radar fixes every 50 ms: six inside), table truth."""
    cfg = SimConfig()
    tel = dataclasses.replace(cfg.telemetry, duration_s=0.3, frame_rate_hz=2300.0)
    return simulate_shot(load_layout("9tap"), dataclasses.replace(cfg, telemetry=tel), 2,
                         pressure_truth="table").shot  # fmt: skip


@pytest.mark.slow
def test_the_batch_job_says_when_its_mach_disagrees_with_the_radar(
    batch_shot: Shot, tmp_path: Path
) -> None:
    # The radar kept out of the prior: the check is then independent of the estimate.
    prior = tmp_path / "prior.json"
    prior.write_text(json.dumps({"mach_source": "none"}))
    run = run_batch(batch_shot, prior_path=prior)
    agree = run.consistency["radar_mach"]
    assert agree is not None and agree["fixes"] >= 3
    assert abs(agree["z"]) < RADAR_Z_LIMIT
    assert not any("radar's by" in n for n in run.notes)
    # A radar reading 6 % fast (0.07 in Mach): the pressures' Mach disagrees, and says so.
    radar = batch_shot.radar
    assert radar is not None
    fast = dataclasses.replace(batch_shot, radar=dataclasses.replace(
        radar, velocity_m_s=radar.velocity_m_s * 1.06))  # fmt: skip
    off = run_batch(fast, prior_path=prior)
    z = off.consistency["radar_mach"]["z"]
    assert z < -RADAR_Z_LIMIT
    assert any("Mach differs from the radar's by -" in n for n in off.notes)
