"""One static HTML page gathering a ``paper_tables`` run: every table, every figure, the timings.

The page is self-contained apart from the PNG files beside it (relative ``<img>`` paths), uses
no script and no network resource, and opens from ``file://`` in any browser. The paper's
columns (``paper_*``) are set in grey italics beside ours.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import polars as pl

from stylepredict.report import ReportError

CSS = """
body { font-family: system-ui, -apple-system, 'Segoe UI', sans-serif; margin: 2em auto;
       max-width: 1200px; color: #222; background: #fff; line-height: 1.4; padding: 0 1em; }
h1 { border-bottom: 2px solid #d62728; padding-bottom: .2em; }
h2 { margin-top: 1.6em; color: #1f3b73; }
table { border-collapse: collapse; margin: .6em 0; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: right; white-space: nowrap; }
div.wide { overflow-x: auto; max-width: 100%; }
th { background: #eef2f8; }
td.text { text-align: left; }
td.paper, th.paper { color: #666; font-style: italic; background: #f7f7f7; }
p.note { color: #555; font-style: italic; margin: .2em 0; }
figure { margin: 1em 0; }
figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { color: #555; font-size: 13px; }
.meta { color: #555; font-size: 13px; }
"""

FIGURE_CAPTIONS = {
    "fig3": "Fig. 3 — ζ_d and ζ_c of a conservative, an overspeeding and a weaving vehicle, "
    "with their regularised polynomial fits.",
    "fig4": "Fig. 4 — a maneuver's centrality and SLE, the annotation distribution P(T) "
    "(shaded), E[T] and t_SLE: the TDE is the gap between the two vertical lines.",
    "fig5": "Fig. 5 — condition number against window length: raw time, regularised, and time "
    "scaled to [−1, 1].",
}


def _cell(value: Any, digits: int = 3) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.{digits}g}" if math.isfinite(value) else str(value)
    return html.escape(str(value))


def table_html(table: pl.DataFrame) -> str:
    """A polars table as an HTML ``<table>`` (``paper_*`` columns styled apart)."""
    cols = table.columns
    head = "".join(
        f'<th class="paper">{html.escape(c)}</th>'
        if c.startswith("paper")
        else f"<th>{html.escape(c)}</th>"
        for c in cols
    )
    rows = []
    for row in table.iter_rows():
        cells = []
        for c, v in zip(cols, row, strict=True):
            cls = "paper" if c.startswith("paper") else ("text" if isinstance(v, str) else "")
            cells.append(f'<td class="{cls}">{_cell(v)}</td>' if cls else f"<td>{_cell(v)}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    body = "".join(rows)
    markup = f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
    return f'<div class="wide">{markup}</div>'


def render_page(
    tables: Mapping[str, pl.DataFrame | None],
    notes: Mapping[str, str],
    figures: Mapping[str, str | Path],
    out: str | Path,
    title: str = "StylePredict — paper tables",
    meta: Mapping[str, Any] | None = None,
) -> Path:
    """Write the page.

    Args:
        tables: name → table (None: not run; its note says why).
        notes: name → one-line note.
        figures: ``fig3``/``fig4``/``fig5`` → PNG path (linked relative to the page).
        out: the ``.html`` file.
        title: the page title.
        meta: key → value shown under the title (preset, seed, timings).

    Returns:
        The path written.

    Raises:
        ReportError: the file cannot be written.
    """
    from stylepredict.report.render import TITLES

    out = Path(out)
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    if meta:
        items = " · ".join(f"{html.escape(str(k))}: {html.escape(str(v))}" for k, v in meta.items())
        parts.append(f'<p class="meta">{items}</p>')
    parts.append(
        '<p class="meta">Columns in grey italics are the paper\'s numbers (Chandra, Bera, '
        "Manocha 2021); the others are measured in this run.</p>"
    )
    names = list(TITLES) + [n for n in tables if n not in TITLES]
    for name in names:
        if name not in tables and name not in notes:
            continue
        parts.append(f"<h2>{html.escape(TITLES.get(name, name))}</h2>")
        if notes.get(name):
            parts.append(f'<p class="note">{html.escape(notes[name])}</p>')
        table = tables.get(name)
        if table is not None:
            parts.append(table_html(table))
    if figures:
        parts.append("<h2>Figures</h2>")
    for key, path in figures.items():
        p = Path(path)
        if p.suffix.lower() not in (".png", ".svg", ".jpg"):  # the data behind a figure
            continue
        try:
            src = p.resolve().relative_to(out.resolve().parent).as_posix()
        except ValueError:
            src = p.resolve().as_uri()
        caption = FIGURE_CAPTIONS.get(key, key)
        parts.append(
            f'<figure><img src="{html.escape(src)}" alt="{html.escape(caption)}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
    parts.append("</body></html>")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text("\n".join(parts), encoding="utf-8")
    except OSError as exc:
        raise ReportError(f"cannot write the report page {out}: {exc}") from exc
    return out
