"""CLI command of the live area: ``live`` — behaviour per agent while a log plays or a ROS 2
topic streams over Zenoh, served to Foxglove (docs/LIVE.md).

Heavy imports (foxglove, zenoh, numba kernels) happen inside the command body.
"""

from __future__ import annotations

import math
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer

RATES = ("1", "10", "max")  # --rate: real time, ten times real time, as fast as it goes


def _stop_on_sigterm() -> None:
    def handler(signum: int, frame: Any) -> None:
        del signum, frame
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


def live(
    log: Path | None = typer.Argument(
        None, help="A log or dataset file to replay (any file `ingest` reads, or tracks Parquet)."
    ),
    rate: str = typer.Option("1", "--rate", help="Replay speed: 1 (real time), 10 or max."),
    loop: bool = typer.Option(False, "--loop", help="Replay again from the start at the end."),
    topic: str | None = typer.Option(None, "--topic", help="The log's topic(s) to replay."),
    zenoh_topic: str | None = typer.Option(
        None, "--zenoh", help="Subscribe to this ROS 2 topic over Zenoh instead of a log."
    ),
    type_name: str | None = typer.Option(
        None, "--type", help="The Zenoh topic's ROS type (default: read from the rmw_zenoh key)."
    ),
    msgdef: Path | None = typer.Option(
        None, "--msgdef", help="The type's full message definition (dependencies in MSG: parts)."
    ),
    endpoint: str = typer.Option(
        "tcp/127.0.0.1:7447", "--zenoh-endpoint", help="Zenoh endpoint to connect to."
    ),
    domain: int = typer.Option(0, "--zenoh-domain", help="ROS domain id of the keys.", min=0),
    zenoh_publish: str | None = typer.Option(
        None, "--zenoh-publish", help="Republish each frame's BehaviorArray on this key."
    ),
    host: str = typer.Option("127.0.0.1", "--host", help="Foxglove WebSocket address."),
    port: int = typer.Option(
        8765, "--port", help="Foxglove WebSocket port (0: a free one).", min=0, max=65535
    ),
    serve: bool = typer.Option(True, "--serve/--no-serve", help="Run the WebSocket server."),
    record: Path | None = typer.Option(None, "--record", help="Also write the topics to MCAP."),
    stats_json: Path | None = typer.Option(None, "--stats-json", help="Write run statistics."),
    radius: float | None = typer.Option(None, "--radius", help="Graph radius r [m]."),
    window: int | None = typer.Option(None, "--window", help="Polynomial window T [frames]."),
    frame_rate: float = typer.Option(10.0, "--frame-rate", help="Grid rate [Hz]."),
    forget_after: float = typer.Option(2.0, "--forget-after", help="Forget unseen agents [s]."),
    duration: float | None = typer.Option(None, "--duration", help="Stop after S seconds (> 0)."),
    idle_exit: float | None = typer.Option(
        None, "--idle-exit", help="Zenoh: stop after S seconds without a message (> 0)."
    ),
    wait_subscriber: float = typer.Option(
        0.0,
        "--wait-subscriber",
        help="Wait up to S seconds for a client to subscribe to "
        "/stylepredict/behavior before the replay starts.",
        min=0,
    ),
    linger: float = typer.Option(
        0.0,
        "--linger",
        help="Keep serving S seconds after a replay ends (clients catch up).",
        min=0,
    ),
) -> None:
    """Run the causal engine frame by frame and publish every agent's behaviour live.

    Replays LOG like `ros2 bag play` (exits at its end unless --loop) or subscribes to
    --zenoh TOPIC; serves /stylepredict/agents, /stylepredict/behavior, /stylepredict/events
    and /stylepredict/scene on ws://HOST:PORT for Foxglove (Open connection). Ctrl-C stops.
    """
    from dataclasses import replace

    from stylepredict.engine.features import EngineParams
    from stylepredict.errors import ConfigError
    from stylepredict.live import LiveParams, Session
    from stylepredict.live.detectors import default_detectors
    from stylepredict.live.engine import MAX_RATE_HZ, warm_up
    from stylepredict.live.run import Runner, run_zenoh
    from stylepredict.live.stats import write_stats

    if (log is None) == (zenoh_topic is None):
        raise ConfigError("give a LOG to replay or --zenoh TOPIC (one of them)")
    if rate not in RATES:
        raise ConfigError(f"--rate must be one of {', '.join(RATES)}, got {rate!r}")
    positive = (("--duration", duration), ("--idle-exit", idle_exit))
    for name, value in (*positive, ("--frame-rate", frame_rate), ("--forget-after", forget_after)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{name} must be a positive number, got {value:g}")
    if frame_rate > MAX_RATE_HZ:
        raise ConfigError(
            f"--frame-rate must be at most {MAX_RATE_HZ:g} Hz (the grid's rate), got {frame_rate:g}"
        )
    overrides: dict[str, Any] = {}
    if radius is not None:
        overrides["radius"] = radius
    if window is not None:
        overrides["window"] = window
    engine = replace(EngineParams(), **overrides)
    params = LiveParams(engine=engine, rate=frame_rate, forget_after_s=forget_after)
    warn: Callable[[str], None] = lambda text: typer.echo(text, err=True)  # noqa: E731
    session = Session(params, default_detectors(), on_warning=lambda t: warn(f"warning: {t}"))
    frames, t0_ns = None, None
    if log is not None:
        frames, t0_ns = _load_frames(log, topic, frame_rate)
    # before any input or output opens: a message arriving during the warm-up would count it
    warm_up(params)
    closers: list[Any] = []
    runner = Runner(session, warn=warn)
    _stop_on_sigterm()
    try:
        if serve or record is not None:
            from stylepredict.live.outputs import FoxgloveOutput

            runner.foxglove = FoxgloveOutput(host, port, serve=serve, record=record)
            closers.append(runner.foxglove)
            if serve:
                typer.echo(f"foxglove: ws://{host}:{runner.foxglove.port}")
        source = None
        if zenoh_topic is not None:
            from stylepredict.live.zenoh_io import (
                MessageDecoder,
                ZenohInput,
                read_msgdef,
            )

            decoder = MessageDecoder(type_name, read_msgdef(msgdef), frame_rate)
            source = ZenohInput(zenoh_topic, endpoint, domain)
            closers.append(source)
            typer.echo(f"zenoh: listening on {source.key} via {endpoint}")
        if zenoh_publish is not None:
            from stylepredict.live.zenoh_io import ZenohPublisher

            session_ = source.session if source is not None else None
            runner.zenoh_out = ZenohPublisher(zenoh_publish, endpoint, session=session_)
            closers.insert(0, runner.zenoh_out)
        if wait_subscriber > 0 and runner.foxglove is not None and serve:
            _wait_for_subscriber(runner.foxglove, wait_subscriber)
        start = time.perf_counter()
        runner.started = start

        def over() -> bool:
            return duration is not None and time.perf_counter() - start > duration

        try:
            if frames is not None:
                # a log's outputs are stamped on its own clock (they line up with it in
                # Foxglove, and a --record reads back as the log's tracks); a table's from now
                first_t = frames[0].t if frames else 0.0
                origin = time.time_ns() if t0_ns is None else t0_ns + round(first_t * 1e9)
                clock = ReplayClock(origin, 1.0 / frame_rate)
                _replay(runner, frames, None if rate == "max" else float(rate), loop, over, clock)
                runner.finish()
                end = time.perf_counter() + linger
                while time.perf_counter() < end and not over():
                    time.sleep(0.05)
            else:
                last = [time.perf_counter()]
                seen = [0]

                def stop() -> bool:
                    if session.counters.frames + session.counters.malformed != seen[0]:
                        seen[0] = session.counters.frames + session.counters.malformed
                        last[0] = time.perf_counter()
                    idle = idle_exit is not None and time.perf_counter() - last[0] > idle_exit
                    return over() or idle

                run_zenoh(runner, source, decoder, stop)
                runner.finish()
        except KeyboardInterrupt:
            warn("stopped")
        c = session.counters
        typer.echo(
            f"live: {c.frames} frames, {c.agents_seen} agents, p99 "
            f"{runner.latency.percentile(99):.2f} ms, {c.late} late, {c.malformed} malformed, "
            f"{c.resets} reset(s)"
        )
        if stats_json is not None:
            extra = {"zenoh_overflow": source.overflow} if source is not None else {}
            write_stats(stats_json, runner.stats(**extra))
    finally:
        for c_ in closers:
            c_.close()


def _wait_for_subscriber(output: Any, seconds: float) -> None:
    from stylepredict.live.messages import BEHAVIOR_TOPIC

    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        with output.listener.lock:
            if any(topic == BEHAVIOR_TOPIC for _c, topic in output.listener.subscriptions):
                return
        time.sleep(0.02)
    typer.echo(f"warning: no subscriber to {BEHAVIOR_TOPIC} after {seconds:g} s", err=True)


def _load_frames(log: Path, topic: str | None, frame_rate: float) -> tuple[list[Any], int | None]:
    """The replay's frames, and the header stamp [ns] its first episode's ``t = 0`` is (a
    log's own clock; None for a tracks table or a dataset file)."""
    from stylepredict.ingest import ingest_file, read_input
    from stylepredict.ingest.core import is_tracks_table
    from stylepredict.live.replay import tracks_frames

    if is_tracks_table(log):  # (an MCAP or ROS 1 bag named .csv is a log)
        tracks, t0_ns = read_input(log, topic=topic, rate=frame_rate).tracks, None
    else:
        read = ingest_file(log, topic=topic, rate=frame_rate)
        first = read.episodes[0].extra.get("t0_ns") if read.episodes else None
        tracks, t0_ns = read.tracks, first if isinstance(first, int) else None
    return tracks_frames(tracks, source=str(log)), t0_ns


class ReplayClock:
    """The outputs' time stamps [ns] of a replay: ``origin_ns`` at the first frame, then
    advancing by the frames' own time steps, whatever the pace (``--rate max`` replays 12 s
    of traffic in a fraction of a second; its stamps still span 12 s). Where a frame's ``t``
    goes back (a new episode, or the next loop) the clock advances by one grid step
    ``step_s`` instead, so the stamps keep increasing."""

    def __init__(self, origin_ns: int, step_s: float) -> None:
        self.stamp, self.step_s = origin_ns, step_s
        self.last_t: float | None = None

    def __call__(self, t: float) -> int:
        """The stamp of the next frame, whose time is ``t`` [s]."""
        if self.last_t is not None:
            self.stamp += round((t - self.last_t if t > self.last_t else self.step_s) * 1e9)
        self.last_t = t
        return self.stamp


def _replay(
    runner: Any,
    frames: list[Any],
    speed: float | None,
    loop: bool,
    over: Any,
    clock: ReplayClock,
) -> None:
    from stylepredict.live.replay import paced

    for frame, due in paced(frames, speed, loop):
        runner.handle(frame, due, clock(frame.t))
        if over():
            return


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    app.command(
        "live",
        epilog="Example: stylepredict live run.mcap --rate 10 --port 8765 --stats-json live.json",
    )(live)
