"""Names the simulator accepts, importable without numpy (the command line's choices)."""

from __future__ import annotations

# The truths of the forms the estimators know (and no model error): a campaign's default.
KNOWN_FORM_TRUTHS = ("table", "newtonian", "fads", "shifted")
# ``perturbed``: a departure of random form (cevkf.sim.departure).
PRESSURE_TRUTHS = (*KNOWN_FORM_TRUTHS, "perturbed")
SHOT_FORMATS = ("csv", "parquet")
