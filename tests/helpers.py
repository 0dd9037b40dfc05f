"""Shared test helpers (no assertions about values the code produced earlier)."""

from __future__ import annotations

import numpy as np

from cevkf.aerodb import AeroDatabase, bind, builtin_database
from cevkf.layouts import TapLayout, load_layout
from cevkf.pressure import SeriesPressureModel


def layout_at(cone_deg: list[float], clock_deg: list[float]) -> TapLayout:
    n = len(cone_deg)
    return TapLayout(
        tuple(f"T{i}" for i in range(n)),
        np.radians(cone_deg),
        np.radians(clock_deg),
        np.full(n, 1.4e6),
        np.full(n, 1.4e3),
        name="test",
    )


def default_series(
    layout: str | TapLayout = "9tap", db: AeroDatabase | None = None
) -> SeriesPressureModel:
    lay = load_layout(layout) if isinstance(layout, str) else layout
    return bind(builtin_database("series") if db is None else db, lay)
