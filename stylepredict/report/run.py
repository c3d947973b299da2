"""One call for a whole report run: tables → CSV/Markdown → figures → HTML page → MLflow.

What ``stylepredict tables`` and the ``paper_tables`` flow both call, so the two cannot drift.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stylepredict.engine.features import EngineParams
from stylepredict.report.presets import Preset
from stylepredict.report.tables import TableSet


@dataclass
class ReportRun:
    """What ``build_report`` produced.

    Attributes:
        tables: the ``TableSet``.
        paths: name → file (tables' CSV/Markdown, ``tables``, figures, ``page``).
        mlflow: the MLflow run (``run_id``, ``experiment_id``, ``tracking_uri``), {} if not logged.
    """

    tables: TableSet
    paths: dict[str, Path]
    mlflow: dict[str, str] = field(default_factory=dict)


def build_report(
    out_dir: str | Path,
    preset: str | Preset = "quick",
    seed: int = 0,
    params: EngineParams | None = None,
    track: bool = True,
    progress: Callable[[str], None] | None = None,
    **real: Any,
) -> ReportRun:
    """Run ``paper_tables`` and write everything under ``out_dir``.

    Layout: ``out_dir/tables/`` (``table_*.csv``, ``table_*.md``, ``tables.md``),
    ``out_dir/figures/fig{3,4,5}_*.png``, ``out_dir/report.html``; simulated logs under
    ``out_dir/work/sim``.

    Args:
        out_dir: the output folder.
        preset: ``test``, ``quick`` or ``full`` (or a ``Preset``).
        seed: the run's seed.
        params: engine parameters.
        track: log to MLflow (experiment ``stylepredict-paper_tables``).
        progress: called with one-line messages.
        **real: ``real_tracks``, ``real_annotations``, ``real_labels``, ``real_name``,
            ``nav_dir``, ``dask_address`` for ``paper_tables``.

    Returns:
        The run.

    Raises:
        StylePredictError subclasses: bad inputs, unwritable folder, MLflow unreachable.
    """
    from stylepredict.report.figures import make_figures
    from stylepredict.report.page import render_page
    from stylepredict.report.render import log_tables, write_tables
    from stylepredict.report.tables import paper_tables

    out = Path(out_dir)
    result = paper_tables(out / "work", preset, seed, params, progress=progress, **real)
    paths = write_tables(result, out / "tables")
    if progress:
        progress("figures")
    figures = make_figures(result, out / "figures")
    paths.update(figures)
    meta = {
        "preset": result.params["preset"]["name"],
        "seed": seed,
        "episodes": result.data.index.height,
        "total time": f"{result.seconds['total']:.0f} s",
    }
    paths["page"] = render_page(
        result.tables, result.notes, figures, out / "report.html", meta=meta
    )
    run: dict[str, str] = {}
    if track:
        # a folder logged at the root keeps its name: figures/fig3_centrality.png, ...
        # and the tables as written, with their notes, in one file (tables/tables.md)
        files: dict[str, str | Path] = {
            "": out / "figures",
            "report": paths["page"],
            "tables": paths["tables"],
        }
        run = log_tables(result, files=files)
    return ReportRun(result, paths, run)
