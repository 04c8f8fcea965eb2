"""One self-contained HTML page from sections of text, tables and PNG figures (embedded as base64).

The page carries a small inline script that marks every figure it could decode
(``data-drawn="yes"``, its place on the page in ``data-rect``, and ``data-figures-drawn`` on
``<body>``), so a headless browser's DOM dump and screenshot tell whether each figure drew.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from dataclasses import dataclass, field

__all__ = ["Figure", "Section", "Table", "render_page"]

_CSS = """
body { font-family: system-ui, sans-serif; max-width: 60rem; margin: 1.5rem auto; padding: 0 1rem; color: #222; }
h1 { font-size: 1.5rem; } h2 { font-size: 1.2rem; margin-top: 2rem; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.5rem 0 1rem; font-size: 0.9rem; }
th, td { border: 1px solid #ccc; padding: 0.2rem 0.5rem; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 0.5rem 0 1.5rem; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.85rem; color: #555; } .note { color: #8a4b00; } code { font-size: 0.9em; }
"""

_SCRIPT = """
window.addEventListener("load", function () {
  var imgs = document.querySelectorAll("img.figure"), n = 0;
  imgs.forEach(function (im) {
    var ok = im.complete && im.naturalWidth > 0 && im.naturalHeight > 0;
    im.setAttribute("data-drawn", ok ? "yes" : "no");
    var r = im.getBoundingClientRect();
    im.setAttribute("data-rect", [r.left + window.scrollX, r.top + window.scrollY, r.width, r.height]
      .map(Math.round).join(","));
    if (ok) { n += 1; }
  });
  document.body.setAttribute("data-figures-drawn", String(n));
  document.body.setAttribute("data-figures-total", String(imgs.length));
});
"""


@dataclass(frozen=True)
class Figure:
    """A PNG figure: ``key`` becomes its element id (``fig-<key>``)."""

    key: str
    png: bytes
    caption: str


@dataclass(frozen=True)
class Table:
    """A table of already formatted cells; cells that look numeric are right-aligned."""

    columns: tuple[str, ...]
    rows: Sequence[Sequence[str]]
    caption: str = ""


@dataclass(frozen=True)
class Section:
    title: str
    paragraphs: tuple[str, ...] = ()
    tables: tuple[Table, ...] = ()
    figures: tuple[Figure, ...] = ()
    notes: tuple[str, ...] = field(default=())


def _is_number(cell: str) -> bool:
    head = cell.strip().split(" ")[0].lstrip("+-")
    return bool(head) and head.replace(".", "", 1).replace("e-", "", 1).replace("e+", "", 1).isdigit()


def _table(t: Table) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in t.columns)
    body = []
    for row in t.rows:
        cells = "".join(
            f'<td class="num">{html.escape(c)}</td>' if _is_number(c) else f"<td>{html.escape(c)}</td>" for c in row
        )
        body.append(f"<tr>{cells}</tr>")
    cap = f"<caption>{html.escape(t.caption)}</caption>" if t.caption else ""
    return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _figure(f: Figure) -> str:
    data = base64.b64encode(f.png).decode("ascii")
    key = html.escape(f.key, quote=True)
    return (
        f'<figure><img class="figure" id="fig-{key}" alt="{html.escape(f.caption, quote=True)}" '
        f'src="data:image/png;base64,{data}"><figcaption>{html.escape(f.caption)}</figcaption></figure>'
    )


def render_page(title: str, sections: Sequence[Section], *, subtitle: str = "") -> str:
    """The whole page as one string (UTF-8 HTML5, no external resources)."""
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{_CSS}</style><script>{_SCRIPT}</script></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    if subtitle:
        parts.append(f"<p>{html.escape(subtitle)}</p>")
    for s in sections:
        parts.append(f"<section><h2>{html.escape(s.title)}</h2>")
        parts.extend(f"<p>{html.escape(p)}</p>" for p in s.paragraphs)
        parts.extend(f'<p class="note">{html.escape(n)}</p>' for n in s.notes)
        parts.extend(_table(t) for t in s.tables)
        parts.extend(_figure(f) for f in s.figures)
        parts.append("</section>")
    parts.append("</body></html>")
    return "\n".join(parts)
