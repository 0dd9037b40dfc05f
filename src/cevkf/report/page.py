"""One self-contained HTML page from sections of figures, tables and text.

The page needs nothing but itself to be viewed: figures are embedded as
base64 PNG (``data:`` URIs), the style sheet is inline, there is no script and
no link outside the page (only ``#section`` anchors). Any report — a shot's,
a Monte Carlo campaign's — is a list of :class:`Section` handed to
:func:`render_page`.
"""

from __future__ import annotations

import base64
import html
import io
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif;
       margin: 0; color: #1b1b1b; background: #fafafa; line-height: 1.4; }
header { background: #20344c; color: #fff; padding: 14px 28px 12px; }
header h1 { margin: 0 0 4px; font-size: 1.5em; }
header p { margin: 0; color: #d7e1ec; }
nav { padding: 6px 28px; background: #e8edf3; font-size: 0.9em; }
nav a { margin-right: 14px; color: #20344c; text-decoration: none; }
main { padding: 4px 28px 28px; max-width: 1260px; }
section { margin-top: 18px; }
h2 { font-size: 1.2em; border-bottom: 2px solid #20344c; padding-bottom: 2px; }
.headline { display: flex; flex-wrap: wrap; gap: 10px; margin-top: 12px; }
.headline div { background: #fff; border: 1px solid #cfd8e3; border-radius: 4px;
                padding: 6px 12px; min-width: 150px; }
.headline b { display: block; font-size: 1.15em; }
.headline span { color: #555; font-size: 0.85em; }
.warnings { background: #fff4e0; border-left: 4px solid #e08a00; padding: 6px 12px;
            margin-top: 12px; }
.warnings.none { background: #eef7ee; border-left-color: #3a8a3a; }
figure { margin: 10px 0 18px; background: #fff; border: 1px solid #dde3ea; padding: 8px; }
figure img { max-width: 100%; height: auto; display: block; }
figcaption { font-size: 0.9em; color: #333; margin-top: 6px; }
table { border-collapse: collapse; background: #fff; font-size: 0.88em; margin: 8px 0 4px; }
th, td { border: 1px solid #cfd8e3; padding: 3px 8px; text-align: right; }
th { background: #e8edf3; }
td:first-child, th:first-child { text-align: left; }
td.bad { background: #fde2e2; }
.caption { font-size: 0.9em; color: #333; margin-bottom: 10px; }
pre { background: #fff; border: 1px solid #dde3ea; padding: 8px; overflow-x: auto; }
.scroll { overflow-x: auto; max-width: 100%; }
"""


@dataclass(frozen=True)
class Figure:
    """An embedded figure: PNG bytes, a caption (none when empty) and an alternative text."""

    png: bytes
    caption: str
    alt: str


@dataclass(frozen=True)
class Table:
    """A table: header, rows of already-formatted cells, a caption.

    ``flagged`` holds (row, column) indices of cells to highlight (outside 3 sigma).
    """

    columns: Sequence[str]
    rows: Sequence[Sequence[str]]
    caption: str = ""
    flagged: frozenset[tuple[int, int]] = frozenset()


@dataclass(frozen=True)
class Text:
    """A paragraph (``pre=True``: preformatted, e.g. settings as JSON)."""

    text: str
    pre: bool = False


Block = Figure | Table | Text


@dataclass(frozen=True)
class Section:
    """A titled part of the page."""

    title: str
    blocks: Sequence[Block] = field(default_factory=list)

    @property
    def anchor(self) -> str:
        """The section's ``id`` (for the navigation bar)."""
        return re.sub(r"[^a-z0-9]+", "-", self.title.lower()).strip("-") or "section"


def figure_png(fig: Any, *, dpi: int = 100) -> bytes:
    """A matplotlib figure as PNG bytes; the figure is closed."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=dpi)
    finally:
        plt.close(fig)
    return buf.getvalue()


def _figure(f: Figure) -> str:
    data = base64.b64encode(f.png).decode("ascii")
    cap = f"<figcaption>{html.escape(f.caption)}</figcaption>" if f.caption else ""
    return (
        f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(f.alt)}">{cap}</figure>'
    )


def _table(t: Table) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in t.columns)
    body = []
    for i, row in enumerate(t.rows):
        cells = "".join(
            f'<td class="bad">{html.escape(c)}</td>' if (i, j) in t.flagged
            else f"<td>{html.escape(c)}</td>"
            for j, c in enumerate(row)
        )  # fmt: skip
        body.append(f"<tr>{cells}</tr>")
    cap = f'<p class="caption">{html.escape(t.caption)}</p>' if t.caption else ""
    # A wide table scrolls inside its own box instead of widening the page.
    table = f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"
    return f'<div class="scroll">{table}</div>{cap}'


def _block(b: Block) -> str:
    if isinstance(b, Figure):
        return _figure(b)
    if isinstance(b, Table):
        return _table(b)
    if b.pre:
        return f"<pre>{html.escape(b.text)}</pre>"
    return f"<p>{html.escape(b.text)}</p>"


def render_page(
    title: str,
    sections: Sequence[Section],
    *,
    subtitle: str = "",
    headline: Sequence[tuple[str, str]] = (),
    warnings: Sequence[str] | None = (),
    footer: str = "",
) -> str:
    """The HTML page.

    Parameters
    ----------
    title, subtitle : str
        Page heading and the line under it.
    sections : sequence of Section
        The body, in order; each gets an entry in the navigation bar.
    headline : sequence of (value, label)
        Key numbers shown first, in boxes under the heading.
    warnings : sequence of str, optional
        Shown in a highlighted box above the sections ("no warnings" when empty);
        None: no box at all (a page that does not check for any).
    footer : str
        A last line (versions, when and how the page was made).
    """
    nav = "".join(f'<a href="#{s.anchor}">{html.escape(s.title)}</a>' for s in sections)
    boxes = "".join(
        f"<div><b>{html.escape(v)}</b><span>{html.escape(k)}</span></div>" for v, k in headline
    )
    if warnings is None:
        warn = ""
    elif warnings:
        items = "".join(f"<li>{html.escape(w)}</li>" for w in warnings)
        warn = f'<div class="warnings"><b>Warnings ({len(warnings)})</b><ul>{items}</ul></div>'
    else:
        warn = '<div class="warnings none">No warnings.</div>'
    body = "".join(
        f'<section id="{s.anchor}"><h2>{html.escape(s.title)}</h2>'
        + "".join(_block(b) for b in s.blocks)
        + "</section>"
        for s in sections
    )
    foot = f'<p class="caption">{html.escape(footer)}</p>' if footer else ""
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{html.escape(title)}</title>"
        '<link rel="icon" href="data:,">'  # no favicon request
        f"<style>{STYLE}</style></head><body>"
        f"<header><h1>{html.escape(title)}</h1><p>{html.escape(subtitle)}</p></header>"
        f"<nav>{nav}</nav><main>"
        f'<div class="headline">{boxes}</div>{warn}{body}{foot}'
        "</main></body></html>\n"
    )


__all__ = ["Block", "Figure", "Section", "Table", "Text", "figure_png", "render_page"]
