"""The paper's detector, kept as the reference: the argmax of each style's SLE (SPEC §5).

For every agent and style the engine's per-frame style likelihood SLE(t) is computed from the
centrality polynomials; the event is at its argmax t_SLE over the agent's track (the first on
ties), with ``score`` = SLE_max. A lane change is read from the sudden-lane-change SLE, so the
``lane_change`` and ``sudden_lane_change`` rows coincide. An agent whose SLE is zero all along
gets no event of that style.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import polars as pl

from stylepredict.detection.schema import (
    LANE_CHANGE,
    OVERSPEEDING,
    OVERTAKING,
    SUDDEN_LANE_CHANGE,
    WEAVING,
)

#: Which SLE column gives each style.
PAPER_SLE: dict[str, str] = {
    LANE_CHANGE: "sle_sudden_lane_change",
    SUDDEN_LANE_CHANGE: "sle_sudden_lane_change",
    OVERTAKING: "sle_overtaking",
    WEAVING: "sle_weaving",
    OVERSPEEDING: "sle_overspeeding",
}


def paper_events(
    tracks: pl.DataFrame, radius: float, detector: str = "paper", **engine: Any
) -> list[dict[str, Any]]:
    """One event per agent and style at the argmax of its SLE.

    Args:
        tracks: a tracks table.
        radius: the graph radius r [m].
        detector: the name written in the ``detector`` column.
        **engine: further ``EngineParams`` fields (window, degree, alpha …).

    Returns:
        Row dicts of the events schema.

    Raises:
        ConfigError: bad engine parameters.
        TracksError: a table that breaks the tracks schema.
    """
    from stylepredict.engine.features import EngineParams, run_engine

    params = EngineParams(radius=radius, **engine)
    out: list[dict[str, Any]] = []
    for episode in tracks.partition_by("episode_id", maintain_order=True):
        styles = run_engine(episode, params).styles
        for (ep, ag), part in styles.group_by(["episode_id", "agent_id"], maintain_order=True):
            t = part["t"].to_numpy()
            for style, column in PAPER_SLE.items():
                sle = part[column].to_numpy()
                if sle.size == 0 or not np.nanmax(sle) > 0:
                    continue
                k = int(np.nanargmax(sle))
                out.append(
                    {
                        "episode_id": str(ep),
                        "agent_id": str(ag),
                        "style": style,
                        "t": float(t[k]),
                        "t_start": float(t[0]),
                        "t_end": float(t[-1]),
                        "score": float(sle[k]),
                        "direction": None,
                        "detector": detector,
                    }
                )
    return out


def paper_window_events(
    tracks: pl.DataFrame,
    references: pl.DataFrame,
    radius: float,
    pad_s: float = 2.0,
    style: str = LANE_CHANGE,
    detector: str = "paper-window",
    **engine: Any,
) -> list[dict[str, Any]]:
    """The paper's detector as the TDE protocol scores it: the SLE argmax inside each window.

    Unlike ``paper_events`` (one argmax over the whole track), this looks only inside every
    reference event's window ``[t_start − pad_s, t_end + pad_s]``, so it always fires there; it
    is the figure the chance references (a random frame in the same window) compare to.

    Args:
        tracks: a tracks table.
        references: reference events (``stylepredict.detection.scoring.REFERENCE_SCHEMA``).
        radius: the graph radius r [m].
        pad_s: window padding [s].
        style: the style whose SLE is read and written.
        detector: the name written in the ``detector`` column.
        **engine: further ``EngineParams`` fields.

    Returns:
        Row dicts of the events schema, one per reference event with SLE in its window.
    """
    from stylepredict.engine.features import EngineParams, run_engine

    refs = references.filter(pl.col("style") == style)
    keys = refs.select("episode_id", "agent_id").unique()
    if refs.height == 0:
        return []
    wanted = tracks.join(keys, on="episode_id", how="semi")
    params = EngineParams(radius=radius, **engine)
    series = [
        run_engine(ep, params).styles
        for ep in wanted.partition_by("episode_id", maintain_order=True)
    ]
    styles = pl.concat(series) if series else pl.DataFrame()
    column = PAPER_SLE[style]
    out: list[dict[str, Any]] = []
    for ep, ag, t0, t1 in refs.select("episode_id", "agent_id", "t_start", "t_end").iter_rows():
        part = styles.filter(
            (pl.col("episode_id") == ep)
            & (pl.col("agent_id") == ag)
            & pl.col("t").is_between(t0 - pad_s, t1 + pad_s)
        )
        sle = part[column].to_numpy() if part.height else np.zeros(0)
        if sle.size == 0 or not np.nanmax(sle) > 0:
            continue
        k = int(np.nanargmax(sle))
        out.append(
            {
                "episode_id": ep,
                "agent_id": ag,
                "style": style,
                "t": float(part["t"][k]),
                "t_start": t0 - pad_s,
                "t_end": t1 + pad_s,
                "score": float(sle[k]),
                "direction": None,
                "detector": detector,
            }
        )
    return out
