"""The running NIS tally: additive over blocks, and the chi-square statistics it reports."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from cevkf.pipeline.quality.consistency import NOISE_TOLERANCE, NisTally, allowed_interval


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_tally_over_blocks_is_the_tally_of_the_whole(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m = rng.integers(0, 10, 500)
    nis = np.where(m > 0, rng.chisquare(np.maximum(m, 1)), 0.0)
    whole = NisTally()
    whole.add(nis, m)
    blocks = NisTally()
    for part in np.array_split(np.arange(500), 7):
        blocks.add(nis[part], m[part])
    a, b = whole.statistics(), blocks.statistics()
    assert a["epochs"] == b["epochs"] == int(np.sum(m > 0))
    assert b["nis_per_dof"] == pytest.approx(a["nis_per_dof"], rel=1e-12)
    assert b["fraction_of_epochs_in_95_bounds"] == a["fraction_of_epochs_in_95_bounds"]
    # Against scipy's quantiles, computed here.
    use = m > 0
    dof = int(m[use].sum())
    assert a["nis_per_dof"] == pytest.approx(nis[use].sum() / dof, rel=1e-12)
    inside = (nis[use] >= chi2.ppf(0.025, m[use])) & (nis[use] <= chi2.ppf(0.975, m[use]))
    assert a["fraction_of_epochs_in_95_bounds"] == pytest.approx(inside.mean())
    lo, hi = a["nis_per_dof_95_interval"]
    assert lo == pytest.approx(chi2.ppf(0.025, dof) / dof, rel=1e-6)
    assert hi == pytest.approx(chi2.ppf(0.975, dof) / dof, rel=1e-6)
    # Chi-square data: NIS / dof inside its interval widened for the noise figure.
    wlo, whi = allowed_interval(a, 0.1)
    assert wlo == pytest.approx(lo * (1 - NOISE_TOLERANCE))
    assert whi == pytest.approx(hi * (1 + NOISE_TOLERANCE) * 1.1)


def test_an_empty_tally_reports_no_epochs() -> None:
    t = NisTally()
    t.add(np.zeros(3), np.zeros(3, dtype=int))
    assert t.statistics()["epochs"] == 0


def test_a_gate_that_rejects_much_more_than_outliers_is_told() -> None:
    """The NIS gate's share of the usable samples against GATED_SHARE_WARN (counted by
    hand here), and the longest gap between frames named when it is several periods."""
    from cevkf.estimators.ekf import STATUS_GATED, STATUS_UNUSABLE, STATUS_USED
    from cevkf.pipeline.quality.consistency import GATED_SHARE_WARN, gate_notes

    t = np.arange(200) / 2300.0
    t_gap = np.concatenate([t[:100], t[100:] + 0.022])
    status = np.full(1800, STATUS_USED)
    status[:40] = STATUS_UNUSABLE  # not usable: not counted either way
    n_bad = int(GATED_SHARE_WARN * 1760)  # exactly at the bound: not told
    status[40 : 40 + n_bad] = STATUS_GATED
    assert gate_notes(status, t_gap) == []
    status[40 : 40 + 528] = STATUS_GATED  # 30 % of the 1 760 usable
    (note,) = gate_notes(status, t_gap)
    assert "528 of the 1760 usable" in note and "(30 %)" in note
    assert "longest gap between frames is 22.4 ms (52 frame periods)" in note
    (note,) = gate_notes(status, t)
    assert "longest gap" not in note
