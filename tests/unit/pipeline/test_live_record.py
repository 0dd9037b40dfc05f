"""What ``cevkf live`` records is a shot the reader accepts, whatever samples came."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cevkf.pipeline.live.live_job import recordable
from cevkf.resources import data_path
from cevkf.shot.io import read_shot
from cevkf.telemetry.receiver import document_time_columns

pytestmark = pytest.mark.unit


def test_non_finite_samples_and_backward_times_make_a_shot_that_reads_back(
    tmp_path: Path,
) -> None:
    src = data_path("sample_shot")
    shot_dir = tmp_path / "shot"
    shutil.copytree(src, shot_dir)
    tel = pd.read_csv(shot_dir / "telemetry.csv")
    cols = tuple(tel.columns)
    v = tel.to_numpy(dtype=float)
    v[10, cols.index("P0_pa")] = np.nan
    v[11, cols.index("P3_pa")] = np.inf
    v[12, cols.index("gx_deg_s")] = -np.inf
    v[40, cols.index("t_P2_s")] = v[5, cols.index("t_P2_s")]  # a time running backwards
    v[41, cols.index("t_P0_s")] = np.nan
    doc = json.loads((shot_dir / "shot.json").read_text())
    kinds = {c["value_column"]: c["kind"] for c in doc["channels"]}
    clean, left_out, marked = recordable(v, cols, kinds, document_time_columns(doc))
    assert left_out == 2 and marked == 3 and clean.shape[0] == v.shape[0] - 2
    pd.DataFrame(clean, columns=list(cols)).to_csv(shot_dir / "telemetry.csv", index=False,
                                                    float_format="%.17g")  # fmt: skip
    shot = read_shot(shot_dir)  # reads back
    # The marked samples are bad data to the reader: never used.
    for name in ("P0", "P3", "gx"):
        assert int(shot.channels[name].out_of_range().sum()) == 1, name
