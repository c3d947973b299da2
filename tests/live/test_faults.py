"""Faults the live engine survives: late, dropped and malformed frames, agents coming and
going, time jumping backwards; bad command lines fail in one line."""

from __future__ import annotations

import subprocess

import numpy as np
import polars as pl
import pytest

from stylepredict.engine.features import EngineParams, run_engine
from stylepredict.live import Frame, LiveError, LiveParams, Session
from stylepredict.live.replay import tracks_frames
from stylepredict.live.synthetic import ring_traffic

from .conftest import live_command


def frames_of(tracks: pl.DataFrame) -> list[Frame]:
    return tracks_frames(tracks)


def test_late_frame_is_skipped_and_counted_and_changes_nothing() -> None:
    tracks = ring_traffic(n_agents=8, duration_s=5.0, seed=1)
    frames = frames_of(tracks)
    clean, late = Session(), Session()
    a = [clean.push(f) for f in frames]
    b = []
    for k, f in enumerate(frames):
        b.append(late.push(f))
        if k in (10, 20):
            assert late.push(frames[k - 3]) == []  # 0.3 s late: dropped
    assert late.counters.late == 2 and late.counters.resets == 0
    for x, y in zip(a, b, strict=True):
        assert [(r.agent_id, r.closeness_d1, r.degree) for r in x] == [
            (r.agent_id, r.closeness_d1, r.degree) for r in y
        ]


def test_dropped_frames_break_runs_as_gaps_break_batch_segments() -> None:
    tracks = ring_traffic(n_agents=8, duration_s=6.0, seed=2)
    gone = {15, 16, 30}
    kept = tracks.filter(~pl.col("frame").is_in(list(gone)))
    s = Session(LiveParams(forget_after_s=1e9))
    live = {(r.agent_id, r.frame): r.closeness_d1 for f in frames_of(kept) for r in s.push(f)}
    assert s.counters.dropped == 3
    batch = run_engine(kept, EngineParams(), causal=True).polynomials
    for row in batch.iter_rows(named=True):
        assert live[(row["agent_id"], row["frame"])] == pytest.approx(
            row["closeness_d1"], rel=1e-12, abs=1e-12
        )


def test_agents_vanish_are_forgotten_and_memory_follows_agents_in_view() -> None:
    # agents 0..4 always; a fresh agent every frame that lives 5 frames: 500 in all
    rows = []
    for f in range(500):
        for a in range(5):
            rows.append((f, f"s{a}", 30.0 * a + f, 0.0))
        for a in range(max(0, f - 4), f + 1):
            rows.append((f, f"x{a}", 10.0 * a - 9.0 * (f - a), 3.5))
    df = pl.DataFrame(rows, schema=["frame", "agent_id", "x", "y"], orient="row")
    df = df.with_columns(pl.lit("m").alias("episode_id"), (pl.col("frame") / 10.0).alias("t"))
    s = Session(LiveParams(forget_after_s=0.5))
    in_view = []
    for f in frames_of(df):
        s.push(f)
        in_view.append(s.agents_in_view)
    assert s.counters.agents_seen == 505
    assert max(in_view) <= 5 + 5 + 6  # in the frame, plus those not yet timed out
    assert s._slots.capacity <= 64  # slots of forgotten agents are reused
    assert s.counters.forgotten >= 490
    partners = max(s.partners_of(a) for a in s._slot_of)
    assert partners <= 5 + 5 + 6  # met pairs of forgotten agents are dropped too


def test_time_backwards_resets_with_one_warning() -> None:
    frames = frames_of(ring_traffic(n_agents=6, duration_s=4.0, seed=3))
    warnings: list[str] = []
    s = Session(on_warning=warnings.append)
    first = [s.push(f) for f in frames]
    second = [s.push(f) for f in frames]  # the log loops
    assert len(warnings) == 1 and "time went back" in warnings[0] and "\n" not in warnings[0]
    assert s.counters.resets == 1
    for x, y in zip(first, second, strict=True):  # after the reset, as if new
        assert [(r.agent_id, r.degree, r.closeness_d1) for r in x] == [
            (r.agent_id, r.degree, r.closeness_d1) for r in y
        ]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda f: setattr(f, "x", np.r_[np.nan, f.x[1:]]), "non-finite position"),
        (lambda f: f.agent_id.__setitem__(1, f.agent_id[0]), "appears twice"),
        (lambda f: setattr(f, "vx", f.vx[:-1]), "field vx"),
    ],
)
def test_malformed_frame_is_refused_named_and_counted(change, message: str) -> None:
    frames = frames_of(ring_traffic(n_agents=6, duration_s=2.0, seed=4, churn=0.0))
    s = Session()
    for f in frames[:5]:
        s.push(f)
    bad = frames[5]
    change(bad)
    with pytest.raises(LiveError, match=message) as info:
        s.push(bad)
    assert "episode ring frame 5" in str(info.value)
    assert s.counters.malformed == 1
    assert len(s.push(frames[6])) == len(frames[6].agent_id)  # the next one goes through


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*live_command(), "live", *args], capture_output=True, text=True, timeout=120
    )


def test_cli_errors_are_one_line_exit_2(tmp_path) -> None:
    missing = run_cli(str(tmp_path / "nope.mcap"), "--no-serve")
    assert missing.returncode == 2
    assert missing.stderr.count("\n") == 1 and "nope.mcap" in missing.stderr
    bad_rate = run_cli(str(tmp_path / "x.mcap"), "--rate", "3")
    assert bad_rate.returncode == 2 and "--rate" in bad_rate.stderr
    neither = run_cli("--no-serve")
    assert neither.returncode == 2 and "LOG" in neither.stderr


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (("--port", "65536"), "--port"),  # was an OverflowError traceback from the server
        (("--frame-rate", "1e9"), "--frame-rate must be at most 1000 Hz"),  # was 2.3 TiB
        (("--frame-rate", "0"), "--frame-rate must be a positive number"),
        (("--forget-after", "0"), "--forget-after must be a positive number"),
        (("--duration", "-1"), "--duration"),  # ran one frame and exited 0
        (("--duration", "0"), "--duration"),
        (("--idle-exit", "0"), "--idle-exit"),
        (("--linger", "-1"), "--linger"),
        (("--wait-subscriber", "-1"), "--wait-subscriber"),
        (("--zenoh-domain", "-1"), "--zenoh-domain"),
    ],
)
def test_out_of_range_options_are_one_line_errors(small_log, args, named) -> None:
    log, _ = small_log
    r = run_cli(str(log), "--no-serve", "--rate", "max", *args)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and named in r.stderr, r.stderr
    assert "live:" not in r.stdout  # refused before any frame ran


def test_busy_port_is_a_one_line_error(small_log) -> None:
    from stylepredict.live.outputs import FoxgloveOutput

    log, _ = small_log
    taken = FoxgloveOutput(port=0)
    port = taken.port
    try:
        r = run_cli(str(log), "--port", str(port), "--rate", "max")
    finally:
        taken.close()
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and f"127.0.0.1:{port}" in r.stderr
