"""Column collectors for decoded observations (one entry per agent per message)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class Observations:
    """Raw observations of one topic (or table), kept as parallel Python lists.

    ``stamp_ns`` None means "use the message's log time"; ``frame_id`` None means "already in
    the episode's fixed frame". ``agent_id`` holds the source's raw ids (converted to strings
    after a type check); NaN velocity means "unknown".
    """

    msg_index: list[int] = field(default_factory=list)
    stamp_ns: list[int | None] = field(default_factory=list)
    agent_id: list[Any] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    vx: list[float] = field(default_factory=list)
    vy: list[float] = field(default_factory=list)
    agent_type: list[str | None] = field(default_factory=list)
    lane: list[int | None] = field(default_factory=list)
    frame_id: list[str | None] = field(default_factory=list)
    log_time_ns: dict[int, int] = field(default_factory=dict)  # msg_index -> log time

    def add(
        self,
        msg_index: int,
        stamp_ns: int | None,
        agent_id: Any,
        x: float,
        y: float,
        vx: float = float("nan"),
        vy: float = float("nan"),
        agent_type: str | None = None,
        lane: int | None = None,
        frame_id: str | None = None,
    ) -> None:
        """Append one observation."""
        self.msg_index.append(msg_index)
        self.stamp_ns.append(stamp_ns)
        self.agent_id.append(agent_id)
        self.x.append(x)
        self.y.append(y)
        self.vx.append(vx)
        self.vy.append(vy)
        self.agent_type.append(agent_type)
        self.lane.append(lane)
        self.frame_id.append(frame_id)

    def __len__(self) -> int:
        return len(self.agent_id)
