"""How far Table V's cells move between training seeds, beside their intervals over episodes.

``stylepredict nav spread DIR [DIR ...]``: each DIR is a finished ``stylepredict nav grid --out
DIR`` (its ``table_v.parquet``), one per training seed (``--seed``), the rest of the command the
same. For every cell (n, traffic, policy): each run's mean speed, lane changes, collision rate
and return, their range over the runs, and the mean width of the runs' 95 % bootstrap
intervals over episodes (which say how well the evaluation episodes pin down *one trained
policy*, not how much training moves it). Then, per (n, traffic, run), whether the GCN policy
beats the MLP one on return and on collisions. Results in docs/REPORT.md (*Table V over three
training seeds*).
"""

from __future__ import annotations

from pathlib import Path

import polars as pl

from stylepredict.nav.errors import NavConfigError
from stylepredict.nav.settings import TRAFFIC_SETTINGS

COLUMNS = (
    "policy",
    "vehicles",
    "traffic",
    "avg_speed",
    "avg_speed_ci_low",
    "avg_speed_ci_high",
    "avg_speed_paper",
    "lane_changes",
    "lane_changes_ci_low",
    "lane_changes_ci_high",
    "lane_changes_paper",
    "collision_rate",
    "mean_return",
    "return_ci_low",
    "return_ci_high",
)  # what the spread reads of a table_v.parquet


def read_runs(folders: list[Path]) -> pl.DataFrame:
    """The folders' ``table_v.parquet`` rows, with a ``run`` column (the folder's position).

    Raises:
        NavConfigError: a folder without a readable ``table_v.parquet``, or one that lacks a
            column the spread reads.
    """
    frames = []
    for k, folder in enumerate(folders):
        path = folder / "table_v.parquet"
        if not path.is_file():
            raise NavConfigError(f"{path}: no table_v.parquet (is the grid finished?)")
        try:
            frame = pl.read_parquet(path)
        except (OSError, pl.exceptions.PolarsError) as exc:
            raise NavConfigError(f"{path}: cannot read table_v parquet: {exc}") from None
        missing = [c for c in COLUMNS if c not in frame.columns]
        if missing:
            raise NavConfigError(
                f"{path}: field {missing[0]!r} missing (a table_v.parquet of an older version?)"
            )
        frames.append(frame.select(COLUMNS).with_columns(pl.lit(k).alias("run")))
    if not frames:
        raise NavConfigError("no grid folders given")
    return pl.concat(frames)


def _paper(value: object) -> str:
    """The paper's number, or a dash where it has none (the random policy's rows)."""
    return "—" if value is None else str(value)


def spread_table(runs: pl.DataFrame) -> str:
    """The per-cell Markdown table: runs' values (in run order), their range, interval widths."""

    def values(g: pl.DataFrame, column: str, digits: int = 2) -> str:
        return "/".join(f"{v:.{digits}f}" for v in g[column].to_list())

    def span(g: pl.DataFrame, column: str) -> float:
        return float(g[column].max()) - float(g[column].min())  # type: ignore[arg-type]

    def width(g: pl.DataFrame, stem: str) -> float:
        return float((g[f"{stem}_ci_high"] - g[f"{stem}_ci_low"]).mean())  # type: ignore[arg-type]

    lines = [
        "| n | traffic | policy | speed [m/s] per run (range) | speed interval width | paper "
        "| lane changes per run (range) | LC interval width | paper | collision rate per run "
        "| return per run (range) | return interval width |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    cells = runs.sort("run").group_by("vehicles", "traffic", "policy", maintain_order=True)
    ordered = [((int(n), str(tr), str(pol)), g) for (n, tr, pol), g in cells]
    order = {name: k for k, name in enumerate(TRAFFIC_SETTINGS)}
    ordered.sort(key=lambda item: (-item[0][0], order.get(item[0][1], len(order)), item[0][2]))
    for (n, traffic, policy), g in ordered:
        lines.append(
            f"| {n} | {traffic} | {policy.upper()} | {values(g, 'avg_speed')} "
            f"({span(g, 'avg_speed'):.2f}) | {width(g, 'avg_speed'):.2f} | "
            f"{_paper(g['avg_speed_paper'][0])} | {values(g, 'lane_changes')} "
            f"({span(g, 'lane_changes'):.2f}) | {width(g, 'lane_changes'):.2f} | "
            f"{_paper(g['lane_changes_paper'][0])} | {values(g, 'collision_rate')} | "
            f"{values(g, 'mean_return', 1)} ({span(g, 'mean_return'):.1f}) | "
            f"{width(g, 'return'):.1f} |"
        )
    return "\n".join(lines)


def gcn_against_mlp(runs: pl.DataFrame) -> tuple[int, int, int]:
    """(pairs, pairs where the GCN's return is higher, pairs where it collides less): one pair
    per (n, traffic, run) that has both policies."""
    if not {"gcn", "mlp"} <= set(runs["policy"].to_list()):
        return 0, 0, 0
    wide = runs.pivot(
        on="policy", index=["vehicles", "traffic", "run"], values=["mean_return", "collision_rate"]
    ).drop_nulls(["mean_return_gcn", "mean_return_mlp"])
    better = int((wide["mean_return_gcn"] > wide["mean_return_mlp"]).sum())
    safer = int((wide["collision_rate_gcn"] < wide["collision_rate_mlp"]).sum())
    return wide.height, better, safer
