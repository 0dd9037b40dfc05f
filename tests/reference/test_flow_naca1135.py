"""Compressible-flow relations against printed values of NACA Report 1135 (gamma = 1.4).

Values are as printed in Tables I (isentropic flow) and II (normal shock),
to the digits given there.
"""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.core.flow import (
    isentropic_pressure_ratio,
    normal_shock_total_pressure_ratio,
    stagnation_pressure_ratio,
)

# Table I: p/p0 of isentropic flow.
ISENTROPIC = [
    (0.30, 0.93947),
    (0.50, 0.84302),
    (0.80, 0.65602),
    (1.00, 0.52828),
    (1.20, 0.41238),
    (1.50, 0.27240),
    (2.00, 0.12780),
    (2.50, 0.05853),
    (3.00, 0.02722),
    (3.50, 0.01311),
]
# Table II: normal shock, p02/p01 (total-pressure ratio) and p02/p1 (Rayleigh pitot).
NORMAL_SHOCK = [
    (1.50, 0.92979, 3.413),
    (2.00, 0.72087, 5.640),
    (2.50, 0.49901, 8.526),
    (3.00, 0.32834, 12.06),
    (3.50, 0.21295, 16.24),
]


def _same_to_sig(value: float, printed: float, sig: int = 4) -> bool:
    """Agreement to ``sig`` significant figures: within half a unit of the last one."""
    unit = 10.0 ** (np.floor(np.log10(abs(printed))) - (sig - 1))
    return bool(abs(value - printed) <= 0.5 * unit)


@pytest.mark.parametrize(("mach", "printed"), ISENTROPIC)
def test_isentropic_pressure_ratio(mach: float, printed: float) -> None:
    assert _same_to_sig(float(isentropic_pressure_ratio(mach)), printed)


@pytest.mark.parametrize(("mach", "p02_p01", "p02_p1"), NORMAL_SHOCK)
def test_normal_shock_ratios(mach: float, p02_p01: float, p02_p1: float) -> None:
    assert _same_to_sig(float(normal_shock_total_pressure_ratio(mach)), p02_p01)
    assert _same_to_sig(float(stagnation_pressure_ratio(mach)), p02_p1)


@pytest.mark.parametrize(("mach", "printed"), [m for m in ISENTROPIC if m[0] < 1.0])
def test_subsonic_stagnation_is_isentropic(mach: float, printed: float) -> None:
    assert _same_to_sig(float(1.0 / stagnation_pressure_ratio(mach)), printed)


def test_pitot_is_isentropic_total_times_shock_loss() -> None:
    # p02/p1 = (p01/p1) (p02/p01): an identity between the two printed tables.
    m = np.linspace(1.0, 3.5, 26)
    lhs = stagnation_pressure_ratio(m)
    rhs = normal_shock_total_pressure_ratio(m) / isentropic_pressure_ratio(m)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-13)
