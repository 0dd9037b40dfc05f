"""The documentation says what the code does: its examples run."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from cevkf.pipeline.models.priors import read_prior_file

ROOT = Path(__file__).resolve().parents[2]
DOCS = sorted([*(ROOT / "docs").glob("*.md"), ROOT / "README.md"])


def _blocks(path: Path, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", path.read_text(), flags=re.S)


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_json_examples_are_valid_json(doc: Path) -> None:
    for block in _blocks(doc, "json"):
        json.loads(block)  # no // comments, no trailing commas


def test_prior_file_example_is_accepted(tmp_path: Path) -> None:
    text = (ROOT / "docs" / "batch.md").read_text()
    section = text.split("## Prior file", 1)[1]
    block = re.search(r"```json\n(.*?)```", section, flags=re.S)
    assert block is not None
    path = tmp_path / "prior.json"
    path.write_text(block.group(1))
    doc = read_prior_file(path)
    assert doc["mach_source"] in ("radar", "none")


def test_toml_examples_are_valid_and_load(tmp_path: Path) -> None:
    import tomllib

    from cevkf.sim.config import load_config

    for doc in DOCS:
        for block in _blocks(doc, "toml"):
            tomllib.loads(block)
            p = tmp_path / "c.toml"
            p.write_text(block)
            load_config(p)


def test_every_cli_doc_link_resolves() -> None:
    for doc in DOCS:
        for target in re.findall(r"\]\(((?:docs/)?[\w./-]+\.md)(?:#[\w-]+)?\)", doc.read_text()):
            base = ROOT if doc.name == "README.md" else doc.parent
            assert (base / target).is_file(), f"{doc.name} links to missing {target}"
