"""A self-contained HTML page: headings, paragraphs, tables and matplotlib figures.

Figures are embedded as base64 PNG (``data:`` URIs) and the style sheet is
inline, so the page needs no network and no other file. Kept apart from the
campaign's content so that it can serve other reports.
"""

from __future__ import annotations

import base64
import html
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from cevkf.tables import atomic_path

STYLE = """
body { font-family: sans-serif; margin: 2em; max-width: 1300px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 1.6em; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0; }
th, td { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
th { background: #f0f0f0; } td:first-child, th:first-child { text-align: left; }
img { max-width: 100%; } p.note { color: #555; font-size: 0.9em; }
"""


@dataclass(frozen=True)
class Section:
    """One section of the page: a heading, then any of text, a table, a figure.

    Attributes
    ----------
    heading : str
        Section title.
    text : str
        Paragraphs (plain text; blank lines separate paragraphs).
    table : DataFrame, optional
        Shown as an HTML table (floats with ``float_format``).
    figure : matplotlib Figure, optional
        Embedded as PNG.
    """

    heading: str
    text: str = ""
    table: pd.DataFrame | None = None
    figure: Any = None


def figure_png(fig: Any, dpi: int = 90) -> str:
    """A matplotlib figure as a base64 PNG string (the figure is closed)."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=dpi)
    finally:
        plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def render(title: str, sections: list[Section], *, float_format: str = "{:.4g}") -> str:
    """The page as a string."""
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{STYLE}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    for s in sections:
        parts.append(f"<h2>{html.escape(s.heading)}</h2>")
        for para in filter(None, (p.strip() for p in s.text.split("\n\n"))):
            parts.append(f"<p>{html.escape(para)}</p>")
        if s.table is not None:
            parts.append(
                s.table.to_html(index=False, float_format=float_format.format, na_rep="", border=0)
            )
        if s.figure is not None:
            alt = html.escape(s.heading)
            parts.append(f'<img alt="{alt}" src="data:image/png;base64,{figure_png(s.figure)}">')
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def write_page(path: str | Path, title: str, sections: list[Section]) -> Path:
    """Write the page atomically (a temporary file beside ``path``, renamed over it)."""
    target = Path(path)
    text = render(title, sections)
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return target


__all__ = ["Section", "figure_png", "render", "write_page"]
