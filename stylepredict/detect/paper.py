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

from stylepredict.detect.schema import (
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
    from stylepredict.features import EngineParams, run_engine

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
