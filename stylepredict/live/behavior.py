"""What the live engine returns per agent and frame, and the detector interface.

A detector sees each frame once (``FrameView``: the agents, their graph, centrality and
fitted polynomials) and returns the events it decides at that frame, which may belong to an
earlier moment (``Event.t``) or, when agents are forgotten, to agents no longer in the frame;
it keeps whatever state it needs per agent and drops it in ``forget``; ``finish`` decides what
is still open when the stream ends. Detectors run in the order given to the session.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from stylepredict.engine.styles import STYLES


@dataclass(frozen=True)
class Event:
    """One detected event.

    Attributes:
        agent_id: the agent.
        style: ``lane_change``, ``overtaking``, … (the detector's vocabulary).
        t: the time [s] the event is placed at (may be before the frame that fired it).
        t_fired: the frame time [s] at which the detector knew it.
        score: the detector's strength (its units are the detector's).
        direction: ``left``/``right`` where it applies, else "".
        detector: the detector's name.
        t_start, t_end: the span the detector attributes to the event [s] (NaN if none).
        other_agent_id: the other agent of a pairwise event (the overtaken one), else "".
        episode_id: the episode the event belongs to (set by the session).
    """

    agent_id: str
    style: str
    t: float
    t_fired: float
    score: float
    direction: str
    detector: str
    t_start: float = float("nan")
    t_end: float = float("nan")
    other_agent_id: str = ""
    episode_id: str = ""


@dataclass
class AgentBehavior:
    """One agent at one frame: centrality, fitted polynomials, causal SLE/SIE and events.

    ``sle``/``sie`` hold every style of ``stylepredict.engine.styles.STYLES``; ``sle_max`` and
    ``t_sle`` are the running maximum of each SLE over the agent's time in view and when it
    was reached (the paper's SLE_max and t_SLE, causal). ``p_aggressive`` and
    ``dominant_style`` come from the causal running-SLE rule (``stylepredict.live.rule``).
    """

    episode_id: str
    agent_id: str
    frame: int
    t: float
    x: float
    y: float
    closeness: float
    degree: float
    closeness_fit: float
    closeness_d1: float
    closeness_d2: float
    degree_fit: float
    degree_d1: float
    degree_d2: float
    sle: dict[str, float]
    sie: dict[str, float]
    sle_max: dict[str, float]
    t_sle: dict[str, float]
    p_aggressive: float = float("nan")
    dominant_style: str = ""
    events: list[Event] = field(default_factory=list)

    @property
    def behavior(self) -> str:
        """``aggressive`` / ``conservative`` from ``p_aggressive`` ("" when unknown)."""
        if not np.isfinite(self.p_aggressive):
            return ""
        return "aggressive" if self.p_aggressive >= 0.5 else "conservative"


@dataclass
class FrameView:
    """What detectors see of one frame (arrays in the frame's agent order).

    Attributes:
        t: time [s]; frame: frame number; rate: frame rate [Hz].
        agent_id: ids; x, y [m]; vx, vy [m/s] (filled: never NaN).
        closeness, degree: ζ_c, ζ_d.
        fits: (n, 6) ``closeness_fit, _d1, _d2, degree_fit, _d1, _d2``.
        run: frames of each agent's current contiguous run (1 at its first frame).
        edges_i, edges_j: the frame's graph as index pairs (i < j).
        episode_id: the episode.
    """

    t: float
    frame: int
    rate: float
    agent_id: list[str]
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    closeness: np.ndarray
    degree: np.ndarray
    fits: np.ndarray
    run: np.ndarray
    edges_i: np.ndarray
    edges_j: np.ndarray
    episode_id: str = ""


class Detector(Protocol):
    """A causal detector the session runs on every frame."""

    name: str

    def update(self, view: FrameView) -> list[Event]:
        """The events that fire at this frame."""
        ...

    def forget(self, agent_ids: list[str]) -> list[Event]:
        """Drop the state of agents gone from view; return the events this decides."""
        ...

    def finish(self) -> list[Event]:
        """The stream ends (or is reset): return the events still undecided."""
        ...

    def reset(self) -> None:
        """Drop all state (time went backwards, a new episode)."""
        ...


def empty_styles() -> dict[str, float]:
    """A zero for every style."""
    return dict.fromkeys(STYLES, 0.0)
