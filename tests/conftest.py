"""Test tiers follow the folders: unit/, reference/, property/, acceptance/."""

from __future__ import annotations

from pathlib import Path

import pytest

TIERS = ("unit", "reference", "property", "acceptance")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        parts = Path(str(item.fspath)).parts
        for tier in TIERS:
            if tier in parts:
                item.add_marker(getattr(pytest.mark, tier))


@pytest.fixture(scope="session")
def short_sim():  # type: ignore[no-untyped-def]
    """A short simulated 9-tap shot (40 ms of full-rate telemetry), shared by tests."""
    import dataclasses

    from cevkf.layouts import load_layout
    from cevkf.sim.config import SimConfig
    from cevkf.sim.simulate import simulate_shot

    cfg = SimConfig()
    cfg = dataclasses.replace(cfg, telemetry=dataclasses.replace(cfg.telemetry, duration_s=0.04))
    return simulate_shot(load_layout("9tap"), cfg, 7)
