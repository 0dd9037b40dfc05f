"""The sender's clock seen from the receiver: its speed and the shot-time -> wall mapping,
against the clock a simulated sender really ran (latency jitter, bursts, forged times)."""

from __future__ import annotations

import numpy as np
import pytest

from cevkf.telemetry.sender_clock import MIN_SPAN_S, SenderClock


def _feed(clock: SenderClock, speed: float, rng: np.random.Generator, *, forged: float = 0.0,
          seconds: float = 2.0, start: float = 100.0) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Packets every 0.3 ms of shot time, sent when taken at ``speed``, arriving after a
    latency of 0.2 ms plus exponential jitter (mean 0.5 ms); a share ``forged`` of them
    carry a time from nowhere."""
    t = np.arange(0.2, 0.2 + seconds * speed, 3e-4)
    sent = start + (t - 0.2) / speed
    arrival = sent + 2e-4 + rng.exponential(5e-4, t.size)
    order = np.argsort(arrival)
    for k in order:
        ts = float(t[k])
        if rng.random() < forged:
            ts = float(rng.choice([1e9, -5.0, 0.0, ts + 3.0]))
        clock.observe(ts, float(arrival[k]))
    return t, sent


@pytest.mark.parametrize("speed", [0.2, 1.0, 4.0])
@pytest.mark.parametrize("forged", [0.0, 0.03])
def test_the_speed_and_the_mapping_are_the_senders(speed: float, forged: float) -> None:
    rng = np.random.default_rng(int(10 * speed) + int(100 * forged))
    clock = SenderClock()
    t, sent = _feed(clock, speed, rng, forged=forged)
    measured = clock.speed()
    assert measured is not None and measured == pytest.approx(speed, rel=0.01)
    # A sample's wall time within a millisecond of when it was taken (plus the least
    # latency), over the last second of the window.
    recent = t > t[-1] - 1.0 * speed
    mapped = np.array([clock.to_wall(float(x)) for x in t[recent]])
    err = mapped - sent[recent]
    assert np.abs(err).max() < 1.5e-3, np.abs(err).max()


def test_before_enough_packets_the_speed_is_unknown_and_real_time_assumed() -> None:
    clock = SenderClock()
    assert clock.speed() is None and np.isnan(clock.to_wall(0.3))
    clock.observe(0.30, 10.0)
    clock.observe(0.31, 10.01)
    assert clock.speed() is None
    assert clock.to_wall(0.5) == pytest.approx(10.2, abs=1e-9)  # arrival - t_s, speed 1
    for k in range(1, int(MIN_SPAN_S / 0.02)):
        clock.observe(0.31 + 0.004 * k, 10.01 + 0.02 * k)  # a fifth of real time
    assert clock.speed() is None  # the span not reached yet
    for k in range(int(MIN_SPAN_S / 0.02), 40):
        clock.observe(0.31 + 0.004 * k, 10.01 + 0.02 * k)
    assert clock.speed() == pytest.approx(0.2, rel=1e-6)


def test_non_finite_times_are_ignored() -> None:
    clock = SenderClock()
    for k in range(50):
        clock.observe(0.2 + 0.01 * k, 5.0 + 0.01 * k)
        clock.observe(float("nan"), 5.0 + 0.01 * k)
        clock.observe(float("inf"), 5.0 + 0.01 * k)
    assert clock.speed() == pytest.approx(1.0, rel=1e-6)
