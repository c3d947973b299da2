"""Labels files: one behaviour per (episode, agent), read, validated and joined to agents."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import polars as pl

from stylepredict.models.base import BEHAVIOURS, ModelError

LABEL_ID_ALIASES = ("agent_id", "track_id", "trackid", "id", "vehicle_id", "object_id")
LABEL_CLASS_ALIASES = ("behavior", "behaviour", "label", "class", "style")
LABEL_EPISODE_ALIASES = ("episode_id", "episode", "log_id", "scenario_id", "sequence_id")


class LabelsError(ModelError):
    """A labels file breaks its format; the message names the file, row and field."""


def read_labels(path: str | Path) -> pl.DataFrame:
    """Read a labels file (CSV or Parquet): ``episode_id`` (nullable), ``agent_id``, ``behavior``.

    Columns are found by name, case-insensitively: the id (``agent_id``, ``track_id``, ``id``…),
    the class (``behavior``, ``behaviour``, ``label``…) and optionally the episode
    (``episode_id``, ``log_id``…). Classes are ``aggressive`` or ``conservative`` in any case.

    Raises:
        LabelsError: unreadable file, missing column, empty or unknown value, duplicate agent.
    """
    path = Path(path)
    if not path.exists():
        raise LabelsError(f"{path}: no such file")
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            raw = pl.read_parquet(path)
        else:
            raw = pl.read_csv(path, infer_schema_length=0)  # every column as text
    except (pl.exceptions.PolarsError, OSError, UnicodeDecodeError) as exc:
        first = str(exc).strip().splitlines()
        raise LabelsError(f"{path}: cannot read labels: {first[0] if first else exc}") from None
    return validate_labels(raw, source=str(path))


def _find(columns: Sequence[str], aliases: Sequence[str]) -> str | None:
    lower = {c.lower().strip(): c for c in columns}
    for alias in aliases:
        if alias in lower:
            return lower[alias]
    return None


def validate_labels(raw: pl.DataFrame, source: str = "labels") -> pl.DataFrame:
    """Normalise a labels table (see ``read_labels``).

    Raises:
        LabelsError: see ``read_labels``.
    """
    id_col = _find(raw.columns, LABEL_ID_ALIASES)
    cls_col = _find(raw.columns, LABEL_CLASS_ALIASES)
    ep_col = _find(raw.columns, LABEL_EPISODE_ALIASES)
    if id_col is None:
        raise LabelsError(f"{source}: no agent id column (one of {list(LABEL_ID_ALIASES)})")
    if cls_col is None:
        raise LabelsError(f"{source}: no behaviour column (one of {list(LABEL_CLASS_ALIASES)})")
    if raw.height == 0:
        raise LabelsError(f"{source}: no labels")
    df = raw.select(
        (pl.col(ep_col).cast(pl.String) if ep_col else pl.lit(None, dtype=pl.String)).alias(
            "episode_id"
        ),
        pl.col(id_col).cast(pl.String).str.strip_chars().alias("agent_id"),
        pl.col(cls_col).cast(pl.String).str.strip_chars().str.to_lowercase().alias("behavior"),
    ).with_row_index("_row")
    for col, name in (("agent_id", id_col), ("behavior", cls_col)):
        empty = df.filter(pl.col(col).is_null() | (pl.col(col) == ""))
        if empty.height:
            raise LabelsError(f"{source}: row {empty['_row'][0]}: field {name!r} is empty")
    bad = df.filter(~pl.col("behavior").is_in(list(BEHAVIOURS)))
    if bad.height:
        raise LabelsError(
            f"{source}: row {bad['_row'][0]}: field {cls_col!r}: unknown behaviour "
            f"{bad['behavior'][0]!r} (expected one of {list(BEHAVIOURS)})"
        )
    dup = df.filter(pl.struct("episode_id", "agent_id").is_duplicated())
    if dup.height:
        raise LabelsError(
            f"{source}: row {dup['_row'][0]}: field {id_col!r}: agent "
            f"{dup['agent_id'][0]!r} is labelled more than once"
        )
    return df.drop("_row")


def join_labels(keys: pl.DataFrame, labels: pl.DataFrame) -> pl.DataFrame:
    """Attach each agent's behaviour to ``keys`` (episode_id, agent_id), keeping key order.

    Joined on ``agent_id`` and also on ``episode_id`` when the labels carry one. Agents without
    a label are dropped (they are not part of the evaluation).

    Returns:
        ``episode_id, agent_id, behavior, _pos`` (``_pos``: the row in ``keys``).

    Raises:
        LabelsError: no labelled agent is in the tracks, or an id matches several episodes.
    """
    k = keys.select(
        pl.col("episode_id").cast(pl.String), pl.col("agent_id").cast(pl.String)
    ).with_row_index("_pos")
    has_episode = labels["episode_id"].is_not_null().all()
    if has_episode:
        joined = k.join(labels, on=["episode_id", "agent_id"], how="inner")
    else:
        joined = k.join(labels.drop("episode_id"), on="agent_id", how="inner")
        multi = joined.filter(pl.col("agent_id").is_duplicated())
        if multi.height:
            raise LabelsError(
                f"agent id {multi['agent_id'][0]!r} occurs in several episodes; "
                "give the labels an episode_id column"
            )
    if joined.height == 0:
        raise LabelsError("no labelled agent is in the tracks (check agent and episode ids)")
    return joined.sort("_pos").select("episode_id", "agent_id", "behavior", "_pos")
