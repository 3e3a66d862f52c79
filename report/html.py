"""The page: a self-contained HTML document of sections, tables and inline SVG figures."""

from __future__ import annotations

import html
from collections.abc import Iterable, Sequence

__all__ = ["page", "paragraph", "section", "table"]

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 70em; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 2em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.5em 0; } td, th { padding: 0.2em 0.8em; border-bottom: 1px solid #eee; }
th { text-align: left; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
.status-recommended, .verdict-delivered { color: #176117; font-weight: bold; }
.status-rejected, .status-failed, .verdict-deviates { color: #a11; font-weight: bold; }
.status-uncertified, .status-keep-current, .verdict-not-enough-excitation { color: #a60; font-weight: bold; }
.note { color: #555; } svg { max-width: 100%; height: auto; }
"""


def page(title: str, body: Iterable[str]) -> str:
    """A whole HTML document: ``title`` and the sections in ``body`` (already HTML)."""
    return (
        f"<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{_STYLE}</style></head><body><h1>{html.escape(title)}</h1>\n" + "\n".join(body) + "\n</body></html>\n"
    )


def section(title: str, *parts: str) -> str:
    """A titled section of already-HTML parts."""
    return f"<h2>{html.escape(title)}</h2>\n" + "\n".join(parts)


def table(header: Sequence[str], rows: Iterable[Sequence[object]], classes: Sequence[str] = ()) -> str:
    """A table; numbers right-aligned, every cell escaped; ``classes`` per column (e.g. ``status-…``)."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = []
    for row in rows:
        cells = []
        for k, value in enumerate(row):
            css = classes[k] if k < len(classes) else ""
            if isinstance(value, float):
                cells.append(f"<td class='num {css}'>{value:.4g}</td>")
            elif isinstance(value, int):
                cells.append(f"<td class='num {css}'>{value}</td>")
            else:
                text = "" if value is None else str(value)
                kind = f"{css}-{text.replace(' ', '-')}" if css else ""
                cells.append(f"<td class='{kind}'>{html.escape(text)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{head}</tr>\n" + "\n".join(body) + "</table>"


def paragraph(text: str, css: str = "") -> str:
    """One escaped paragraph."""
    return f"<p class='{css}'>{html.escape(text)}</p>"
