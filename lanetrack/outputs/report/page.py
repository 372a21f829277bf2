"""The HTML of a report page: one self-contained file (its style, script, plots and images
inline; nothing is fetched, so it opens offline), a figures list and sortable tables.

A table cell is `Cell(text, sort)`: the text shown (escaped here, or `html` already built) and
the key the column sorts by (a number, or text; None sorts last). Clicking a column's header
sorts by it, again reverses.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from lanetrack.io.files import write_text_output

STYLE = """
body { font: 14px/1.4 system-ui, sans-serif; margin: 1.5em auto; max-width: 1150px; padding: 0 1em; color: #222; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; } h2 { font-size: 1.15em; margin-top: 1.6em; }
.sub { color: #666; margin-top: 0; }
.figures { display: flex; flex-wrap: wrap; gap: 0.5em 1.5em; padding: 0; list-style: none; }
.figures li { background: #f3f5f8; padding: 0.4em 0.8em; border-radius: 4px; }
.figures b { display: block; font-size: 1.25em; }
svg { max-width: 100%; height: auto; }
table { border-collapse: collapse; width: 100%; font-size: 13px; }
th, td { border-bottom: 1px solid #ddd; padding: 0.25em 0.5em; text-align: left; vertical-align: top; }
td.num, th.num { text-align: right; font-variant-numeric: tabular-nums; }
table.sortable th { cursor: pointer; user-select: none; background: #f3f5f8; position: sticky; top: 0; }
table.sortable th[aria-sort=ascending]::after { content: " \\25B2"; }
table.sortable th[aria-sort=descending]::after { content: " \\25BC"; }
.failed { color: #b02020; } .skipped { color: #777; }
.thumbs { display: flex; flex-wrap: wrap; gap: 0.8em; }
.thumbs figure { margin: 0; width: 320px; } .thumbs img { width: 320px; display: block; }
.thumbs figcaption { font-size: 12px; color: #444; }
"""

# Sorts a table's body by the clicked column's data-sort keys (numbers numerically, empty last).
SORT_SCRIPT = """
document.querySelectorAll("table.sortable").forEach(function (table) {
  var heads = table.tHead.rows[0].cells;
  Array.prototype.forEach.call(heads, function (head, column) {
    head.addEventListener("click", function () {
      var descending = head.getAttribute("aria-sort") === "ascending";
      Array.prototype.forEach.call(heads, function (h) { h.removeAttribute("aria-sort"); });
      head.setAttribute("aria-sort", descending ? "descending" : "ascending");
      var numeric = head.classList.contains("num");
      var body = table.tBodies[0];
      var rows = Array.prototype.slice.call(body.rows);
      rows.sort(function (a, b) {
        var x = a.cells[column].dataset.sort, y = b.cells[column].dataset.sort;
        if (x === "" || y === "") { return (x === "") - (y === ""); }
        var order = numeric ? Number(x) - Number(y) : x.localeCompare(y);
        return descending ? -order : order;
      });
      rows.forEach(function (row) { body.appendChild(row); });
    });
  });
});
"""


@dataclass(frozen=True)
class Cell:
    """A table cell: what it shows and what its column sorts by."""

    text: str
    sort: float | str | None = None
    html: bool = False  # `text` is markup already (a link)


@dataclass(frozen=True)
class Column:
    label: str
    numeric: bool = False


def escape(text: object) -> str:
    return html.escape(str(text), quote=True)


def number(value: float | None, digits: int = 2, suffix: str = "") -> Cell:
    """A numeric cell; an unknown value shows a dash and sorts last."""
    if value is None:
        return Cell("–", None)
    return Cell(f"{value:.{digits}f}{suffix}", value)


def figures_list(items: Sequence[tuple[str, str]]) -> str:
    """Headline figures, `(label, value)` each, as a row of tiles."""
    tiles = "".join(f"<li><b>{escape(value)}</b>{escape(label)}</li>" for label, value in items)
    return f'<ul class="figures">{tiles}</ul>'


def table(columns: Sequence[Column], rows: Sequence[Sequence[Cell]], *, sortable: bool = True,
          row_classes: Sequence[str] | None = None) -> str:
    heads = "".join(f'<th{" class=num" if c.numeric else ""}>{escape(c.label)}</th>' for c in columns)
    lines = []
    for index, row in enumerate(rows):
        cells = []
        for column, cell in zip(columns, row, strict=True):
            key = "" if cell.sort is None else escape(cell.sort)
            text = cell.text if cell.html else escape(cell.text)
            cells.append(f'<td{" class=num" if column.numeric else ""} data-sort="{key}">{text}</td>')
        css = f' class="{row_classes[index]}"' if row_classes else ""
        lines.append(f"<tr{css}>{''.join(cells)}</tr>")
    kind = ' class="sortable"' if sortable else ""
    return f"<table{kind}><thead><tr>{heads}</tr></thead><tbody>{''.join(lines)}</tbody></table>"


def document(title: str, subtitle: str, body: str) -> str:
    """The whole page."""
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{escape(title)}</title><style>{STYLE}</style></head><body>"
            f'<h1>{escape(title)}</h1><p class="sub">{escape(subtitle)}</p>{body}'
            f"<script>{SORT_SCRIPT}</script></body></html>\n")


def write_page(path: Path, text: str, *, overwrite: bool) -> Path:
    """Write a page the way every output is written (complete or not at all)."""
    write_text_output(path, text, overwrite=overwrite)
    return path
