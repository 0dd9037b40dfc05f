"""Campaign plans: seeds, randomised conditions, truths, manifests."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cevkf.campaign.plan import (
    CAMPAIGN_STREAM,
    DEFAULT_RANGES,
    CampaignSettings,
    RunSpec,
    check_settings,
    plan_run,
)
from cevkf.sim.config import SimConfig
from cevkf.sim.simulate import flown_launch


def test_runs_take_consecutive_seeds_and_cycle_the_truths() -> None:
    s = CampaignSettings(first_seed=40)
    specs = [plan_run(s, i) for i in range(9)]
    assert [r.seed for r in specs] == list(range(40, 49))
    assert [r.truth for r in specs] == ["table", "newtonian", "fads", "shifted"] * 2 + ["table"]


def test_a_spec_is_a_function_of_settings_and_index_only() -> None:
    s = CampaignSettings(first_seed=3)
    a = plan_run(s, 7)
    assert plan_run(s, 7) == a  # asked again: the same
    assert plan_run(CampaignSettings(first_seed=10), 0) == a.__class__(
        **{**a.__dict__, "index": 0, "truth": "table"}
    )  # the same seed in another campaign: the same shot and draws
    back = RunSpec.from_dict(json.loads(json.dumps(a.to_dict())))
    assert back == a


def test_draws_are_uniform_in_their_ranges_from_the_campaign_stream() -> None:
    s = CampaignSettings(first_seed=0)
    draws = np.array([list(plan_run(s, i).draws.values()) for i in range(400)])
    lo = np.array([r[0] for r in DEFAULT_RANGES.values()])
    hi = np.array([r[1] for r in DEFAULT_RANGES.values()])
    assert np.all(draws >= lo) and np.all(draws <= hi)
    u = (draws - lo) / (hi - lo)
    assert np.allclose(u.mean(axis=0), 0.5, atol=0.05)  # 400 uniforms: sigma 0.014
    # Reproduced by hand: one uniform per known quantity, in order, from the own stream.
    rng = np.random.default_rng(np.random.SeedSequence(5, spawn_key=(CAMPAIGN_STREAM,)))
    assert np.allclose(lo + (hi - lo) * rng.random(6), list(plan_run(s, 5).draws.values()))


def test_draws_reach_the_simulator_configuration() -> None:
    s = CampaignSettings(first_seed=0, duration_s=0.2, rate_hz=1500.0, record_start_s=0.25)
    r = plan_run(s, 2)
    cfg = r.sim_config()
    assert cfg.launch.mach == r.draws["mach"]
    assert cfg.launch.tip_off_angle_deg == r.draws["tip_off_angle_deg"]
    assert cfg.atmosphere.delta_t_k == r.draws["delta_t_k"]
    assert (cfg.telemetry.duration_s, cfg.telemetry.frame_rate_hz) == (0.2, 1500.0)
    assert cfg.telemetry.record_start_s == 0.25
    assert cfg.vehicle == SimConfig().vehicle  # the rest as the base configuration


def test_no_randomisation_flies_the_base_launch() -> None:
    s = CampaignSettings(first_seed=100, ranges={}, rate_hz=11500.0)
    cfg = plan_run(s, 0).sim_config()
    base = SimConfig()
    assert cfg.launch == base.launch
    assert cfg.telemetry.frame_rate_hz == 11500.0
    # The simulator's own tip-off draw still differs between seeds.
    assert flown_launch(cfg.launch, 100) != flown_launch(cfg.launch, 101)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"truths": ("exact",)}, "unknown pressure truth"),
        ({"estimators": ()}, "at least one estimator"),
        ({"ranges": {"mass": (1.0, 2.0)}}, "unknown quantity"),
        ({"ranges": {"mach": (3.0, 2.0)}}, "LO <= HI"),
        ({"ranges": {"mach": (2.0, 20.0)}}, "launch.mach"),
    ],
)
def test_impossible_settings_are_refused(change: dict[str, object], message: str) -> None:
    s = CampaignSettings(**change)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=message):
        check_settings(s)


def test_settings_round_trip_through_json() -> None:
    s = CampaignSettings(first_seed=9, truths=("fads",), ranges={"mach": (2.5, 2.6)})
    assert CampaignSettings.from_dict(json.loads(json.dumps(s.to_dict()))) == s
