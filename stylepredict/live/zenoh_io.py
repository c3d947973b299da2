"""ROS 2 over Zenoh (the transport of rmw_zenoh): a tracked-objects subscriber and a
behaviour publisher.

rmw_zenoh's data keys are ``<domain_id>/<topic>/<type_name>/<type_hash>`` (for example
``0/perception/objects/stylepredict_msgs::msg::dds_::TrackedAgentArray_/RIHS01_…``), so the
subscriber listens on ``<domain>/<topic>/**`` and reads the type from the key when ``--type``
is not given. Payloads are CDR, decoded by the project's schema-driven decoder
(``stylepredict.ingest.cdr.RosTypes``) and turned into observations by the same adapters
``ingest`` uses (``ObjectArray``, ``Detection3DArray``, Autoware ``TrackedObjects``, …);
positions are taken as given, in one fixed frame. The frame time is the header stamp (the
receive time where the header has none), the frame number ``round(t · rate)``.

**Network.** Peer mode, multicast and gossip scouting off, listening on 127.0.0.1 only; the
session connects to ``endpoint`` (a router or a peer). Sessions are always closed (a declared
subscriber otherwise keeps the interpreter from exiting).
"""

from __future__ import annotations

import queue
import time
from pathlib import Path
from typing import Any

import numpy as np

from stylepredict.live.frames import Frame, LiveError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"  # the rmw_zenoh router's default port, on loopback
DEFAULT_DOMAIN = 0
QUEUE_SIZE = 10_000  # messages waiting for the engine before the oldest are refused
TRACKED_AGENT_ARRAY = "stylepredict_msgs/msg/TrackedAgentArray"


def zenoh_config(connect: str | None = DEFAULT_ENDPOINT, listen: str | None = None) -> Any:
    """A loopback-only peer configuration.

    Args:
        connect: endpoint to connect to (None: none).
        listen: endpoint to listen on (default ``tcp/127.0.0.1:0``, a free loopback port).
    """
    import json

    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps([listen or "tcp/127.0.0.1:0"]))
    c.insert_json5("connect/endpoints", json.dumps([connect] if connect else []))
    return c


def ros_key(topic: str, domain: int = DEFAULT_DOMAIN) -> str:
    """The key expression matching every message of a ROS topic (``0/a/b/**``)."""
    name = topic.strip("/")
    if not name:
        raise LiveError(f"--zenoh {topic!r}: a topic name is needed")
    return f"{domain}/{name}/**"


def type_from_key(key: str, topic: str) -> str | None:
    """The ROS type named in an rmw_zenoh key (``pkg::msg::dds_::Type_`` → ``pkg/msg/Type``)."""
    parts = key.split("/")
    depth = len(topic.strip("/").split("/"))
    if len(parts) < depth + 2:
        return None
    dds = parts[depth + 1].split("::")
    if len(dds) == 4 and dds[2] == "dds_":
        return f"{dds[0]}/{dds[1]}/{dds[3].removesuffix('_')}"
    return None


class MessageDecoder:
    """CDR payload → ``Frame`` for one ROS type.

    Args:
        type_name: ``pkg/msg/Type`` (None: read from the first key).
        msgdef: the type's full definition text (dependencies in ``MSG:`` sections); the
            project's own ``TrackedAgentArray`` needs none.
        rate: the frame rate [Hz] of the frame numbers.

    Raises:
        LiveError: no adapter for the type, or no definition for it.
    """

    def __init__(self, type_name: str | None, msgdef: str | None, rate: float) -> None:
        self.type_name = type_name
        self.msgdef = msgdef
        self.rate = rate
        self._types: Any = None
        self._adapt: Any = None
        if type_name is not None:
            self._prepare(type_name)

    def _prepare(self, type_name: str) -> None:
        from stylepredict.ingest.adapters import find_adapter
        from stylepredict.ingest.cdr import RosTypes, normalise_type_name
        from stylepredict.live.messages import tracked_agent_array_schema

        name = normalise_type_name(type_name)
        adapter = find_adapter(name)
        if adapter is None:
            raise LiveError(f"--type {type_name}: no adapter reads this type (see docs/INGEST.md)")
        text = self.msgdef
        if text is None:
            if name != TRACKED_AGENT_ARRAY:
                raise LiveError(f"--type {type_name}: give its definition with --msgdef FILE")
            text = tracked_agent_array_schema()
        try:
            self._types = RosTypes(name, text)
        except ValueError as exc:
            raise LiveError(f"--msgdef: {exc}") from exc
        self.type_name = name
        self._adapt = adapter.fn

    def decode(self, key: str, topic: str, payload: bytes, index: int) -> Frame:
        """One message as a frame.

        Raises:
            LiveError: the payload does not fit the type (naming key, message and field).
        """
        from stylepredict.ingest.adapters import FieldMissing
        from stylepredict.ingest.observations import Observations

        where = f"zenoh {key}: message {index}"
        if self._types is None:
            found = type_from_key(key, topic)
            if found is None:
                raise LiveError(f"{where}: no type in the key; give --type")
            self._prepare(found)
        try:
            msg = self._types.decode_cdr(payload)
            obs = Observations()
            self._adapt(msg, obs, index)
        except ValueError as exc:
            raise LiveError(f"{where}: {exc}") from exc
        except FieldMissing as exc:
            raise LiveError(f"{where}: field {exc}") from exc
        stamp = obs.stamp_ns[0] if len(obs) and obs.stamp_ns[0] is not None else time.time_ns()
        t = stamp / 1e9
        return Frame(
            frame=round(t * self.rate), t=t, agent_id=[str(a) for a in obs.agent_id],
            x=np.asarray(obs.x, dtype=np.float64), y=np.asarray(obs.y, dtype=np.float64),
            vx=np.asarray(obs.vx, dtype=np.float64), vy=np.asarray(obs.vy, dtype=np.float64),
            episode_id=topic.strip("/"), source=where,
        )  # fmt: skip


