"""The smoothing job leaves out a stagnation shift that ran far outside its a priori."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from cevkf.estimators.statespace import KIND_IMU, StateLayout
from cevkf.pipeline.offline.smooth_job import RUNAWAY_SHIFT_SIGMAS, runaway_shift

pytestmark = pytest.mark.unit


def _case(kappa: float, with_shift: bool = True) -> tuple[SimpleNamespace, SimpleNamespace]:
    st = StateLayout(KIND_IMU, 9, n_eps=3, kappa=with_shift)
    x = np.zeros((4, st.n))
    if with_shift:
        x[0, st.lead + st.n_eps] = kappa  # the shift's column, after the epsilon knots
        x[0, st.lead : st.lead + st.n_eps] = 99.0  # epsilon values must not be mistaken for it
    return SimpleNamespace(state=st, kappa_sigma=0.05), SimpleNamespace(x=x)


@pytest.mark.parametrize("kappa", [0.0, 0.1, -0.2, 0.05 * RUNAWAY_SHIFT_SIGMAS])
def test_a_shift_within_its_a_priori_is_kept(kappa: float) -> None:
    model, sm = _case(kappa)
    assert runaway_shift(model, sm) is None  # type: ignore[arg-type]


@pytest.mark.parametrize("kappa", [0.26, -0.3, 3.1, np.nan])
def test_a_shift_far_outside_is_reported(kappa: float) -> None:
    model, sm = _case(kappa)
    got = runaway_shift(model, sm)  # type: ignore[arg-type]
    assert got is not None
    assert got == pytest.approx(kappa, nan_ok=True)


def test_no_shift_state_no_report() -> None:
    model, sm = _case(0.0, with_shift=False)
    assert runaway_shift(model, sm) is None  # type: ignore[arg-type]
