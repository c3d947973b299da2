"""The events table: one row per detected driving event.

| column | type | meaning |
|---|---|---|
| ``episode_id`` | str | the episode |
| ``agent_id`` | str | the agent that performed the event |
| ``style`` | str | one of ``EVENT_STYLES`` |
| ``t`` | f64 | the event's moment [s] on the tracks' ``t`` axis (``on_input_axis``: the input's) |
| ``t_start``, ``t_end`` | f64 | the span the detector attributes to the event [s] |
| ``score`` | f64 | the detector's strength of the event (its unit depends on the detector) |
| ``direction`` | str or null | ``left`` / ``right`` where it applies (lane changes, overtakes) |
| ``detector`` | str | the detector that produced the row |
| ``other_agent_id`` | str or null | the other agent of a pairwise event (the overtaken vehicle) |
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import polars as pl

from stylepredict.errors import ConfigError

LANE_CHANGE = "lane_change"
SUDDEN_LANE_CHANGE = "sudden_lane_change"
OVERTAKING = "overtaking"
WEAVING = "weaving"
OVERSPEEDING = "overspeeding"
#: Every style an events table may hold.
EVENT_STYLES: tuple[str, ...] = (
    LANE_CHANGE,
    SUDDEN_LANE_CHANGE,
    OVERTAKING,
    WEAVING,
    OVERSPEEDING,
)
DIRECTIONS: tuple[str, ...] = ("left", "right")

EVENTS_SCHEMA: dict[str, pl.DataType] = {
    "episode_id": pl.String(),
    "agent_id": pl.String(),
    "style": pl.String(),
    "t": pl.Float64(),
    "t_start": pl.Float64(),
    "t_end": pl.Float64(),
    "score": pl.Float64(),
    "direction": pl.String(),
    "detector": pl.String(),
    "other_agent_id": pl.String(),
}
EVENT_COLUMNS: tuple[str, ...] = tuple(EVENTS_SCHEMA)


def on_input_axis(events: pl.DataFrame, origins: dict[str, float]) -> pl.DataFrame:
    """The events with ``t, t_start, t_end`` on the input's own time axis.

    The tracks table counts each episode from its first frame (SPEC §1); ``origins`` (from
    ``stylepredict.ingest.read_input``) says where that frame lies on the input's clock (a
    CSV's ``t``, a dataset reader's time), and is added back. Episodes without an origin
    start at 0.
    """
    return shift_by_origin(events, origins, ("t", "t_start", "t_end"), +1.0)


def shift_by_origin(
    table: pl.DataFrame, origins: Mapping[str, float], columns: Sequence[str], sign: float
) -> pl.DataFrame:
    """``columns`` plus ``sign`` times each row's episode origin (episodes without one: 0);
    ``+1`` moves times onto the input's axis, ``−1`` onto the tracks'."""
    if not origins or table.height == 0:
        return table
    shift = pl.col("episode_id").replace_strict(dict(origins), default=0.0, return_dtype=pl.Float64)
    return table.with_columns((pl.col(c) + sign * shift).alias(c) for c in columns)


def empty_events() -> pl.DataFrame:
    """An events table with no rows."""
    return pl.DataFrame(schema=EVENTS_SCHEMA)


#: The row order of an events table: ties (one agent, one moment) by style, then as detected.
EVENT_ORDER = ("episode_id", "agent_id", "t", "style")


def events_frame(rows: Sequence[dict[str, Any]]) -> pl.DataFrame:
    """Build an events table from row dicts (missing optional columns become null).

    Args:
        rows: one dict per event with at least the non-null columns of ``EVENTS_SCHEMA``.

    Returns:
        The table, in ``EVENTS_SCHEMA`` column order and types, sorted by ``EVENT_ORDER``.
    """
    if not rows:
        return empty_events()
    filled = [{c: row.get(c) for c in EVENT_COLUMNS} for row in rows]
    return pl.DataFrame(filled, schema=EVENTS_SCHEMA).sort(*EVENT_ORDER, maintain_order=True)


def check_events(events: pl.DataFrame, source: str = "events") -> pl.DataFrame:
    """Check that a table has the events columns and valid styles.

    Args:
        events: a candidate events table.
        source: what to name in the error (a file name).

    Returns:
        The table with its columns cast to ``EVENTS_SCHEMA``.

    Raises:
        ConfigError: a missing column or an unknown style.
    """
    missing = [c for c in EVENT_COLUMNS if c not in events.columns]
    if missing:
        raise ConfigError(f"{source}: not an events table, missing column(s) {', '.join(missing)}")
    out = events.select([pl.col(c).cast(t) for c, t in EVENTS_SCHEMA.items()])
    bad = set(out["style"].unique().to_list()) - set(EVENT_STYLES)
    if bad:
        raise ConfigError(f"{source}: unknown style(s) {', '.join(sorted(map(str, bad)))}")
    return out
