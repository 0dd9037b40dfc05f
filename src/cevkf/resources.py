"""Locate the bundled data files (default aero database, tap layouts, sample shot).

In a wheel they are installed as ``cevkf/_data``; in a source checkout or an
editable install they are read from the repository's ``data/`` folder.
"""

from __future__ import annotations

from pathlib import Path


def data_dir() -> Path:
    """The folder holding the bundled data."""
    here = Path(__file__).resolve().parent
    installed = here / "_data"
    if installed.is_dir():
        return installed
    checkout = here.parents[1] / "data"
    if checkout.is_dir():
        return checkout
    raise FileNotFoundError(f"bundled data not found in {installed} or {checkout}")


def data_path(*parts: str) -> Path:
    """Path of a bundled data file, e.g. ``data_path("layouts", "9tap.csv")``."""
    return data_dir().joinpath(*parts)
