"""Overspeeding: stretches driven well above a speed reference.

With a posted limit (``speed_limit``, m/s) the reference is that limit. Without one (no map),
the reference is the local flow: the mean speed of the agent's same-direction graph neighbours,
and a frame is over when the agent's speed exceeds it by both ``flow_factor`` and
``flow_margin`` (a car cruising 10 % above a slow queue is not overspeeding). Stretches shorter
than ``min_duration_s`` are dropped. ``t`` is the onset, ``score`` the largest excess [m/s].
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from stylepredict.detection.schema import OVERSPEEDING
from stylepredict.detection.signals import Signals
from stylepredict.errors import ConfigError

DEFAULT_FLOW_FACTOR = 1.3  # [-] speed over the flow's mean by this factor …
DEFAULT_FLOW_MARGIN = 4.0  # [m/s] … and by this much
DEFAULT_MIN_DURATION_S = 2.0  # [s] shortest stretch that counts


@dataclass(frozen=True)
class OverspeedingParams:
    """Parameters of the overspeeding decision (see the module docstring)."""

    speed_limit: float | None = None
    flow_factor: float = DEFAULT_FLOW_FACTOR
    flow_margin: float = DEFAULT_FLOW_MARGIN
    min_duration_s: float = DEFAULT_MIN_DURATION_S

    def validate(self) -> OverspeedingParams:
        """Check the parameters.

        Returns:
            self.

        Raises:
            ConfigError: a parameter out of range.
        """
        if self.speed_limit is not None and not 0 < self.speed_limit < float("inf"):
            raise ConfigError(f"speed_limit must be > 0 m/s and finite, got {self.speed_limit}")
        if self.flow_factor < 1 or self.flow_margin < 0 or self.min_duration_s < 0:
            raise ConfigError("overspeeding needs flow_factor ≥ 1, flow_margin, min_duration_s ≥ 0")
        return self


def overspeeding_events(
    signals: Signals, params: OverspeedingParams | None = None, detector: str = "kinematic"
) -> list[dict[str, Any]]:
    """Overspeeding stretches as event rows.

    Args:
        signals: the per-frame signals.
        params: the decision parameters.
        detector: the name written in the ``detector`` column.

    Returns:
        Row dicts of the events schema (style ``overspeeding``).
    """
    p = (params or OverspeedingParams()).validate()
    f = signals.flow
    n = len(f.x)
    if n == 0:
        return []
    v = f.speed
    if p.speed_limit is not None:
        excess = v - p.speed_limit
        over = excess > 0
    else:
        ref = f.flow_speed
        with np.errstate(invalid="ignore"):
            over = (v > ref * p.flow_factor) & (v > ref + p.flow_margin)
        excess = np.where(np.isfinite(ref), v - ref, 0.0)
    table = signals.table
    t = table["t"].to_numpy()
    episodes, agents = signals.flow.episodes, signals.flow.agents
    padded = np.concatenate([[False], over, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    out: list[dict[str, Any]] = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        # split a stretch where it crosses a run boundary
        cuts = [a, *[int(c) for c in np.unique(f.run_start[a:b]) if c > a], b]
        for s, e in itertools.pairwise(cuts):
            if t[e - 1] - t[s] + f.dt[s] < p.min_duration_s:
                continue
            out.append(
                {
                    "episode_id": episodes[s],
                    "agent_id": agents[s],
                    "style": OVERSPEEDING,
                    "t": float(t[s]),
                    "t_start": float(t[s]),
                    "t_end": float(t[e - 1]),
                    "score": float(np.max(excess[s:e])),
                    "direction": None,
                    "detector": detector,
                }
            )
    return out
