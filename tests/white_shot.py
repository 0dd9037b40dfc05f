"""The bundled sample shot's flight with white pressure noise, for the live filter's tests.

The causal (live) filter carries neither the transducers' static-error consider
covariance nor their local-line prior (docs/replay.md, Limits), so tests of its
consistency run on the sample shot's settings without the static error curve:
the taps then carry the white noise their layout declares. Simulated once per
test session into a temporary directory.
"""

from __future__ import annotations

import atexit
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

_CACHE: list[Path] = []


def white_sample_shot() -> str:
    """Path of ``cevkf simulate --layout 9tap --seed 2026 --rate 2300`` without static error."""
    if not _CACHE:
        base = Path(tempfile.mkdtemp(prefix="cevkf-white-"))
        atexit.register(shutil.rmtree, base, True)
        cfg = base / "white.toml"
        cfg.write_text("[pressure]\nstatic_error = false\n")
        shot = base / "shot"
        res = subprocess.run(
            [sys.executable, "-m", "cevkf", "simulate", "-o", str(shot), "--layout", "9tap",
             "--seed", "2026", "--rate", "2300", "--config", str(cfg), "-q"],
            capture_output=True, text=True, check=False,
        )  # fmt: skip
        if res.returncode != 0:
            raise RuntimeError(res.stderr)
        _CACHE.append(shot)
    return str(_CACHE[0])
