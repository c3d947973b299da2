"""``stylepredict live`` serves Foxglove: a real WebSocket client gets every agent's behaviour."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import polars as pl
from mcap.reader import make_reader

from stylepredict.ingest.cdr import RosTypes
from stylepredict.live.messages import (
    AGENTS_TOPIC,
    BEHAVIOR_ARRAY,
    BEHAVIOR_TOPIC,
    SCENE_TOPIC,
    behavior_array_schema,
)

from .wsclient import collect

DECODER = RosTypes(BEHAVIOR_ARRAY, behavior_array_schema())


def expected_rows(tracks: pl.DataFrame) -> list[list[str]]:
    """Agent ids per frame, in frame order."""
    return [
        sorted(g["agent_id"].to_list())
        for _, g in tracks.sort("frame").group_by("frame", maintain_order=True)
    ]


def test_websocket_client_gets_every_agent_of_every_frame(
    small_log: tuple[Path, pl.DataFrame], live_process, tmp_path: Path
) -> None:
    log, tracks = small_log
    want = expected_rows(tracks)
    stats = tmp_path / "stats.json"
    record = tmp_path / "out.mcap"
    proc = live_process(
        [str(log), "--rate", "max", "--port", "0", "--wait-subscriber", "60",
         "--stats-json", str(stats), "--record", str(record), "--linger", "2"]
    )  # fmt: skip
    port = proc.wait_port()
    topics = [BEHAVIOR_TOPIC, AGENTS_TOPIC, SCENE_TOPIC]
    info, got = asyncio.run(
        collect(
            f"ws://127.0.0.1:{port}",
            topics,
            until=lambda m: all(len(m[t]) >= len(want) for t in topics),
        )
    )
    code, _out, err = proc.finish()
    assert code == 0, err
    assert info["op"] == "serverInfo"
    behaviour = [DECODER.decode_cdr(p) for _, p in got[BEHAVIOR_TOPIC]]
    assert len(behaviour) == len(want)  # one per frame, none dropped
    assert [sorted(a.id for a in m.agents) for m in behaviour] == want
    assert sum(len(m.agents) for m in behaviour) == tracks.height
    assert all(a.behavior in ("aggressive", "conservative") for m in behaviour for a in m.agents)
    times = [t for t, _ in got[BEHAVIOR_TOPIC]]
    assert times == sorted(times)
    assert len(got[AGENTS_TOPIC]) == len(got[SCENE_TOPIC]) == len(want)
    s = json.loads(stats.read_text())
    assert s["frames"] == len(want)
    assert s["agents"] == tracks["agent_id"].n_unique()
    for key in ("latency_p50_ms", "latency_p99_ms", "latency_max_ms", "peak_rss_mb"):
        assert s[key] > 0
    assert s["latency_p50_ms"] <= s["latency_p99_ms"] <= s["latency_max_ms"]
    with open(record, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    counts = {
        summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()
    }
    assert counts[BEHAVIOR_TOPIC] == counts[SCENE_TOPIC] == len(want)


def test_client_disconnects_and_reconnects_mid_stream(
    small_log: tuple[Path, pl.DataFrame], live_process
) -> None:
    log, tracks = small_log
    n_frames = tracks["frame"].n_unique()
    proc = live_process([str(log), "--rate", "10", "--loop", "--port", "0", "--duration", "30"])
    port = proc.wait_port()
    url = f"ws://127.0.0.1:{port}"
    _, first = asyncio.run(collect(url, [BEHAVIOR_TOPIC], lambda m: False, max_messages=5))
    assert len(first[BEHAVIOR_TOPIC]) == 5
    # gone for a moment; the server keeps publishing, a new client picks up the stream
    _, second = asyncio.run(
        collect(url, [BEHAVIOR_TOPIC], lambda m: False, max_messages=n_frames + 5)
    )
    msgs = second[BEHAVIOR_TOPIC]
    assert len(msgs) == n_frames + 5  # across the loop's restart too
    assert min(t for t, _ in msgs) > max(t for t, _ in first[BEHAVIOR_TOPIC])
    assert proc.proc.poll() is None  # still serving
    proc.proc.terminate()
    code, _out, err = proc.finish()
    assert code == 0, err
    assert "time went back" in err  # the loop's restart: one warning per pass


def test_a_recording_at_full_speed_keeps_the_logs_clock(small_log, tmp_path: Path) -> None:
    """``--record`` at ``--rate max`` (a review found): the outputs were stamped with the wall
    clock each frame was due, so 6 s of traffic took a fraction of a second of stamps, and
    ``ingest`` of the recording's agents refused 87 % of the samples as implausible. Now a
    log's outputs are stamped on the log's own clock: the recording reads back as the log's
    tracks, at the log's times."""
    from stylepredict.ingest import ingest_file

    from .test_faults import run_cli

    log, _ = small_log
    source = ingest_file(log)
    record = tmp_path / "out.mcap"
    r = run_cli(str(log), "--rate", "max", "--no-serve", "--record", str(record))
    assert r.returncode == 0, r.stderr
    back = ingest_file(record, topic=AGENTS_TOPIC)
    cols = ["frame", "agent_id", "t", "x", "y"]
    assert (
        back.tracks.select(cols)
        .sort("frame", "agent_id")
        .equals(source.tracks.select(cols).sort("frame", "agent_id"))
    )
    t0 = source.episodes[0].extra["t0_ns"]
    assert back.episodes[0].extra["t0_ns"] == t0  # the log's own clock
    with open(record, "rb") as fh:
        times = [
            m.log_time for _s, c, m in make_reader(fh).iter_messages() if c.topic == AGENTS_TOPIC
        ]
    span = round(float(source.tracks["t"].max()) * 1e9)  # type: ignore[arg-type]
    assert times[0] == t0 and times[-1] == t0 + span


def test_the_replay_clock_keeps_increasing_across_loops_and_episodes() -> None:
    """Where ``t`` goes back (the next loop, a new episode) the stamps advance one grid step."""
    from stylepredict.commands.live import ReplayClock

    clock = ReplayClock(origin_ns=5 * 10**9, step_s=0.1)
    got = [clock(t) for t in (0.0, 0.1, 0.25, 0.0, 0.1, 0.1)]
    # 0.25 → 0.0 is a restart: one step of 0.1 s; an equal t (a repeated frame) is one too
    assert got == [5 * 10**9 + round(dt * 1e9) for dt in (0.0, 0.1, 0.25, 0.35, 0.45, 0.55)]
