"""``agent_type`` values normalised to ``stylepredict.tracks.AGENT_TYPES``.

Case and surrounding space are ignored, plurals are accepted (``Cars`` → ``car``,
``buses`` → ``bus``), a few common synonyms map to their type, and anything else (or an
empty value) becomes ``unknown``; a missing value stays missing.
"""

from __future__ import annotations

import polars as pl

from stylepredict.tracks.schema import AGENT_TYPES

__all__ = ["SYNONYMS", "normalise_agent_types"]

#: Words that name one of ``AGENT_TYPES`` in the datasets and logs the project reads.
SYNONYMS: dict[str, str] = {
    "automobile": "car",
    "vehicle": "car",
    "passenger_car": "car",
    "van": "car",
    "lorry": "truck",
    "trailer": "truck",
    "motorbike": "motorcycle",
    "motorcyclist": "motorcycle",
    "bike": "bicycle",
    "cyclist": "bicycle",
    "person": "pedestrian",
    "pedestrians/bicycle": "pedestrian",
}


def _table() -> dict[str, str]:
    out = {t: t for t in AGENT_TYPES}
    out.update({f"{t}s": t for t in AGENT_TYPES})
    out.update({"buses": "bus", "busses": "bus"})
    out.update(SYNONYMS)
    out.update({f"{k}s": v for k, v in SYNONYMS.items() if not k.endswith("s")})
    return out


_LOOKUP = _table()


def normalise_agent_types(df: pl.DataFrame) -> pl.DataFrame:
    """``df`` with its ``agent_type`` column normalised (unchanged if it has none)."""
    if "agent_type" not in df.columns:
        return df
    col = df["agent_type"].cast(pl.String)
    uniq = col.unique().drop_nulls().to_list()
    mapping = {u: _LOOKUP.get(u.strip().lower(), "unknown") for u in uniq}
    if all(k == v for k, v in mapping.items()):
        return df
    return df.with_columns(col.replace_strict(mapping, default=None).alias("agent_type"))
