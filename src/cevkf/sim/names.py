"""Names the simulator accepts, importable without numpy (the command line's choices)."""

from __future__ import annotations

PRESSURE_TRUTHS = ("table", "newtonian", "fads", "shifted", "perturbed")
SHOT_FORMATS = ("csv", "parquet")
