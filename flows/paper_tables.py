"""The ``paper_tables`` flow: the paper's Tables I–V, Figs. 3–5 and the report page as one run.

Thin: one task calls ``stylepredict.report.run.build_report`` (tables → CSV/Markdown →
figures → HTML → MLflow experiment ``stylepredict-paper_tables``), the same function the
``stylepredict tables`` command calls. The simulation inside is seeded, so a re-run with the
same seed gives the same tables.
"""

from __future__ import annotations

from typing import Any

from prefect import flow, task

from . import settings as _settings  # noqa: F401  (Prefect defaults for embedded runs)


@task(name="paper_tables", retries=0)
def paper_tables_task(
    out_dir: str,
    preset: str | dict[str, Any],
    seed: int,
    params: dict[str, Any] | None = None,
    track: bool = True,
    real: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Build the whole report (``build_report``); return paths, timings and the MLflow run."""
    from stylepredict.engine.features import EngineParams
    from stylepredict.report.presets import Preset
    from stylepredict.report.run import build_report

    fields: dict[str, Any] = {} if isinstance(preset, str) else dict(preset)
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()}
    chosen: str | Preset = preset if isinstance(preset, str) else Preset(**fields)
    run = build_report(
        out_dir, chosen, seed, EngineParams(**(params or {})), track=track, **(real or {})
    )
    return {
        "paths": {k: str(v) for k, v in run.paths.items()},
        "seconds": run.tables.seconds,
        "notes": run.tables.notes,
        "mlflow": run.mlflow,
    }


@flow(name="paper_tables")
def paper_tables_flow(
    out_dir: str,
    preset: str | dict[str, Any] = "quick",
    seed: int = 0,
    params: dict[str, Any] | None = None,
    track: bool = True,
    tracks: str | None = None,
    annotations: str | None = None,
    labels: str | None = None,
    name: str | None = None,
    nav_dir: str | None = None,
) -> dict[str, Any]:
    """Regenerate the paper's tables and figures under ``out_dir`` and log them to MLflow.

    ``preset`` is a preset name (``test``, ``quick``, ``full``) or the fields of a
    ``stylepredict.report.tables.Preset`` as a dict (lists become tuples).
    """
    real = {
        "real_tracks": tracks,
        "real_annotations": annotations,
        "real_labels": labels,
        "real_name": name,
        "nav_dir": nav_dir,
    }
    return paper_tables_task(out_dir, preset, seed, params, track, real)
