"""``cevkf check --json`` writes each check's figures as JSON numbers (issue 20, item F)."""

from __future__ import annotations

import argparse
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from cevkf.cli import check_cmd
from cevkf.pipeline.offline.checks import CheckResult


def _strict(name: str) -> None:
    raise AssertionError(f"{name} is not a JSON number")


def test_check_json_numbers_are_numbers(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # What the checks may hand over: numpy scalars (float32 is no float subclass, numpy's
    # bool no bool), a figure that is not finite, a check without a limit.
    rows = [
        CheckResult("a", "1.0e-07", "<= 1e-6", np.bool_(True), np.float64(1e-7), 1e-6),
        CheckResult("b", "0.5", ">= 0.90", np.bool_(False), np.float32(0.5), np.float32(0.9)),
        CheckResult("c", "nan", "finite", False, float("nan"), math.inf),
        CheckResult("d", "1.02", "in [0.98, 1.03]", True, 1.02, None),
    ]
    monkeypatch.setattr("cevkf.shot.io.read_shot", lambda _: SimpleNamespace(
        meta=SimpleNamespace(shot_id="S1")))  # fmt: skip
    monkeypatch.setattr("cevkf.pipeline.offline.smooth_job.run_smooth",
                        lambda *a, **k: SimpleNamespace(notes=[]))  # fmt: skip
    monkeypatch.setattr("cevkf.pipeline.offline.checks.run_checks", lambda *a, **k: rows)
    args = argparse.Namespace(shot="S1", filter="ekf", imu=None, prior=None, database="default",
                              epochs=10, json=True, quiet=True)  # fmt: skip
    assert check_cmd.run(args) == 5
    doc = json.loads(capsys.readouterr().out, parse_constant=_strict)
    got = [(c["passed"], c["measured"], c["limit"]) for c in doc["checks"]]
    assert got == [(True, 1e-7, 1e-6), (False, 0.5, pytest.approx(0.9)), (False, None, None),
                   (True, 1.02, None)]  # fmt: skip
    for c in doc["checks"]:
        assert type(c["passed"]) is bool
        assert c["measured"] is None or type(c["measured"]) is float
        assert c["limit"] is None or type(c["limit"]) is float
    assert doc["passed"] is False and doc["shot"] == "S1"
