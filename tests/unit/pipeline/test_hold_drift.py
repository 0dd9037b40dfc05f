"""A held IMU input's drift across a gap: closed forms, independence of the cuts, coverage."""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.pipeline.inputs.hold_drift import TAU0_SPACINGS, add_hold_drift, typical_slew
from cevkf.pipeline.inputs.imu_inputs import build_imu_inputs


def _hold_variance(t_s: float, lo: float, hi: float, cuts: np.ndarray, slew: float,
                   tau0: float) -> float:  # fmt: skip
    """Integrated variance the kernel gives the hold ``[lo, hi)`` of a sample at ``t_s``
    cut at ``cuts`` (no noise of its own, no cap)."""
    edges = np.concatenate([[lo], np.sort(cuts), [hi]])
    m = edges.shape[0] - 1
    q = np.zeros((m, 1))
    add_hold_drift(edges[:-1].copy(), edges[1:].copy(), np.full((m, 1), t_s),
                   np.array([slew]), np.array([tau0]), np.array([np.inf]), q)  # fmt: skip
    return float(np.sum(q[:, 0] * np.diff(edges)))


@pytest.mark.parametrize("seed", range(20))
def test_the_hold_variance_is_the_closed_form_however_it_is_cut(seed: int) -> None:
    """The integral of ``8 s^2 (|tau| - tau0)^3`` over a hold reaching ``a`` before its
    sample and ``b`` after it is ``2 s^2 ((a - tau0)^4 + (b - tau0)^4)``, whatever cuts
    other channels put into it."""
    rng = np.random.default_rng(seed)
    t_s, slew, tau0 = rng.uniform(-1, 1), rng.uniform(0.1, 500.0), rng.uniform(0, 2e-4)
    a, b = rng.uniform(0, 0.03, 2)
    cuts = rng.uniform(t_s - a, t_s + b, int(rng.integers(0, 30)))
    got = _hold_variance(t_s, t_s - a, t_s + b, cuts, slew, tau0)
    want = 2 * slew**2 * (max(a - tau0, 0.0) ** 4 + max(b - tau0, 0.0) ** 4)
    assert got == pytest.approx(want, rel=1e-9, abs=1e-300)


def test_a_hold_within_its_spacing_is_unchanged_and_the_cap_holds() -> None:
    dt = 1 / 11500
    t = np.arange(50) * dt
    lo, hi = t[:-1] + 0.25 * dt, t[1:] - 0.25 * dt  # every segment within dt/2 of t_held
    held = np.where(np.abs(lo - t[:-1]) < np.abs(hi - t[1:]), t[:-1], t[1:])[:, None]
    q = np.full((49, 1), 3.0)
    add_hold_drift(lo, hi, held, np.array([1e4]), np.array([TAU0_SPACINGS * dt]),
                   np.array([10.0]), q)  # fmt: skip
    assert np.all(q == 3.0)
    # Far from its sample: at most the cap (a dead input's density), never beyond.
    q = np.array([[3.0], [12.0]])
    add_hold_drift(np.array([0.01, 0.02]), np.array([0.02, 0.03]), np.zeros((2, 1)),
                   np.array([1e4]), np.array([1e-4]), np.array([10.0]), q)  # fmt: skip
    assert q[0, 0] == 10.0 and q[1, 0] == 12.0


def test_the_typical_slew_of_a_sinusoid() -> None:
    """The median of |cos| over whole periods is cos(pi/4): the median slew of
    ``A sin(w t)`` is ``A w / sqrt 2`` (differences over 1 ms barely lower it at 9 Hz)."""
    dt = 1 / 11500
    t = np.arange(0, 1.0, dt)
    a, w = 3.0, 2 * np.pi * 9.0
    got = typical_slew(t, a * np.sin(w * t), dt)
    assert got == pytest.approx(a * w / np.sqrt(2), rel=0.01)


def test_the_bound_covers_the_drift_of_smooth_inputs() -> None:
    """Honest both ways, on random smooth inputs (a few tones, random amplitudes, phases
    and frequencies up to 30 Hz) held across random gaps of 1-60 ms: the integrated error
    of each half of the hold is within 3 of the kernel's sigmas in >= 95 % of the draws,
    and the sigma is not many times the error (median ratio below 10)."""
    rng = np.random.default_rng(7)
    dt = 1 / 2300
    t = np.arange(0, 0.5, dt)
    ratios = []
    for _ in range(400):
        amp, f, ph = rng.uniform(0.1, 3, 3), rng.uniform(1, 30, 3), rng.uniform(0, 6.3, 3)

        def v(x: np.ndarray, amp=amp, f=f, ph=ph) -> np.ndarray:
            return np.sum(amp[:, None] * np.sin(2 * np.pi * f[:, None] * x + ph[:, None]), 0)

        slew = typical_slew(t, v(t), dt)
        ts = rng.uniform(0.1, 0.4)
        half = rng.uniform(0.5e-3, 30e-3)
        tau = np.linspace(0.0, half, 2001)
        err = abs(np.trapezoid(v(np.array([ts]))[0] - v(ts + tau), tau))
        sig = np.sqrt(_hold_variance(ts, ts, ts + half, np.array([]), slew, TAU0_SPACINGS * dt))
        ratios.append(err / sig)
    ratios_a = np.array(ratios)
    assert np.mean(ratios_a <= 3.0) >= 0.95
    assert np.median(ratios_a) > 0.1


def test_the_builder_widens_holds_across_lost_frames(faulty_shot) -> None:  # type: ignore[no-untyped-def]
    """On a shot with lost frames the segments across a gap carry more than the sample's
    noise (sigma^2 dt), and the ones within the sampling exactly that."""
    build = build_imu_inputs(faulty_shot)
    assert build is not None
    inp = build.inputs
    gx = next(c for c in faulty_shot.channels_of("gyro") if c.axis == "x")
    dt = float(np.median(np.diff(gx.t_s)))
    q = inp.seg_q[1:-1, 0]
    base = float(np.median(q))  # a clean sample's sigma^2 dt
    assert base == pytest.approx(build.channels["gx"].sigma ** 2 * dt, rel=1e-12)
    mid = 0.5 * (inp.seg_t[1:-2] + inp.seg_t[2:-1])
    near = np.zeros(mid.shape, dtype=bool)
    for g in np.flatnonzero(np.diff(gx.t_s) > 3 * dt):
        near |= (mid > gx.t_s[g]) & (mid < gx.t_s[g + 1])
    assert near.any()
    assert np.max(q[near]) > 3 * base
    # Elsewhere a clean sample's density, a little more where a spike was dropped (a
    # hold of two spacings), or a saturated sample's (a quarter of the range).
    rest = q[~near]
    sat = (0.25 * max(abs(gx.range_lo), abs(gx.range_hi))) ** 2 * dt
    assert np.all((rest < 1.5 * base) | (rest >= sat)), np.unique(rest / base)
