"""Weaving: lane changes in quick succession, alternating in direction.

A weaving run is at least ``min_changes`` consecutive lane-change events of one agent whose
directions alternate, each starting within ``window_s`` of the run's first start (the
definition of the simulator's ground truth, ``stylepredict.sim.maneuvers``). The event spans the
first change's start to the last change's end; ``t`` is the middle of the first and last changes'
times and ``score`` the number of changes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from stylepredict.detection.schema import LANE_CHANGE, WEAVING
from stylepredict.errors import ConfigError

DEFAULT_WEAVE_WINDOW_S = 8.0  # [s] the run's changes start within this of its first start
DEFAULT_MIN_CHANGES = 2  # [-] lane changes in a run


@dataclass(frozen=True)
class WeavingParams:
    """Parameters of the weaving decision (see the module docstring)."""

    window_s: float = DEFAULT_WEAVE_WINDOW_S
    min_changes: int = DEFAULT_MIN_CHANGES

    def validate(self) -> WeavingParams:
        """Check the parameters.

        Returns:
            self.

        Raises:
            ConfigError: a parameter out of range.
        """
        if not self.window_s > 0 or self.min_changes < 2:
            raise ConfigError("weaving needs window_s > 0 and min_changes ≥ 2")
        return self


def extends_run(run: list[dict[str, Any]], nxt: dict[str, Any], p: WeavingParams) -> bool:
    """Whether lane change ``nxt`` continues the weaving ``run``: the other direction than the
    run's last change, starting within ``window_s`` of the run's first start."""
    return bool(
        nxt["direction"] != run[-1]["direction"]
        and nxt["t_start"] - run[0]["t_start"] <= p.window_s
    )


def weaving_event(run: list[dict[str, Any]]) -> dict[str, Any]:
    """The ``weaving`` event row of a run of lane-change rows (see the module docstring)."""
    return {
        "episode_id": run[0]["episode_id"],
        "agent_id": run[0]["agent_id"],
        "style": WEAVING,
        "t": 0.5 * (run[0]["t"] + run[-1]["t"]),
        "t_start": run[0]["t_start"],
        "t_end": run[-1]["t_end"],
        "score": float(len(run)),
        "direction": None,
        "detector": run[0]["detector"],
    }


def weaving_events(
    lane_changes: list[dict[str, Any]], params: WeavingParams | None = None
) -> list[dict[str, Any]]:
    """Weaving runs from lane-change event rows.

    Args:
        lane_changes: event rows; only style ``lane_change`` is read.
        params: the decision parameters.

    Returns:
        Row dicts of the events schema (style ``weaving``).
    """
    p = (params or WeavingParams()).validate()
    by_agent: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for row in lane_changes:
        if row["style"] == LANE_CHANGE:
            by_agent.setdefault((row["episode_id"], row["agent_id"]), []).append(row)
    out: list[dict[str, Any]] = []
    for rows in by_agent.values():
        rows.sort(key=lambda r: r["t"])
        k = 0
        while k < len(rows):
            run = [rows[k]]
            for nxt in rows[k + 1 :]:
                if extends_run(run, nxt, p):
                    run.append(nxt)
                else:
                    break
            if len(run) >= p.min_changes:
                out.append(weaving_event(run))
                k += len(run)
            else:
                k += 1
    return out
