"""Rendering and logging of a table run: Markdown, CSV, the combined page, MLflow."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import polars as pl

from stylepredict.report import ReportError
from stylepredict.report.tables import TableSet

TITLES: dict[str, str] = {
    "table_i": "Table I — styles, centrality, SLE/SIE, and measured separation",
    "table_ii": "Table II — simulation TDE [s] by density, noise and lanes",
    "table_iii": "Table III — TDE [s] per style, with each style's share",
    "table_iii_detectors": "Table III (detectors) — detected events against reference events",
    "table_iv": "Table IV — weighted accuracy [%] of the classifiers and baselines",
    "table_v": "Table V — behaviour-guided navigation (avg speed m/s, lane changes)",
}


def table_markdown(name: str, table: pl.DataFrame | None, note: str = "") -> str:
    """One table as a Markdown section: title, note, and the table (or the note alone)."""
    from stylepredict.tracking import markdown_table

    lines = [f"## {TITLES.get(name, name)}", ""]
    if note:
        lines += [f"_{note}_", ""]
    if table is not None:
        lines.append(markdown_table(table, digits=3))
    return "\n".join(lines) + "\n"


def write_tables(result: TableSet, out_dir: str | Path) -> dict[str, Path]:
    """Write every table as CSV and Markdown, and ``tables.md`` with all of them.

    Returns:
        name → path (``<name>.csv``, ``<name>.md`` and ``tables`` for the combined file).

    Raises:
        ReportError: the folder cannot be written.
    """
    out = Path(out_dir)
    paths: dict[str, Path] = {}
    try:
        out.mkdir(parents=True, exist_ok=True)
        sections = []
        for name in TITLES:
            table = result.tables.get(name)
            md = table_markdown(name, table, result.notes.get(name, ""))
            sections.append(md)
            (out / f"{name}.md").write_text(md)
            paths[f"{name}.md"] = out / f"{name}.md"
            if table is not None:
                table.write_csv(out / f"{name}.csv")
                paths[f"{name}.csv"] = out / f"{name}.csv"
            else:  # not run this time: an earlier run's CSV would pass for this run's
                (out / f"{name}.csv").unlink(missing_ok=True)
        combined = out / "tables.md"
        preset, seed = result.params["preset"]["name"], result.params["seed"]
        header = f"# Paper tables (preset {preset}, seed {seed})\n\n"
        combined.write_text(header + "\n".join(sections))
        paths["tables"] = combined
    except OSError as exc:
        raise ReportError(f"cannot write tables to {out}: {exc}") from exc
    return paths


def log_tables(
    result: TableSet, files: Mapping[str, str | Path] | None = None, run_name: str | None = None
) -> dict[str, str]:
    """Log the run to MLflow (experiment ``stylepredict-paper_tables``).

    Args:
        result: the tables.
        files: extra artifacts, artifact folder → path (figures, the page).
        run_name: the run name (default ``tables-<preset>-seed<seed>``).

    Returns:
        ``run_id``, ``experiment_id``, ``tracking_uri``.

    Raises:
        TrackingError: MLflow unreachable.
    """
    from stylepredict.tracking import log_run

    name = run_name or f"tables-{result.params['preset']['name']}-seed{result.params['seed']}"
    return log_run(
        "paper_tables",
        name,
        result.params,
        result.metrics(),
        tables=result.tables,
        files=dict(files or {}),
        tags={"preset": str(result.params["preset"]["name"])},
    )


def frames_equal(a: Mapping[str, pl.DataFrame], b: Mapping[str, pl.DataFrame]) -> list[str]:
    """Names of the tables that differ between two runs (for the reproducibility check)."""
    names: Sequence[str] = sorted(set(a) | set(b))
    return [n for n in names if n not in a or n not in b or not a[n].equals(b[n])]
