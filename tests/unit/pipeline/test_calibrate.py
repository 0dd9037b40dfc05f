"""Calibration from simulated vessel records against the simulator's transducers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cevkf.errors import InputError
from cevkf.layouts import load_layout
from cevkf.pipeline.models.priors import apply_transducer_prior, read_prior_file
from cevkf.pipeline.recorded.calibrate import fit_records, prior_document, read_record
from cevkf.sim.calibration import simulate_calibration
from cevkf.sim.config import SimConfig
from cevkf.sim.sensors import StaticErrorCurve
from cevkf.tables import write_csv_atomic


@pytest.fixture(scope="module")
def record(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    rec = simulate_calibration(load_layout("9tap"), SimConfig(), 5)
    path = tmp_path_factory.mktemp("cal") / "record.csv"
    write_csv_atomic(rec.table, path)
    return rec, path


def test_same_transducers_as_the_shot_of_the_seed(short_sim) -> None:  # type: ignore[no-untyped-def]
    shot = short_sim.shot
    rec = simulate_calibration(shot.meta.layout, SimConfig(), 7)  # short_sim is seed 7
    assert shot.truth_taps is not None
    for j, tap in enumerate(shot.truth_taps.tap_ids):
        assert rec.scale[tap] == shot.truth_taps.scale[j]
        assert rec.bias_pa[tap] == shot.truth_taps.bias_pa[j]
    curves = shot.meta.simulation["pressure_static_error"]["coefficients_pa"]
    for name, coeffs in curves.items():
        assert np.allclose(coeffs, rec.static_error_coefficients_pa[name])


def test_fit_recovers_the_line_through_the_true_curve(record) -> None:  # type: ignore[no-untyped-def]
    rec, path = record
    fits = fit_records([read_record(path)])
    z = []
    for name, f in fits.items():
        curve = StaticErrorCurve(
            rec.full_scale_pa[name], np.asarray(rec.static_error_coefficients_pa[name])
        )
        pm = f.plateau_p_pa
        truth = rec.scale[name] * pm + rec.bias_pa[name] + curve(pm)
        s_t, b_t = np.polyfit(pm, truth, 1)
        z += [(f.scale - s_t) / f.scale_sigma, (f.bias_pa - b_t) / f.bias_sigma_pa]
        # the converter's step and what the shot declares per sample
        assert f.lsb_pa == pytest.approx(rec.lsb_pa[name])
        assert f.noise_sigma_pa == pytest.approx(
            np.hypot(rec.white_sigma_pa[name], rec.lsb_pa[name] / np.sqrt(12)), rel=0.15
        )
    z = np.abs(np.asarray(z))
    assert np.mean(z < 2.0) > 0.8 and z.max() < 4.0


def test_prior_document_is_a_prior_file_the_estimators_apply(
    record, tmp_path: Path, short_sim
) -> None:  # type: ignore[no-untyped-def]
    _, path = record
    records = [read_record(path)]
    doc = prior_document(fit_records(records), records, bias_allowance_pa=1000.0)
    assert "blind" not in doc["taps"] and set(doc["taps"]) == set(load_layout("9tap").tap_ids)
    f = doc["taps"]["P3"]
    assert f["bias_sigma_pa"] >= 1000.0
    p = tmp_path / "prior.json"
    import json

    p.write_text(json.dumps(doc))
    got = read_prior_file(p)
    shot = apply_transducer_prior(short_sim.shot, got, p)
    j = shot.meta.layout.index("P3")
    assert shot.meta.layout.noise_sigma_pa[j] == pytest.approx(f["noise_sigma_pa"])
    assert shot.meta.calibration.static_error_pa is not None
    assert shot.meta.calibration.static_error_pa[j] == pytest.approx(f["static_error_pa"])
    doc["taps"]["P3"]["noise_sigma_pa"] = -1.0
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="noise_sigma_pa"):
        read_prior_file(p)


def test_bad_records_name_file_and_column(tmp_path: Path) -> None:
    p = tmp_path / "r.csv"
    p.write_text("t_s,P0_pa\n0,1\n1,2\n")
    with pytest.raises(InputError, match="p_ref_pa"):
        read_record(p)
    rows = "\n".join(f"{k * 0.01},{1e5},{1e5 if k != 7 else 'x'}" for k in range(50))
    p.write_text("t_s,p_ref_pa,P0_pa\n" + rows + "\n")
    with pytest.raises(InputError, match="row 9"):
        read_record(p)
