"""Per-agent style features from detected events: counts, rates per minute, intensities.

For every agent of the tracks and every style: ``<style>_count`` (events), ``<style>_per_min``
(events per minute of the agent's observed time, comparable across track lengths — a count grows
with how long an agent is observed, a rate does not), ``<style>_score_mean`` and
``<style>_score_max`` (the events' intensity, 0 without events).
"""

from __future__ import annotations

import polars as pl

from stylepredict.detection.schema import EVENT_STYLES, check_events

SECONDS_PER_MINUTE = 60.0


def event_feature_columns(styles: tuple[str, ...] = EVENT_STYLES) -> list[str]:
    """The feature column names ``event_features`` returns, in order."""
    return [
        f"{s}_{kind}" for s in styles for kind in ("count", "per_min", "score_mean", "score_max")
    ]


def event_features(
    events: pl.DataFrame, tracks: pl.DataFrame, styles: tuple[str, ...] = EVENT_STYLES
) -> pl.DataFrame:
    """One row per (episode, agent) of ``tracks`` with the event features of every style.

    Args:
        events: an events table.
        tracks: the tracks the events came from (every agent gets a row, with or without events).
        styles: the styles to summarise.

    Returns:
        ``episode_id, agent_id, observed_s`` and ``event_feature_columns(styles)``.

    Raises:
        ConfigError: ``events`` is not an events table.
    """
    events = check_events(events)
    agents = tracks.group_by("episode_id", "agent_id", maintain_order=True).agg(
        (
            pl.col("t").max() - pl.col("t").min() + (pl.col("t").diff().median().fill_null(0.0))
        ).alias("observed_s")
    )
    out = agents
    for style in styles:
        per = (
            events.filter(pl.col("style") == style)
            .group_by("episode_id", "agent_id")
            .agg(
                pl.len().cast(pl.Int64).alias(f"{style}_count"),
                pl.col("score").mean().alias(f"{style}_score_mean"),
                pl.col("score").max().alias(f"{style}_score_max"),
            )
        )
        out = out.join(per, on=["episode_id", "agent_id"], how="left").with_columns(
            pl.col(f"{style}_count").fill_null(0),
            pl.col(f"{style}_score_mean").fill_null(0.0),
            pl.col(f"{style}_score_max").fill_null(0.0),
        )
        out = out.with_columns(
            (
                pl.col(f"{style}_count")
                / pl.max_horizontal(pl.col("observed_s"), pl.lit(1e-9))
                * SECONDS_PER_MINUTE
            ).alias(f"{style}_per_min")
        )
    return out.select("episode_id", "agent_id", "observed_s", *event_feature_columns(styles))
