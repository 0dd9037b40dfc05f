"""Ambient conditions against the printed U.S. Standard Atmosphere 1976 (geometric altitude)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cevkf.atmosphere import StandardAtmosphere, read_sounding
from cevkf.errors import InputError

# z (m), p (Pa), T (K), rho (kg/m^3), a (m/s): U.S. Standard Atmosphere 1976 tables.
TABLE = [
    (0.0, 101325.0, 288.150, 1.2250, 340.29),
    (1000.0, 89876.0, 281.651, 1.1117, 336.43),
    (5000.0, 54048.0, 255.676, 0.73643, 320.55),
    (10000.0, 26500.0, 223.252, 0.41351, 299.53),
]


@pytest.mark.parametrize(("z", "p", "t", "rho", "a"), TABLE)
def test_standard_atmosphere(z: float, p: float, t: float, rho: float, a: float) -> None:
    amb = StandardAtmosphere().at(z)
    assert float(amb.p_pa) == pytest.approx(p, rel=5e-5)
    assert float(amb.t_k) == pytest.approx(t, abs=5e-4)
    assert float(amb.rho_kg_m3) == pytest.approx(rho, rel=1e-4)
    assert float(amb.a_m_s) == pytest.approx(a, abs=0.01)
    assert float(amb.gamma) == 1.4


def test_standard_atmosphere_range() -> None:
    with pytest.raises(ValueError, match="defined from"):
        StandardAtmosphere().at(90000.0)


def test_sounding_interpolation(tmp_path: Path) -> None:
    path = tmp_path / "sounding.csv"
    path.write_text("altitude_m,p_pa,t_k\n0,100000,290\n1000,88000,284\n2000,77000,278\n")
    snd = read_sounding(path)
    amb = snd.at(np.array([0.0, 500.0, 1000.0]))
    np.testing.assert_allclose(amb.p_pa, [1e5, np.sqrt(1e5 * 88000.0), 88000.0], rtol=1e-12)
    np.testing.assert_allclose(amb.t_k, [290.0, 287.0, 284.0])
    np.testing.assert_allclose(amb.rho_kg_m3, amb.p_pa / (287.05287 * amb.t_k))
    with pytest.raises(ValueError, match="outside the sounding"):
        snd.at(2500.0)


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("altitude_m,p_pa,t_k\n0,1e5,290\n0,9e4,285\n", "row 2, column 'altitude_m'"),
        ("altitude_m,p_pa,t_k\n0,1e5,290\n100,-5,285\n", "row 2, column 'p_pa'"),
        ("altitude_m,p_pa\n0,1e5\n100,9e4\n", "column 't_k': missing"),
        ("altitude_m,p_pa,t_k\n0,1e5,abc\n100,9e4,280\n", "row 1, column 't_k'"),
    ],
)
def test_sounding_errors(tmp_path: Path, text: str, expect: str) -> None:
    path = tmp_path / "s.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=expect):
        read_sounding(path)
