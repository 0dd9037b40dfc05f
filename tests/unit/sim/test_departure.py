"""The perturbed pressure truth: its partials, its size, and a form the estimators do not carry."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cevkf.aerodb import bind, default_database
from cevkf.core.flow import cp_max_and_derivative
from cevkf.layouts import load_layout
from cevkf.sim.config import SimConfig
from cevkf.sim.departure import MACH_HI, MACH_LO, U_MIN, PerturbedPressureModel, draw_departure
from cevkf.sim.simulate import simulate_shot

pytestmark = pytest.mark.unit


def _model(seed: int, pct: float = 2.0) -> PerturbedPressureModel:
    lay = load_layout("9tap")
    dep = draw_departure(pct, np.random.default_rng(seed))
    return PerturbedPressureModel(bind(default_database(), lay), dep)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_partials_are_the_finite_differences(seed: int) -> None:
    model = _model(seed)
    rng = np.random.default_rng(100 + seed)
    m = rng.uniform(0.5, 2.8, 40)
    a = np.radians(rng.uniform(-25, 25, 40))
    b = np.radians(rng.uniform(-20, 20, 40))
    _cp, dm, da, db = model.cp(m, a, b)
    for arr, d, args in (
        (dm, 1e-6, lambda h: (m + h, a, b)),
        (da, 1e-7, lambda h: (m, a + h, b)),
        (db, 1e-7, lambda h: (m, a, b + h)),
    ):
        fd = (model.cp(*args(d))[0] - model.cp(*args(-d))[0]) / (2 * d)
        np.testing.assert_allclose(arr, fd, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize(("seed", "pct"), [(0, 1.0), (3, 2.0), (4, 3.0)])
def test_the_largest_departure_is_the_size_asked_for(seed: int, pct: float) -> None:
    dep = draw_departure(pct, np.random.default_rng(seed))
    # A grid finer than the one the size was set on, and random points.
    uu, mm = np.meshgrid(np.linspace(U_MIN, 1.0, 401), np.linspace(MACH_LO, MACH_HI, 201))
    peak = np.max(np.abs(dep.value(uu, mm)[0]))
    assert 0.98 * pct / 100 < peak < 1.02 * pct / 100
    # The departure from the table is that of Cp_max: independent of the base model.
    model = _model(seed, pct)
    base = model.base.cp(1.2, 0.1, -0.05)[0]
    cmax = cp_max_and_derivative(np.array(1.2), model.gamma)[0]
    assert np.max(np.abs(model.cp(1.2, 0.1, -0.05)[0] - base)) <= cmax * 1.02 * pct / 100


def test_the_draws_are_not_the_estimators_forms() -> None:
    # At every Mach the estimators' epsilon is a multiple of sin^2 eta = 1 - u^2 (and a
    # constant through the tap bias is absorbed too): the share of a draw's variance over
    # the taps' impact cosines that those two leave, averaged over draws, is large.
    u = np.linspace(U_MIN, 1.0, 200)
    basis = np.column_stack([np.ones_like(u), 1.0 - u * u])
    left = []
    for seed in range(30):
        dep = draw_departure(2.0, np.random.default_rng(seed))
        for mach in (0.6, 1.2, 2.4):
            d = dep.value(u, np.full_like(u, mach))[0]
            coef, *_ = np.linalg.lstsq(basis, d, rcond=None)
            r = d - basis @ coef
            left.append(np.sum(r * r) / np.sum((d - d.mean()) ** 2))
    assert np.mean(left) > 0.2


def test_a_perturbed_shot_records_its_form_and_reproduces_it() -> None:
    cfg = SimConfig()
    tel = dataclasses.replace(cfg.telemetry, duration_s=0.01, frame_rate_hz=2300.0)
    cfg = dataclasses.replace(
        cfg, telemetry=tel, pressure=dataclasses.replace(cfg.pressure, model_error_pct_cp_max=3.0)
    )
    lay = load_layout("9tap")
    a = simulate_shot(lay, cfg, 5, pressure_truth="perturbed").shot
    b = simulate_shot(lay, cfg, 5, pressure_truth="perturbed").shot
    c = simulate_shot(lay, cfg, 6, pressure_truth="perturbed").shot
    da, dc = a.meta.simulation["pressure_departure"], c.meta.simulation["pressure_departure"]
    assert da == b.meta.simulation["pressure_departure"] and da["pct_cp_max"] == 3.0
    assert da["coefficients"] != dc["coefficients"]
    # The same flight and noise draws as the table truth, so the readings differ from the
    # table's by the departure alone.
    t = simulate_shot(lay, cfg, 5, pressure_truth="table").shot
    assert t.meta.simulation["pressure_departure"] is None
    diff = a.channels["P3"].values - t.channels["P3"].values
    assert np.any(diff != 0.0)
