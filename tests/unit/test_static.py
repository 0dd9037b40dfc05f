"""Static checks run as tests so that CI enforces them: ruff, mypy, import contracts."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
INSTALL = "pip install -e '.[test]' -c constraints/test.txt"
CHECKERS = (
    "mypy", "ruff", "import-linter", "pandas-stubs", "scipy-stubs", "types-jsonschema", "numpy",
)  # fmt: skip


def _pins() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "constraints" / "test.txt").read_text().splitlines():
        name, sep, version = line.partition("==")
        if sep and not line.startswith("#"):
            pins[name.strip().lower()] = version.strip()
    return pins


def test_the_checkers_are_the_pinned_versions() -> None:
    """The static checks are only reproducible with the checkers (and stubs) they were run with."""
    from importlib.metadata import version

    pins = _pins()
    wrong = {name: (version(name), pins[name]) for name in CHECKERS if version(name) != pins[name]}
    assert not wrong, f"installed (found, pinned): {wrong}; reinstall with {INSTALL}"


def test_readme_and_ci_run_one_test_command() -> None:
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert ci in readme and "-c constraints/test.txt" in ci


def _tool(name: str) -> list[str]:
    exe = Path(sys.executable).parent / name
    if exe.exists():
        return [str(exe)]
    found = shutil.which(name)
    if found is None:
        pytest.fail(f"{name} is not installed ({INSTALL})")
    return [found]


@pytest.mark.parametrize(
    "cmd",
    [
        ["ruff", "check", "src", "tests", "tools"],
        ["ruff", "format", "--check", "src", "tests", "tools"],
        ["lint-imports"],
    ],
    ids=["ruff-check", "ruff-format", "import-contracts"],
)
def test_tool_clean(cmd: list[str]) -> None:
    out = subprocess.run(
        _tool(cmd[0]) + cmd[1:], cwd=ROOT, capture_output=True, text=True, check=False
    )
    assert out.returncode == 0, out.stdout + out.stderr


@pytest.mark.slow
def test_mypy_clean() -> None:
    out = subprocess.run([*_tool("mypy")], cwd=ROOT, capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stdout + out.stderr
