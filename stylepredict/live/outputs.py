"""Live outputs: a Foxglove WebSocket server, an MCAP recording and a Zenoh publisher.

``FoxgloveOutput`` logs every frame on four channels of its own ``foxglove.Context`` (topics in
``live.messages``): the WebSocket server (``foxglove-sdk``, 127.0.0.1 unless told otherwise)
sends them to every subscribed client and ``record`` writes the same channels to an MCAP file.
The server's per-client backlog is sized for the frames of ``backlog_s`` seconds, so a client
that reads a little late loses nothing (the SDK drops silently past its backlog). A client may
connect, subscribe, disconnect and reconnect at any time; the server keeps running.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from stylepredict.live.behavior import AgentBehavior, Event
from stylepredict.live.frames import Frame, LiveError
from stylepredict.live.messages import (
    AGENTS_TOPIC,
    BEHAVIOR_ARRAY,
    BEHAVIOR_TOPIC,
    EVENTS_SCHEMA,
    EVENTS_TOPIC,
    SCENE_TOPIC,
    TRACKED_AGENT_ARRAY,
    Encoders,
    behavior_array_schema,
    events_json,
    tracked_agent_array_schema,
)

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
DEFAULT_BACKLOG = 40_000  # messages per client: four per frame, 10,000 frames
VEHICLE_SIZE = (4.5, 1.8, 1.5)  # [m] cube drawn per agent
COLOURS = {"aggressive": (0.84, 0.15, 0.16), "conservative": (0.12, 0.47, 0.71), "": (0.6,) * 3}
ALPHA_STEPS = 20  # opacity levels of the cubes (colours are built once per level)
SCENE_LIFETIME_S = 0.5  # [s] an entity not refreshed disappears (an agent gone from view)


def _listener_class() -> Any:
    import foxglove

    class Listener(foxglove.websocket.ServerListener):
        """Counts subscriptions (clients come and go; nothing here can stop the server)."""

        def __init__(self) -> None:
            self.lock = threading.Lock()
            self.subscriptions: dict[tuple[int, str], int] = {}
            self.subscribed_ever = 0

        def on_subscribe(self, client: Any, channel: Any) -> None:
            with self.lock:
                self.subscriptions[(client.id, channel.topic)] = 1
                self.subscribed_ever += 1

        def on_unsubscribe(self, client: Any, channel: Any) -> None:
            with self.lock:
                self.subscriptions.pop((client.id, channel.topic), None)

    return Listener


class FoxgloveOutput:
    """The Foxglove server (and optional MCAP recording) of a live run.

    Args:
        host: address to bind (127.0.0.1 by default: nothing listens beyond this machine).
        port: TCP port; 0 picks a free one (``self.port`` tells which).
        serve: start the WebSocket server (False: only record).
        record: an MCAP file to write the same topics to.
        frame_id: the fixed frame of the positions.
        backlog: messages buffered per client.

    Raises:
        LiveError: the port is taken or the file cannot be written.
    """

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        serve: bool = True,
        record: str | Path | None = None,
        frame_id: str = "map",
        backlog: int = DEFAULT_BACKLOG,
    ) -> None:
        import foxglove
        from foxglove.channels import SceneUpdateChannel

        self._fg = foxglove
        self.context = foxglove.Context()
        self.frame_id = frame_id
        self.encoders = Encoders(frame_id)
        self.behavior = foxglove.Channel(
            BEHAVIOR_TOPIC, message_encoding="cdr", context=self.context,
            schema=foxglove.Schema(
                name=BEHAVIOR_ARRAY, encoding="ros2msg", data=behavior_array_schema().encode()
            ),
        )  # fmt: skip
        self.agents = foxglove.Channel(
            AGENTS_TOPIC, message_encoding="cdr", context=self.context,
            schema=foxglove.Schema(
                name=TRACKED_AGENT_ARRAY, encoding="ros2msg",
                data=tracked_agent_array_schema().encode(),
            ),
        )  # fmt: skip
        self.events = foxglove.Channel(EVENTS_TOPIC, schema=EVENTS_SCHEMA, context=self.context)
        self.scene = SceneUpdateChannel(SCENE_TOPIC, context=self.context)
        self.listener = _listener_class()()
        self.server: Any = None
        self.mcap: Any = None
        if record is not None:
            try:
                self.mcap = foxglove.open_mcap(record, allow_overwrite=True, context=self.context)
            except Exception as exc:
                raise LiveError(f"--record {record}: {' '.join(str(exc).split())}") from exc
        if serve:
            try:
                self.server = foxglove.start_server(
                    name="stylepredict live", host=host, port=port, context=self.context,
                    server_listener=self.listener, message_backlog_size=backlog,
                )  # fmt: skip
            except RuntimeError as exc:
                self.close()
                raise LiveError(f"cannot serve on {host}:{port}: {exc}") from exc
        self.messages = 0
        m = foxglove.messages
        self._constants = (
            m.Duration.from_secs(SCENE_LIFETIME_S),
            m.Vector3(x=VEHICLE_SIZE[0], y=VEHICLE_SIZE[1], z=VEHICLE_SIZE[2]),
            m.Color(r=1.0, g=1.0, b=1.0, a=1.0),
        )
        self._colours: dict[tuple[str, int], Any] = {}

    @property
    def port(self) -> int | None:
        """The bound port (None without a server)."""
        return int(self.server.port) if self.server is not None else None

    def publish(
        self,
        frame: Frame,
        behaviors: Sequence[AgentBehavior],
        stamp_ns: int,
        events: Sequence[Event] | None = None,
    ) -> None:
        """Log one frame on every channel.

        Args:
            frame: the input frame.
            behaviors: the session's result for it.
            stamp_ns: the messages' time stamp [ns].
            events: every event decided at this frame (``Session.last_events``, which holds
                those of agents no longer in view too); default: the behaviours' events.
        """
        self.agents.log(self.encoders.agents(frame, stamp_ns), log_time=stamp_ns)
        self.behavior.log(
            self.encoders.behavior(behaviors, frame.episode_id, stamp_ns), log_time=stamp_ns
        )
        if events is None:
            events = [e for b in behaviors for e in b.events]
        self.events.log(events_json(events, frame.t), log_time=stamp_ns)
        self.scene.log(self.scene_update(behaviors, stamp_ns), log_time=stamp_ns)
        self.messages += 4

    def publish_events(self, events: Sequence[Event], t: float, stamp_ns: int) -> None:
        """Log events decided without a frame (the end of the stream) on the events topic."""
        self.events.log(events_json(events, t), log_time=stamp_ns)
        self.messages += 1

    def scene_update(self, behaviors: Sequence[AgentBehavior], stamp_ns: int) -> Any:
        """A cube and a label per agent, coloured by the predicted class (opacity: its
        probability, in steps of ``1 / ALPHA_STEPS``)."""
        m = self._fg.messages
        stamp = m.Timestamp(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        life, size, white = self._constants
        half_height = VEHICLE_SIZE[2] / 2
        label_height = VEHICLE_SIZE[2] + 1.0
        entities = []
        for b in behaviors:
            p = b.p_aggressive if math.isfinite(b.p_aggressive) else 0.5
            kind = b.behavior
            sure = p if kind == "aggressive" else 1.0 - p
            colour = self._colour(kind, round(sure * ALPHA_STEPS))
            text = f"{b.agent_id} {kind[:4]} {p:.2f} {b.dominant_style}"
            if b.events:
                text += " " + " ".join(e.style for e in b.events)
            entities.append(
                m.SceneEntity(
                    timestamp=stamp, frame_id=self.frame_id, id=b.agent_id, lifetime=life,
                    cubes=[m.CubePrimitive(
                        pose=m.Pose(position=m.Vector3(x=b.x, y=b.y, z=half_height)),
                        size=size, color=colour,
                    )],
                    texts=[m.TextPrimitive(
                        pose=m.Pose(position=m.Vector3(x=b.x, y=b.y, z=label_height)),
                        billboard=True, font_size=14.0, scale_invariant=True, color=white,
                        text=text,
                    )],
                )
            )  # fmt: skip
        return m.SceneUpdate(entities=entities)

    def _colour(self, kind: str, step: int) -> Any:
        key = (kind, step)
        colour = self._colours.get(key)
        if colour is None:
            r, g, b = COLOURS[kind]
            alpha = 0.35 + 0.65 * step / ALPHA_STEPS
            colour = self._fg.messages.Color(r=r, g=g, b=b, a=alpha)
            self._colours[key] = colour
        return colour

    def close(self) -> None:
        """Stop the server and finish the recording (idempotent)."""
        if self.server is not None:
            self.server.stop()
            self.server = None
        if self.mcap is not None:
            self.mcap.close()
            self.mcap = None
