"""One campaign run: reproducible from its seed bit for bit, from its recorded spec alone."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cevkf.campaign.plan import CampaignSettings, RunSpec, plan_run
from cevkf.campaign.shot_run import SCORE_COLUMNS, execute_run
from cevkf.layouts import load_layout
from cevkf.sim.simulate import simulate_shot

pytestmark = pytest.mark.slow


def test_a_run_is_reproduced_bit_for_bit_from_its_recorded_spec() -> None:
    s = CampaignSettings(first_seed=21, duration_s=0.05, rate_hz=1000.0)
    spec = plan_run(s, 2)  # fads truth, randomised launch
    a = execute_run(spec)
    # The spec as it reads back from the run file, in a fresh object: the same run.
    again = RunSpec.from_dict(json.loads(json.dumps(a["spec"])))
    b = execute_run(again)
    assert a["spec"] == b["spec"]
    assert [r["estimator"] for r in a["rows"]] == ["batch", "filter", "smoother"]
    for ra, rb in zip(a["rows"], b["rows"], strict=True):
        assert ra["status"] == "ok"
        for c in SCORE_COLUMNS:
            if c != "time_s":
                assert ra[c] == rb[c] or (np.isnan(ra[c]) and np.isnan(rb[c])), c
    assert a["epochs"] == b["epochs"]
    # The shot itself: the recorded configuration, seed and truth fly the same shot.
    lay = load_layout(spec.layout)
    s1 = simulate_shot(lay, spec.sim_config(), spec.seed, pressure_truth=spec.truth).shot
    s2 = simulate_shot(lay, again.sim_config(), again.seed, pressure_truth=again.truth).shot
    assert s1.channels.keys() == s2.channels.keys()
    for name, ch in s1.channels.items():
        assert np.array_equal(ch.values, s2.channels[name].values, equal_nan=True), name
    assert s1.meta.shot_id.endswith("seed23")
    # ... and a different draw of the launch changes it (the draws are used).
    other = plan_run(CampaignSettings(first_seed=21, duration_s=0.05, rate_hz=1000.0,
                                      ranges={}), 2)  # fmt: skip
    s3 = simulate_shot(lay, other.sim_config(), other.seed, pressure_truth=other.truth).shot
    assert not np.array_equal(s1.truth.alpha_rad, s3.truth.alpha_rad)
