"""Held at the models' average, a run whose full model has all the weight is the run unheld.

The sample shot's epsilon is far out (correction chi2 ~49 for 4 dof: the table's
model has a weight of e^-20), so the average is the estimate with its posterior
covariance, and conditioning on it must change nothing -- the consider passes of
the static error included, whose own estimates move the values they are held at.
Without the shape terms: the nose level among them is held at zero by design
(its consider is checked against a dense solve in test_model_error_decide).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import cevkf.pipeline.models.model_error as model_error
import cevkf.pipeline.offline.batch_job as batch_job
from cevkf.pipeline.models.model_error import ModelErrorOptions
from cevkf.pipeline.offline.batch_job import run_batch
from cevkf.resources import data_path
from cevkf.shot.io import read_shot


def test_batch_held_at_a_dominant_full_model_is_the_unheld_run(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    shot = read_shot(data_path("sample_shot"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        opt = ModelErrorOptions(shapes=0)
        held = run_batch(shot, model_error=opt).solution
        seen = []

        def unheld(*args, **kwargs):  # type: ignore[no-untyped-def]
            d = model_error.decide(*args, **kwargs)
            seen.append(d.calibration.inclusion)
            return model_error._Decision(d.held[:0], d.value[:0], np.zeros((0, 0)),
                                         d.calibration)  # fmt: skip

        monkeypatch.setattr(batch_job, "decide", unheld)
        free = run_batch(shot, model_error=opt).solution
    assert seen and seen[0][0] > 0.999999  # the full model has the weight
    ok = np.isfinite(free.x).all(axis=1)
    # Within what the table's weight of 1 - w moves (w > 1 - 1e-6): 1e-5 sigma.
    sig = np.sqrt(np.einsum("kii->ki", free.x_cov[ok]))
    assert np.max(np.abs(held.x[ok] - free.x[ok]) / sig) < 1e-5
    for a, b in ((held.x_cov[ok], free.x_cov[ok]), (held.g_cov[None], free.g_cov[None])):
        d = np.sqrt(np.einsum("kii->ki", b))
        scaled = np.abs(a - b) / (d[:, :, None] * d[:, None, :])  # in units of sigma_i sigma_j
        assert scaled.max() < 1e-4, scaled.max()
