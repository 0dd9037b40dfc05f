"""The report's NIS row flags what cevkf check would fail, no more."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from cevkf.report.build import consistency_table
from cevkf.report.results import ReportInputs, ResultSet

pytestmark = pytest.mark.unit


def _inputs(ratio: float, allowed: tuple[float, float] | None) -> ReportInputs:
    summary: dict[str, object] = {
        "method": "ekf",
        "nis": {"nis_per_dof": ratio, "nis_per_dof_95_interval": [0.97, 1.03],
                "fraction_of_epochs_in_95_bounds": 0.95},
    }  # fmt: skip
    if allowed is not None:
        summary["nis_allowed"] = {"nis_per_dof_interval": list(allowed), "static_error_share": 0.1}
    sm = ResultSet("smoother", Path(), summary, pd.DataFrame(), pd.DataFrame())
    return ReportInputs(Path(), smoother=sm)


@pytest.mark.parametrize(
    ("ratio", "allowed", "flagged"),
    [
        (1.05, None, True),  # outside the plain chi-square interval
        (1.05, (0.95, 1.13), False),  # inside what check accepts (static error's share)
        (1.20, (0.95, 1.13), True),
        (0.90, (0.95, 1.13), True),
    ],
)
def test_nis_flag_follows_the_allowed_interval(
    ratio: float, allowed: tuple[float, float] | None, flagged: bool
) -> None:
    table = consistency_table(_inputs(ratio, allowed))
    assert ((0, 1) in table.flagged) is flagged
    if allowed is not None:
        assert f"{allowed[1]:.4f}" in table.rows[0][2]
