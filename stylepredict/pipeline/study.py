"""What a pipeline run reports beside the comparison: κ per window, the feature schema, TDE tables.

Metric names are the same in every run (fractions for accuracies, seconds for TDE):

- ``kappa_raw``, ``kappa_scaled``, ``kappa_reg``, ``alpha`` — one value per window length T,
  logged as MLflow steps (step = T);
- ``tde_mean_s/<STYLE>``, ``tde_n/<STYLE>`` — mean TDE [s] and number of scored maneuvers per
  style abbreviation (``ALL`` for every style together);
- with a noise-free reference (the robustness sweep's ε > 0 points, ``paired_tde_metrics``):
  ``tde_n_paired/<STYLE>``, ``tde_paired_s/<STYLE>``, ``tde_paired_clean_s/<STYLE>``,
  ``delta_tde_s/<STYLE>``, ``delta_tde_ci_low_s/<STYLE>``, ``delta_tde_ci_high_s/<STYLE>`` —
  the two runs on the maneuvers both scored (``evaluation.tde.paired_tde_summary``).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import polars as pl

from stylepredict.engine.features import EngineParams
from stylepredict.engine.regression import condition_table

DEFAULT_KAPPA_WINDOWS = (5, 9, 15, 21, 31, 45, 61)  # [frames]
KAPPA_COLUMNS = ("kappa_raw", "kappa_scaled", "kappa_reg", "alpha")


def kappa_table(windows: list[int] | None, params: EngineParams) -> pl.DataFrame:
    """κ raw, scaled and regularised (and α) per window length (the engine's window included)."""
    chosen = sorted({*(windows or DEFAULT_KAPPA_WINDOWS), params.window})
    rule = params.alpha_rule()
    return condition_table(
        chosen,
        params.degree,
        params.basis,
        "condition" if rule == "gcv" else rule,
        params.target_kappa,
    )


def kappa_series(table: pl.DataFrame) -> dict[int, dict[str, float]]:
    """Window T → ``{kappa_raw, kappa_scaled, kappa_reg, alpha}`` (to log with step = T)."""
    return {
        int(row["window"]): {k: float(row[k]) for k in KAPPA_COLUMNS if row[k] is not None}
        for row in table.iter_rows(named=True)
    }


def tde_metrics(summary: pl.DataFrame) -> dict[str, float]:
    """``tde_mean_s/<ABBR>`` and ``tde_n/<ABBR>`` from a ``tde_summary`` table."""
    out: dict[str, float] = {}
    for row in summary.iter_rows(named=True):
        abbr = str(row["abbreviation"]).upper()
        if row["mean_tde_s"] is not None:
            out[f"tde_mean_s/{abbr}"] = float(row["mean_tde_s"])
        out[f"tde_n/{abbr}"] = float(row["n_scored"])
    return out


#: ``paired_tde_summary`` column → metric name stem.
PAIRED_METRICS = {
    "n_paired": "tde_n_paired",
    "tde_paired_s": "tde_paired_s",
    "tde_paired_clean_s": "tde_paired_clean_s",
    "delta_tde_s": "delta_tde_s",
    "delta_tde_ci_low_s": "delta_tde_ci_low_s",
    "delta_tde_ci_high_s": "delta_tde_ci_high_s",
}


def paired_tde_metrics(paired: pl.DataFrame) -> dict[str, float]:
    """``tde_n_paired/<ABBR>``, ``delta_tde_s/<ABBR>``, … from a ``paired_tde_summary`` table
    (the null values, e.g. an interval of too few episodes, left out)."""
    out: dict[str, float] = {}
    for row in paired.iter_rows(named=True):
        abbr = str(row["abbreviation"]).upper()
        for column, stem in PAIRED_METRICS.items():
            if row[column] is not None:
                out[f"{stem}/{abbr}"] = float(row[column])
    return out


def feature_schema(feature_path: str | Path, params: EngineParams, out: Path) -> Path:
    """The feature table's columns and types, with the engine parameters, as JSON."""
    schema = pl.read_parquet_schema(feature_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {"columns": {k: str(v) for k, v in schema.items()}, "engine": asdict(params)}, indent=1
        )
    )
    return out


def write_table(table: pl.DataFrame, root: str | Path, name: str) -> str:
    """Write ``root/tables/<name>.parquet``; return its path."""
    path = Path(root) / "tables" / f"{name}.parquet"
    path.parent.mkdir(parents=True, exist_ok=True)
    table.write_parquet(path)
    return str(path)
