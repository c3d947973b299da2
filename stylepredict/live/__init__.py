"""Live behaviour per agent: the causal engine one frame at a time, its inputs and outputs.

``Session(params).push(frame) -> list[AgentBehavior]`` is the embedding API (what a ROS node's
callback calls); ``stylepredict live`` wires it to a log replay or a Zenoh topic and to a
Foxglove WebSocket server, an MCAP recording and a Zenoh publisher (docs/LIVE.md).
"""

from __future__ import annotations

from stylepredict.live.behavior import AgentBehavior, Detector, Event, FrameView
from stylepredict.live.engine import Counters, LiveParams, Session
from stylepredict.live.frames import Frame, LiveError

__all__ = [
    "AgentBehavior",
    "Counters",
    "Detector",
    "Event",
    "Frame",
    "FrameView",
    "LiveError",
    "LiveParams",
    "Session",
]
