"""Shared test helpers (no assertions about values the code produced earlier)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from cevkf.aerodb import AeroDatabase, bind, builtin_database
from cevkf.layouts import TapLayout, load_layout
from cevkf.pressure import SeriesPressureModel


def layout_at(cone_deg: list[float], clock_deg: list[float]) -> TapLayout:
    n = len(cone_deg)
    return TapLayout(
        tuple(f"T{i}" for i in range(n)),
        np.radians(cone_deg),
        np.radians(clock_deg),
        np.full(n, 1.4e6),
        np.full(n, 1.4e3),
        name="test",
    )


def default_series(
    layout: str | TapLayout = "9tap", db: AeroDatabase | None = None
) -> SeriesPressureModel:
    lay = load_layout(layout) if isinstance(layout, str) else layout
    return bind(builtin_database("series") if db is None else db, lay)


def cevkf_command(*args: object) -> list[str]:
    """``python -m cevkf ARGS`` with this interpreter (arguments as strings)."""
    return [sys.executable, "-m", "cevkf", *map(str, args)]


def group_alive(pgid: int) -> bool:
    """Whether any process of the process group ``pgid`` is left."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def reap_group(pgid: int, wait_s: float) -> bool:
    """Wait for the process group to empty; kill what is left. True if it emptied alone."""
    t_end = time.monotonic() + wait_s
    while time.monotonic() < t_end:
        if not group_alive(pgid):
            return True
        time.sleep(0.2)
    if group_alive(pgid):
        os.killpg(pgid, signal.SIGKILL)
        while group_alive(pgid):
            time.sleep(0.1)
    return False


def run_cevkf(
    *args: object,
    env: Mapping[str, str] | None = None,
    timeout: float | None = None,
    cwd: str | Path | None = None,
    input: str | None = None,
    check: bool = False,
    new_session: bool = False,
) -> subprocess.CompletedProcess[str]:
    """Run ``python -m cevkf ARGS`` to its end; standard output and error captured as text.

    Parameters
    ----------
    env : mapping, optional
        Variables set on top of ``os.environ`` (at the call); None: ``os.environ`` as is.
    timeout : float, optional
        Seconds before the command is killed and ``subprocess.TimeoutExpired`` raised.
    cwd, input, check
        As for :func:`subprocess.run`.
    new_session : bool
        Start the command in a session (process group) of its own and, once it has
        ended (or timed out), wait up to 10 s for the group to empty, then kill what is
        left (a campaign's worker processes, should any outlive the client).
    """
    cmd = cevkf_command(*args)
    full_env = None if env is None else {**os.environ, **env}
    if not new_session:
        return subprocess.run(
            cmd,
            capture_output=True,
            text=True,
            check=check,
            env=full_env,
            timeout=timeout,
            cwd=cwd,
            input=input,
        )
    p = subprocess.Popen(
        cmd,
        env=full_env,
        cwd=cwd,
        stdin=None if input is None else subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        out, err = p.communicate(input, timeout=timeout)
    finally:
        reap_group(p.pid, 10.0)
    if check and p.returncode:
        raise subprocess.CalledProcessError(p.returncode, cmd, out, err)
    return subprocess.CompletedProcess(cmd, p.returncode, out, err)
