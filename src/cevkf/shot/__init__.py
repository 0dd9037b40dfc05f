"""Shots: typed in-memory form and the documented on-disk format (``docs/shot_format.md``)."""

from cevkf.shot.model import (
    CHANNEL_KINDS,
    Calibration,
    Channel,
    RadarTrack,
    Shot,
    ShotMetadata,
    TapTruth,
    Truth,
)

__all__ = [
    "CHANNEL_KINDS",
    "Calibration",
    "Channel",
    "RadarTrack",
    "Shot",
    "ShotMetadata",
    "TapTruth",
    "Truth",
]
