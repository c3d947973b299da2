"""The live loop: frames in (a replayed log or a Zenoh topic), behaviour out.

``Runner.handle(frame, arrival)`` pushes one frame through the session and every output and
records the latency from the frame's arrival (its due time in a replay, the receive time of the
Zenoh sample — before decoding) to the moment the last output has it. A frame the session
refuses (malformed) is skipped, counted and named in a one-line warning; the loop goes on.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from stylepredict.live.behavior import AgentBehavior, Event
from stylepredict.live.engine import Session
from stylepredict.live.frames import Frame, LiveError
from stylepredict.live.stats import LatencyStats, rss_mb, stats_dict

MAX_WARNINGS = 20  # one-line warnings printed per kind of fault before they are only counted
IDLE_POLL_S = 0.1  # [s] how often the Zenoh loop looks at its stop conditions


@dataclass
class Runner:
    """One live run's session, outputs and statistics.

    Attributes:
        session: the causal engine.
        foxglove: the Foxglove server/recording (``live.outputs.FoxgloveOutput``) or None.
        zenoh_out: a ``live.zenoh_io.ZenohPublisher`` or None.
        warn: where one-line warnings go.
        stamp_offset_ns: added to ``round(t · 1e9)`` for the outputs' default time stamps.
    """

    session: Session
    foxglove: Any = None
    zenoh_out: Any = None
    warn: Callable[[str], None] = print
    stamp_offset_ns: int = 0
    latency: LatencyStats = field(default_factory=LatencyStats)
    warnings: int = 0
    rss_after_first_minute_mb: float | None = None
    started: float = field(default_factory=time.perf_counter)
    last_stamp_ns: int = 0  # the stamp of the last frame published

    def warn_once(self, text: str) -> None:
        """A one-line warning (the first ``MAX_WARNINGS``; later ones are only counted)."""
        self.warnings += 1
        if self.warnings <= MAX_WARNINGS:
            self.warn(text)

    def handle(
        self, frame: Frame, arrival: float, stamp_ns: int | None = None
    ) -> list[AgentBehavior]:
        """Push one frame and publish the result; [] for a refused or late frame.

        Args:
            frame: the frame.
            arrival: ``time.perf_counter()`` when it arrived (the latency starts there).
            stamp_ns: the outputs' time stamp (default ``stamp_offset_ns + t``).
        """
        try:
            out = self.session.push(frame)
        except LiveError as exc:
            self.warn_once(f"warning: skipped: {exc}")
            return []
        if out:
            stamp = self.stamp_offset_ns + round(frame.t * 1e9) if stamp_ns is None else stamp_ns
            self.last_stamp_ns = stamp
            if self.foxglove is not None:
                self.foxglove.publish(frame, out, stamp, self.session.last_events)
            if self.zenoh_out is not None:
                self.zenoh_out.put(
                    self.foxglove.encoders.behavior(out, frame.episode_id, stamp)
                    if self.foxglove is not None
                    else _encoders().behavior(out, frame.episode_id, stamp)
                )
        self.latency.add((time.perf_counter() - arrival) * 1000.0)
        if self.rss_after_first_minute_mb is None and time.perf_counter() - self.started > 60:
            self.rss_after_first_minute_mb = rss_mb()
        return out

    def finish(self) -> list[Event]:
        """The stream ended: publish the events the detectors still had open (on the events
        topic, stamped 1 ns after the last frame's messages).

        Returns:
            Those events.
        """
        events = self.session.finish()
        if events and self.foxglove is not None:
            t = max(e.t_fired for e in events)
            self.foxglove.publish_events(events, t, self.last_stamp_ns + 1)
        return events

    def stats(self, **extra: Any) -> dict[str, Any]:
        """The ``--stats-json`` content."""
        more: dict[str, Any] = {
            "wall_s": round(time.perf_counter() - self.started, 3),
            "rss_end_mb": round(rss_mb(), 1),
            "rss_after_first_minute_mb": self.rss_after_first_minute_mb,
        }
        if self.foxglove is not None:
            more["foxglove_messages"] = self.foxglove.messages
            more["foxglove_subscriptions"] = self.foxglove.listener.subscribed_ever
            more["port"] = self.foxglove.port
        if self.zenoh_out is not None:
            more["zenoh_published"] = self.zenoh_out.sent
        more.update(extra)
        return stats_dict(self.latency, self.session.counters, more)


_ENCODERS: list[Any] = []


def _encoders() -> Any:
    from stylepredict.live.messages import Encoders

    if not _ENCODERS:
        _ENCODERS.append(Encoders())
    return _ENCODERS[0]


def run_zenoh(
    runner: Runner,
    source: Any,
    decoder: Any,
    stop: Callable[[], bool],
) -> int:
    """Decode and handle Zenoh messages until ``stop()``; return the messages received.

    Args:
        runner: the runner.
        source: a ``live.zenoh_io.ZenohInput``.
        decoder: a ``live.zenoh_io.MessageDecoder``.
        stop: polled between messages (and every ``IDLE_POLL_S`` while none come).
    """
    received = 0
    while not stop():
        item = source.get(IDLE_POLL_S)
        if item is None:
            continue
        key, payload, arrival = item
        received += 1
        try:
            frame = decoder.decode(key, source.topic, payload, received - 1)
        except LiveError as exc:
            runner.session.counters.malformed += 1
            runner.session.counters.last_error = str(exc)
            runner.warn_once(f"warning: skipped: {exc}")
            continue
        runner.handle(frame, arrival)
    return received
