"""Shots for the tools: ``cevkf simulate`` into a work directory.

Imported as ``from _shots import simulate``: a tool run as ``python tools/X.py``
has ``tools/`` first on ``sys.path``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def simulate(directory: Path, duration: float | None = None, *options: str) -> Path:
    """Run ``cevkf simulate -o DIRECTORY/shot -q`` and return the shot directory.

    Without ``options`` it is the command's default shot (full-rate 9 taps with IMU,
    FADS truth, seed 0); ``duration`` (s) sets ``--duration``, ``options`` are further
    arguments of ``cevkf simulate`` (``--seed``, ``--start``, ``--pressure-truth``...).
    """
    out = directory / "shot"
    extra = [] if duration is None else ["--duration", str(duration)]
    res = subprocess.run(
        [sys.executable, "-m", "cevkf", "simulate", "-o", str(out), "-q", *extra, *options],
        capture_output=True,
        text=True,
    )
    if res.returncode != 0:
        raise SystemExit(f"cevkf simulate failed: {res.stderr}")
    return out
