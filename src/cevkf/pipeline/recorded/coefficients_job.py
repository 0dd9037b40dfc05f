"""``cevkf coefficients``: the aerodynamic coefficients of a shot, written as a result set."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from cevkf.pipeline.recorded.coefficients import Coefficients
from cevkf.shot.checks import check_shot
from cevkf.shot.model import Shot
from cevkf.tables import atomic_path, write_csv_atomic


def write_coefficients_outputs(
    coef: Coefficients, shot: Shot, out: str | Path, extra: dict[str, Any]
) -> dict[str, Any]:
    """Write ``coefficients.csv``, ``derivatives.csv`` and ``summary.json`` into ``out``."""
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv_atomic(coef.instants, out_dir / "coefficients.csv")
    write_csv_atomic(coef.derivatives, out_dir / "derivatives.csv")
    summary = {
        "shot": shot.meta.shot_id,
        "method": "thesis 3.2 / 7.4: coefficients from the IMU, derivatives by band regression",
        **coef.summary,
        "bands": coef.derivatives.to_dict(orient="records"),
        "warnings": [*check_shot(shot), *coef.notes],
        **extra,
    }
    with atomic_path(out_dir / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return summary
