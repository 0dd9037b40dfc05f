"""Issue 7, item 11: fast start, lean commands, documented options, progress on a terminal."""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cevkf.cli import build_parser
from cevkf.resources import data_path
from tests.helpers import run_cevkf

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("numpy", "pandas", "scipy", "numba", "matplotlib", "pyarrow", "rich", "ambiance")


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _modules_after(argv: list[str]) -> set[str]:
    code = (
        "import sys, contextlib, io\n"
        "from cevkf.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try:\n"
        f"        main({argv!r})\n"
        "    except SystemExit:\n"
        "        pass\n"
        f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(filter(None, out.stdout.strip().split(",")))


@pytest.mark.parametrize("argv", [["--version"], ["--help"], ["batch", "--help"]])
def test_version_and_help_import_no_heavy_library(argv: list[str]) -> None:
    assert _modules_after(argv) == set()


def test_version_starts_well_under_half_a_second() -> None:
    exe = Path(sys.executable).parent / "cevkf"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "cevkf"]
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        subprocess.run([*cmd, "--version"], capture_output=True, check=True)
        times.append(time.perf_counter() - t0)
    assert min(times) < 0.5, times


def test_read_only_commands_load_only_what_they_use() -> None:
    shot = str(data_path("sample_shot"))
    # A summary needs numpy and pandas (which brings pyarrow); never the solver's
    # compiled kernels (numba), scipy or matplotlib.
    loaded = _modules_after(["show", shot, "--no-figure"])
    assert {"numba", "scipy", "matplotlib", "rich"}.isdisjoint(loaded), loaded
    loaded = _modules_after(["pressure", "--mach", "2", "--model", "newtonian"])
    assert {"numba", "matplotlib", "rich"}.isdisjoint(loaded), loaded


def test_every_option_documents_its_default() -> None:
    from cevkf.cli._args import HelpFormatter

    for name, sub in _subcommands().items():
        assert sub.formatter_class is HelpFormatter, name
        fmt = HelpFormatter(f"cevkf {name}")
        for action in sub._actions:
            if not action.option_strings or isinstance(action, argparse._HelpAction):
                continue
            assert action.help, f"cevkf {name} {action.option_strings}: no help"
            text = fmt._get_help_string(action)
            assert "default" in text.lower() or action.required, (
                f"cevkf {name} {'/'.join(action.option_strings)}: help does not say its default"
            )
        rendered = sub.format_help()  # and every %(default)s expands
        assert "%(" not in rendered and "usage:" in rendered


def test_readme_synopsis_lists_every_option() -> None:
    readme = (ROOT / "README.md").read_text()
    synopsis = readme.split("## Command line", 1)[1].split("```", 2)[1]
    for name, sub in _subcommands().items():
        lines = [ln for ln in synopsis.splitlines() if ln.strip()]
        block = []
        for ln in lines:  # the lines of this command: its first line and continuations
            if ln.startswith(f"cevkf {name} ") or (block and ln.startswith(" ")):
                block.append(ln)
            elif block and ln.startswith("cevkf "):
                break
        text = " ".join(block)
        assert text, f"README synopsis has no line for cevkf {name}"
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction) or not action.option_strings:
                continue
            assert any(
                re.search(rf"(?<![\w-]){re.escape(o)}(?![\w-])", text)
                for o in action.option_strings
            ), f"README synopsis of cevkf {name} lacks {'/'.join(action.option_strings)}"


def _on_a_terminal(args: list[str], cwd: Path) -> tuple[int, str]:
    """Run ``cevkf`` with a pseudo-terminal as stdout and stderr; return code and output."""
    import pty

    pid, fd = pty.fork()
    if pid == 0:  # child
        os.chdir(cwd)
        os.environ["TERM"] = "xterm"
        os.environ.pop("CEVKF_NO_PROGRESS", None)
        os.execv(sys.executable, [sys.executable, "-m", "cevkf", *args])
    chunks = []
    while True:
        try:
            data = os.read(fd, 65536)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status), b"".join(chunks).decode(errors="replace")


@pytest.mark.slow
def test_progress_is_shown_on_a_terminal_and_only_there(tmp_path: Path) -> None:
    args = ["simulate", "--layout", "5tap", "--duration", "0.05"]
    code, shown = _on_a_terminal([*args, "-o", "a"], tmp_path)
    assert code == 0, shown
    # The bar's descriptions: "simulating", then its stages; a short record may finish
    # before the bar redraws with a stage, so any of them shows the bar.
    stages = ("simulating", "integrating", "sampled")
    assert any(s in shown for s in stages), shown
    code, quiet = _on_a_terminal([*args, "-o", "b", "-q"], tmp_path)
    assert code == 0 and not any(s in quiet for s in stages)
    piped = run_cevkf(*args, "-o", "c", cwd=tmp_path, check=True)
    assert not any(s in piped.stderr for s in stages)
    assert "\x1b[" not in piped.stderr + piped.stdout
    code, batch = _on_a_terminal(["batch", str(data_path("sample_shot")), "-o", "out"], tmp_path)
    assert code == 0 and "Gauss-Newton" in batch
