"""PCM telemetry timing and link impairments.

One minor frame per ``1/frame_rate`` holds one word of every commutated
channel and ``supercom_factor`` words of the super-commutated one; word ``k``
of a frame is sampled ``k / (frame_rate * n_words)`` after the frame starts,
so every channel has its own timestamps. Dropouts remove whole frames (bursts,
Poisson in time); bit errors flip one random bit of a sample's ADC code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cevkf.core.types import FloatArray
from cevkf.sim.config import TelemetryConfig


@dataclass(frozen=True)
class FrameLayout:
    """Word positions of the channels in a minor frame."""

    channels: tuple[str, ...]
    supercom: str | None
    slots: dict[str, tuple[int, ...]]
    n_words: int
    frame_rate_hz: float

    @property
    def word_period_s(self) -> float:
        """Time between two words."""
        return 1.0 / (self.frame_rate_hz * self.n_words)


def frame_layout(channels: list[str], cfg: TelemetryConfig) -> FrameLayout:
    """Assign word slots: the super-commutated channel spread evenly, others in order."""
    sup = cfg.supercom_channel if cfg.supercom_channel in channels else None
    factor = cfg.supercom_factor if sup else 0
    others = [c for c in channels if c != sup]
    n_words = len(others) + factor
    slots: dict[str, tuple[int, ...]] = {}
    taken: set[int] = set()
    if sup is not None:
        pos = tuple(round(i * n_words / factor) for i in range(factor))
        slots[sup] = pos
        taken.update(pos)
    free = [w for w in range(n_words) if w not in taken]
    for name, w in zip(others, free, strict=True):
        slots[name] = (w,)
    return FrameLayout(tuple(channels), sup, slots, n_words, cfg.frame_rate_hz)


def frame_times(cfg: TelemetryConfig) -> FloatArray:
    """Start times (s since muzzle exit) of the recorded minor frames."""
    n = round(cfg.duration_s * cfg.frame_rate_hz)
    return cfg.record_start_s + np.arange(n) / cfg.frame_rate_hz


def channel_times(layout: FrameLayout, t_frames: FloatArray, name: str) -> FloatArray:
    """Sample instants of a channel: ``(n_frames * words_per_frame,)``, time-ordered."""
    offs = np.asarray(layout.slots[name], dtype=float) * layout.word_period_s
    times: FloatArray = (t_frames[:, None] + offs[None, :]).reshape(-1)
    return times


def dropped_frames(n_frames: int, cfg: TelemetryConfig, rng: np.random.Generator) -> np.ndarray:
    """Boolean mask of frames lost to link dropouts (bursts, Poisson in time)."""
    lost = np.zeros(n_frames, dtype=bool)
    if cfg.dropout_rate_per_s <= 0.0 or n_frames == 0:
        return lost
    duration = n_frames / cfg.frame_rate_hz
    n_events = rng.poisson(cfg.dropout_rate_per_s * duration)
    starts = rng.integers(0, n_frames, n_events)
    p = 1.0 / max(cfg.dropout_mean_frames, 1.0)
    lengths = rng.geometric(p, n_events)
    for s, length in zip(starts, lengths, strict=True):
        lost[s : s + length] = True
    return lost


def flip_bits(
    codes: np.ndarray, bits: int, probability: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Flip one random bit of each code with ``probability``; returns codes and hit mask."""
    hit: np.ndarray = np.asarray(rng.random(codes.shape[0]) < probability, dtype=bool)
    out = codes.copy()
    if hit.any():
        which = rng.integers(0, bits, int(hit.sum()))
        out[hit] ^= np.left_shift(1, which)
    return out, hit
