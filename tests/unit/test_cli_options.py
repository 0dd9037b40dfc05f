"""Command-line options whose numbers are written out to keep the start light."""

from __future__ import annotations

import argparse

import pytest

from cevkf.cli import build_parser
from cevkf.core.modelerror import DEFAULT_SHAPES, MAX_SHAPES
from cevkf.pipeline.live.realtime import RealtimeOptions
from cevkf.pipeline.models.model_error import ModelErrorOptions


def _action(command: str, dest: str) -> argparse.Action:
    root = build_parser()
    sub = next(a for a in root._actions if isinstance(a, argparse._SubParsersAction))
    return next(a for a in sub.choices[command]._actions if a.dest == dest)


@pytest.mark.parametrize("command", ["smooth", "batch", "run", "montecarlo", "replay", "live"])
def test_model_shapes_option_matches_the_estimators(command: str) -> None:
    act = _action(command, "model_shapes")
    assert list(act.choices) == list(range(MAX_SHAPES + 1))  # type: ignore[arg-type]
    assert act.default == DEFAULT_SHAPES == ModelErrorOptions().shapes == RealtimeOptions().shapes
