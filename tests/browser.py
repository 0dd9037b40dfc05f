"""Headless Chromium for the report tests: a screenshot and the page's console messages.

Drives Debian's ``chromium`` directly (no download, no network): a fresh
profile directory, every background service off, console messages logged to
standard error (``INFO:CONSOLE...] "message", source: ...``), and a screenshot
of the first ``width`` x ``height`` pixels of the page.
"""

from __future__ import annotations

import os
import re
import shutil
import struct
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome")
_CONSOLE = re.compile(r":CONSOLE[^\]]*\]\s*(.*)")


def chromium_path() -> str | None:
    """The browser executable (``CEVKF_CHROMIUM`` overrides), or None if there is none."""
    env = os.environ.get("CEVKF_CHROMIUM")
    if env:
        return env
    for c in CANDIDATES:
        if Path(c).is_file():
            return c
    return shutil.which("chromium")


@dataclass(frozen=True)
class Rendering:
    """What the browser did: exit code, console messages, the screenshot's size (px)."""

    returncode: int
    console: list[str]
    size: tuple[int, int] | None
    stderr: str


def png_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from a PNG's header, None if it is not a PNG."""
    head = path.read_bytes()[:24] if path.is_file() else b""
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    w, h = struct.unpack(">II", head[16:24])
    return int(w), int(h)


def render(page: Path, screenshot: Path, *, width: int = 1280, height: int = 900) -> Rendering:
    """Open ``page`` in headless Chromium, write a ``width`` x ``height`` screenshot."""
    exe = chromium_path()
    if exe is None:
        raise FileNotFoundError("chromium")
    with tempfile.TemporaryDirectory(prefix="cevkf-chromium-") as profile:
        cmd = [
            exe,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            f"--user-data-dir={profile}",
            "--enable-logging=stderr",
            "--v=0",
            f"--screenshot={screenshot}",
            f"--window-size={width},{height}",
            page.resolve().as_uri(),
        ]
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    console = [m.group(1) for m in map(_CONSOLE.search, out.stderr.splitlines()) if m]
    return Rendering(out.returncode, console, png_size(screenshot), out.stderr)
