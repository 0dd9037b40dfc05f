"""The campaign's aggregates on hand-built run records, against values worked by hand,
and the page written from them."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import stats

from cevkf.campaign.plan import CampaignSettings
from cevkf.campaign.report import REPORT, write_products
from cevkf.campaign.store import open_campaign
from cevkf.campaign.summary import ALL_TRUTHS, campaign_summary, results_table
from cevkf.pipeline.quality.metrics import pooled_chi2, pooled_rms, score_flight


def _record(index: int, truth: str, rms_alpha: float, nees: list[float], cal: float) -> Any:
    row = {
        "estimator": "smoother", "status": "ok", "rms_mach": 0.01, "rms_alpha_deg": rms_alpha,
        "rms_beta_deg": 0.1, "cover1_mach": 0.5, "cover1_alpha": 0.6, "cover1_beta": 0.7,
        "cover3_mach": 1.0, "cover3_alpha": 0.9, "cover3_beta": 0.8,
        "nees_mean": float(np.mean(nees)), "nees_in99": 1.0, "cal_nees": cal, "cal_dof": 18,
        "nis_per_dof": float("nan"), "epochs": len(nees), "time_s": 1.0 + index,
    }  # fmt: skip
    return {
        "spec": {"index": index, "seed": 10 + index, "truth": truth, "draws": {"mach": 2.5}},
        "rows": [row],
        "epochs": {"smoother": {"nees": nees}},
        "timing": {"simulate_s": 0.5},
        "worker": {"pid": 1},
    }


def test_aggregates_match_hand_computation() -> None:
    recs = [
        _record(0, "table", 0.3, [1.0, 2.0, 3.0], 10.0),
        _record(1, "table", 0.4, [5.0, 4.0, 3.0, 9.0], 20.0),  # longer: cut to 3 epochs
        _record(2, "fads", 1.0, [30.0, 30.0, 30.0], 100.0),
    ]
    table = results_table(recs)
    assert list(table["run"]) == [0, 1, 2]
    assert table["tip_off_angle_deg"].isna().all()  # not drawn in these records
    summ = campaign_summary(table, recs).set_index(["truth", "estimator"])
    t = summ.loc[("table", "smoother")]
    assert t["runs"] == 2
    assert t["rms_alpha_deg"] == pytest.approx(math.sqrt((0.3**2 + 0.4**2) / 2))
    # Run average per epoch: (1+5)/2, (2+4)/2, (3+3)/2 -> 3, 3, 3.
    assert t["nees_mean"] == pytest.approx(3.0)
    lo, hi = stats.chi2.ppf([0.025, 0.975], 6) / 2
    assert t["nees_band_95"] == pytest.approx([lo, hi])
    assert t["nees_band"] == 1.0
    assert t["cal_nees"] == pytest.approx(15.0)
    assert t["cal_nees_band_95"] == pytest.approx(list(stats.chi2.ppf([0.025, 0.975], 36) / 2))
    f = summ.loc[("fads", "smoother")]
    assert f["nees_mean"] == pytest.approx(30.0) and f["nees_band"] == 0.0
    a = summ.loc[(ALL_TRUTHS, "smoother")]
    assert a["runs"] == 3
    assert a["nees_mean"] == pytest.approx(np.mean([12.0, 12.0, 12.0]))


def test_pooled_chi2_band_is_bar_shalom_s54() -> None:
    rng = np.random.default_rng(4)
    nees = rng.chisquare(3, size=(50, 2000))  # 50 consistent runs, 2000 epochs
    p = pooled_chi2(nees, 3)
    assert np.allclose(p.lo * 3, stats.chi2.ppf(0.025, 150) / 50)
    assert np.allclose(p.hi * 3, stats.chi2.ppf(0.975, 150) / 50)
    assert p.inside == pytest.approx(0.95, abs=0.015)
    assert p.mean_ratio == pytest.approx(1.0, abs=0.01)
    dof = np.where(rng.random((50, 2000)) < 0.5, 0, 4)  # NIS with varying dof, some none
    dof[:, 0] = 0  # an epoch without measurements is dropped
    nis = rng.chisquare(np.maximum(dof, 1)) * (dof > 0)
    q = pooled_chi2(nis, dof)
    assert q.ratio.shape[0] == 1999
    assert q.inside == pytest.approx(0.95, abs=0.015)


def test_pooled_rms_and_coverage_by_hand() -> None:
    assert pooled_rms([[3.0, 0.0], [4.0, 0.0]]) == pytest.approx([math.sqrt(12.5), 0.0])
    x = np.zeros((4, 3))
    truth = np.array([[0.5, 0, 0], [1.5, 0, 0], [2.5, 0, 0], [3.5, 0, 0]])
    cov = np.broadcast_to(np.eye(3), (4, 3, 3)).copy()
    sc = score_flight(x, cov, truth)
    assert list(sc.within_1sigma) == [0.25, 1.0, 1.0]
    assert list(sc.within_3sigma) == [0.75, 1.0, 1.0]
    assert sc.nees == pytest.approx([0.25, 2.25, 6.25, 12.25])


def test_campaign_page_is_self_contained(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    records = [
        _record(0, "table", 0.3, [1.0, 2.0, 3.0], 10.0),
        _record(1, "table", 0.4, [5.0, 4.0, 3.0, 9.0], 20.0),
        _record(2, "fads", 1.0, [30.0, 30.0, 30.0], 100.0),
    ]
    settings = CampaignSettings(truths=("table", "fads"), estimators=("smoother",))
    campaign = open_campaign(tmp_path / "c", settings, len(records))
    write_products(campaign, records, {})
    page = (tmp_path / "c" / REPORT).read_text(encoding="utf-8")
    assert "<title>cevkf Monte Carlo campaign</title>" in page
    assert '<section id="summary-by-pressure-truth-and-estimator">' in page
    # The summary table: floats to 4 significant digits, missing values empty.
    assert "<td>table</td><td>smoother</td><td>2</td><td>0</td><td>0.01</td><td>0.3536</td>" in page
    assert "<th>time_s_median</th>" in page
    assert page.count('src="data:image/png;base64,iVBOR') == 4  # PNG signature, base64
    assert "No warnings" not in page and 'class="warnings' not in page
    # Nothing outside the page: every link and source is an anchor or a data: URI.
    assert "http" not in page
    refs = re.findall(r'(?:src|href)="([^"]*)"', page)
    assert refs and all(r.startswith(("#", "data:")) for r in refs), refs