class ZenohInput:
    """Subscribe to a ROS topic over Zenoh; ``get`` hands out ``(key, payload, arrival)``.

    Args:
        topic: the ROS topic.
        endpoint: the Zenoh endpoint to connect to.
        domain: the ROS domain id.

    Raises:
        LiveError: the session cannot be opened.
    """

    def __init__(
        self, topic: str, endpoint: str = DEFAULT_ENDPOINT, domain: int = DEFAULT_DOMAIN
    ) -> None:
        import zenoh

        self.topic = topic
        self.key = ros_key(topic, domain)
        self.queue: queue.Queue[tuple[str, bytes, float]] = queue.Queue(QUEUE_SIZE)
        self.overflow = 0
        self.session: Any = None
        try:
            self.session = zenoh.open(zenoh_config(endpoint))
        except Exception as exc:  # zenoh.ZError and config errors
            raise LiveError(f"--zenoh-endpoint {endpoint}: {exc}") from exc
        self.subscriber = self.session.declare_subscriber(self.key, self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        arrival = time.perf_counter()
        try:
            self.queue.put_nowait((str(sample.key_expr), sample.payload.to_bytes(), arrival))
        except queue.Full:
            self.overflow += 1

    def get(self, timeout: float) -> tuple[str, bytes, float] | None:
        """The next message, or None after ``timeout`` seconds."""
        try:
            return self.queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def close(self) -> None:
        """Undeclare and close the session (idempotent)."""
        if self.session is not None:
            self.subscriber.undeclare()
            self.session.close()
            self.session = None


class ZenohPublisher:
    """Publish each frame's ``BehaviorArray`` (CDR) on a key expression.

    Args:
        key: the key expression (no leading or trailing ``/``).
        endpoint: the Zenoh endpoint to connect to (None: only listen on loopback).
        session: an open session to reuse (then ``close`` leaves it open).
    """

    def __init__(self, key: str, endpoint: str | None = DEFAULT_ENDPOINT, session: Any = None):
        import zenoh

        key = key.strip("/")
        if not key:
            raise LiveError("--zenoh-publish: a key expression is needed")
        self._own = session is None
        try:
            self.session = session if session is not None else zenoh.open(zenoh_config(endpoint))
        except Exception as exc:
            raise LiveError(f"--zenoh-endpoint {endpoint}: {exc}") from exc
        self.publisher = self.session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.sent = 0

    def put(self, payload: bytes) -> None:
        """Publish one message."""
        self.publisher.put(payload)
        self.sent += 1

    def close(self) -> None:
        """Undeclare (and close the session if this publisher opened it)."""
        if self.publisher is not None:
            self.publisher.undeclare()
            self.publisher = None
            if self._own:
                self.session.close()


def read_msgdef(path: str | Path | None) -> str | None:
    """The text of a message definition file (None: none given).

    Raises:
        LiveError: the file cannot be read.
    """
    if path is None:
        return None
    try:
        return Path(path).read_text()
    except OSError as exc:
        raise LiveError(f"--msgdef {path}: {exc.strerror or exc}") from exc
