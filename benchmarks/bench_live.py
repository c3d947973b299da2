"""Live engine: per-frame latency with 100 and 20 agents in view, the batch engine per frame in
the same run, and memory over a long replay.

Scenes: ``stylepredict.live.synthetic.ring_traffic`` — 4 lanes of a ring road, a vehicle every
~20 m per lane, all vehicles in the scene, r = 20 m, 10 Hz, 60 s, lane changes, some vehicles
without velocities. Measured per frame, in the same run:

- ``engine``: ``Session.push`` with the default detectors (graph, closeness, degree, causal
  polynomials, SLE/SIE, the kinematic detector in causal form — its own 60 m flow graph,
  signals and decisions — and the paper-peak detector, the running-SLE rule);
- ``all stages``: ``Runner.handle`` — push, then CDR encoding and logging of the four topics
  on a running Foxglove server (no client connected); wall time, and the CPU time of the
  calling thread (``time.thread_time``), which a busy machine's scheduling does not inflate;
- ``batch``: ``run_engine(tracks, causal=True)`` over the whole table, divided by the frames
  (the batch engine's cost per frame, amortised) and the batch engine re-run on the trailing
  T frames at every frame (what a batch-only system would do live).

Memory: a stream of ``LONG_S`` seconds at 10 Hz with 100 agents in view whose ids renew (each
vehicle leaves and a new one takes its place every ``RENEW_S`` seconds, so agents keep being
forgotten), pushed as fast as possible through ``Runner.handle``; RSS after the first minute
of stream time and at the end. ``LONG_S`` is 600 s by default (the 1-hour target scaled down
to fit a shared 2-core machine); set ``STYLEPREDICT_BENCH_LIVE_LONG_S=3600`` for the hour.

Run: ``.venv/bin/pytest -m benchmark -s -p no:cacheprovider benchmarks/bench_live.py``
or ``.venv/bin/python benchmarks/bench_live.py``.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator

import numpy as np
import polars as pl
import pytest

from stylepredict.detection import detect
from stylepredict.engine.features import EngineParams, run_engine
from stylepredict.live import Frame, Session
from stylepredict.live.detectors import default_detectors
from stylepredict.live.engine import warm_up
from stylepredict.live.evaluate import lag_summary, lag_table, replay_events
from stylepredict.live.kinematic import Kinematic
from stylepredict.live.outputs import FoxgloveOutput
from stylepredict.live.replay import tracks_frames
from stylepredict.live.run import Runner
from stylepredict.live.stats import rss_mb
from stylepredict.live.synthetic import LANE_WIDTH_M, SPACING_M, highway_traffic, ring_traffic

RATE_HZ = 10.0
DURATION_S = 60.0  # [s] of each latency scene
TARGET_P99_MS = {100: 10.0, 20: 2.0}  # issue targets, all stages
LONG_S = float(os.environ.get("STYLEPREDICT_BENCH_LIVE_LONG_S", "600"))  # [s] of stream
RENEW_S = 30.0  # [s] a vehicle's id lasts this long in the long stream
TARGET_RSS_GROWTH = 0.05  # < 5 % after the first minute


def percentiles(ms: list[float]) -> tuple[float, float, float]:
    a = np.asarray(ms)
    return float(np.percentile(a, 50)), float(np.percentile(a, 99)), float(a.max())


def latency_scene(n_agents: int) -> dict[str, float]:
    tracks = ring_traffic(n_agents=n_agents, duration_s=DURATION_S, seed=11, churn=0.0)
    frames = tracks_frames(tracks)
    in_view = float(np.mean(tracks.group_by("frame").len()["len"].to_numpy()))
    warm_up()
    session = Session(detectors=default_detectors())
    engine_ms = []
    for f in frames:
        t = time.perf_counter()
        session.push(f)
        engine_ms.append((time.perf_counter() - t) * 1e3)
    output = FoxgloveOutput(port=0)
    try:
        runner = Runner(Session(detectors=default_detectors()), foxglove=output)
        cpu_ms = []
        for f in frames:
            c = time.thread_time()
            runner.handle(f, time.perf_counter())
            cpu_ms.append((time.thread_time() - c) * 1e3)
        all_ms = [runner.latency.percentile(q) for q in (50, 99)] + [runner.latency.max_ms]
    finally:
        output.close()
    t = time.perf_counter()
    run_engine(tracks, EngineParams(), causal=True)
    batch_ms = (time.perf_counter() - t) * 1e3 / len(frames)
    window = EngineParams().window
    sample = range(window, len(frames), max(1, len(frames) // 60))
    t = time.perf_counter()
    for k in sample:
        lo = frames[k - window + 1].frame
        run_engine(tracks.filter((tracks["frame"] >= lo) & (tracks["frame"] <= frames[k].frame)),
                   EngineParams(), causal=True)  # fmt: skip
    trailing_ms = (time.perf_counter() - t) * 1e3 / len(sample)
    e50, e99, emax = percentiles(engine_ms)
    c50, c99, _ = percentiles(cpu_ms)
    return {
        "cpu_p50": c50, "cpu_p99": c99,
        "agents": n_agents, "in_view": in_view, "frames": len(frames),
        "engine_p50": e50, "engine_p99": e99, "engine_max": emax,
        "all_p50": all_ms[0], "all_p99": all_ms[1], "all_max": all_ms[2],
        "batch_per_frame": batch_ms, "batch_trailing": trailing_ms,
    }  # fmt: skip


def long_stream(n_agents: int, seconds: float) -> Iterator[Frame]:
    """A ring road whose vehicles' ids renew every ``RENEW_S`` (staggered)."""
    lanes = 4
    per_lane = math.ceil(n_agents / lanes)
    radius = per_lane * SPACING_M / (2 * math.pi)
    rng = np.random.default_rng(3)
    theta0 = np.array([2 * math.pi * (a // lanes) / per_lane for a in range(n_agents)])
    speed = rng.uniform(18.0, 32.0, n_agents)
    r = radius + LANE_WIDTH_M * (np.arange(n_agents) % lanes)
    phase = rng.uniform(0, RENEW_S, n_agents)
    for f in range(round(seconds * RATE_HZ) + 1):
        t = f / RATE_HZ
        theta = theta0 + speed * t / radius
        gen = ((t + phase) // RENEW_S).astype(int)
        yield Frame(
            f, t, [f"v{a}g{g}" for a, g in enumerate(gen)], r * np.cos(theta), r * np.sin(theta),
            -speed * np.sin(theta), speed * np.cos(theta), "long",
        )  # fmt: skip


def memory_run(n_agents: int = 100) -> dict[str, float]:
    warm_up()
    output = FoxgloveOutput(port=0)
    try:
        runner = Runner(Session(detectors=default_detectors()), foxglove=output)
        first_minute = None
        start = time.perf_counter()
        for frame in long_stream(n_agents, LONG_S):
            runner.handle(frame, time.perf_counter())
            if frame.frame == round(60 * RATE_HZ):
                first_minute = rss_mb()
        wall = time.perf_counter() - start
        end = rss_mb()
    finally:
        output.close()
    assert first_minute is not None
    return {
        "stream_s": LONG_S, "wall_s": wall, "rss_1min": first_minute, "rss_end": end,
        "growth": end / first_minute - 1.0, "p99": runner.latency.percentile(99),
        "forgotten": runner.session.counters.forgotten,
    }  # fmt: skip


def lag_report(seeds: int = 3) -> list[str]:
    """How much later the causal paper detector's t_SLE is than the offline (centred) one, per
    agent and style (ring scenes), and the causal kinematic detector's events than the offline
    detector's (straight-road scenes, ``highway_traffic``: the ring's curvature reads as turns)."""
    lags: dict[str, list[float]] = {}
    for seed in range(seeds):
        tracks = ring_traffic(n_agents=100, duration_s=60.0, seed=100 + seed, churn=0.0)
        off = run_engine(tracks, EngineParams()).summary
        on = run_engine(tracks, EngineParams(), causal=True).summary
        both = off.join(on, on=["episode_id", "agent_id", "style"], suffix="_causal")
        for style, lag in zip(
            both["style"].to_list(),
            (both["t_sle_s_causal"] - both["t_sle_s"]).to_list(),
            strict=True,
        ):
            lags.setdefault(style, []).append(lag)
    lines = [
        f"t_SLE causal − offline, {style}: median {np.median(v):+.2f} s, "
        f"|lag| ≤ 0.5 s for {100 * np.mean(np.abs(v) <= 0.5):.0f} % of {len(v)} agents"
        for style, v in lags.items()
    ]
    highway = pl.concat(
        [
            highway_traffic(n_agents=60, duration_s=60.0, seed=100 + k, episode_id=f"h{k}")
            for k in range(seeds)
        ]
    )
    live = replay_events(highway, lambda: [Kinematic()])
    offline = detect(highway)
    for r in lag_summary(lag_table(live, offline), live, offline):
        lines.append(
            f"kinematic {r['style']} on {seeds} straight-road scenes (60 vehicles, 60 s): "
            f"{r['causal']} causal / {r['offline']} offline events, {r['pairs']} paired; "
            f"placed a median {r['median_lag_s']:+.2f} s after the offline one, decided a "
            f"median {r['median_delay_s']:.2f} s after the moment it is placed at"
        )
    return lines


def report() -> list[str]:
    load = os.getloadavg()
    lines = [f"load average at start: {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} "
             f"({os.cpu_count()} cores)"]  # fmt: skip
    for n in (100, 20):
        r = latency_scene(n)
        lines.append(
            f"{n} agents ({r['in_view']:.0f} in view, r = 20 m, {r['frames']} frames): "
            f"engine p50 {r['engine_p50']:.2f} / p99 {r['engine_p99']:.2f} / max "
            f"{r['engine_max']:.2f} ms; all stages p50 {r['all_p50']:.2f} / p99 "
            f"{r['all_p99']:.2f} / max {r['all_max']:.2f} ms (target p99 < "
            f"{TARGET_P99_MS[n]:g} ms); all stages, CPU time of the thread: p50 "
            f"{r['cpu_p50']:.2f} / p99 {r['cpu_p99']:.2f} ms; "
            f"batch causal {r['batch_per_frame']:.2f} ms/frame "
            f"amortised (live p50/batch = {r['all_p50'] / r['batch_per_frame']:.1f}×), batch on "
            f"the trailing window {r['batch_trailing']:.1f} ms/frame "
            f"(= {r['batch_trailing'] / r['all_p50']:.0f}× live p50)"
        )
    lines += lag_report()
    m = memory_run()
    load = os.getloadavg()
    lines.append(f"load average at the end: {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}")
    lines.append(
        f"long replay: {m['stream_s']:.0f} s of stream at 10 Hz, 100 agents, ids renewing every "
        f"{RENEW_S:g} s ({m['forgotten']} forgotten), {m['wall_s']:.0f} s wall: RSS "
        f"{m['rss_1min']:.1f} MiB after the first minute, {m['rss_end']:.1f} MiB at the end "
        f"(growth {100 * m['growth']:+.2f} %, target < {100 * TARGET_RSS_GROWTH:g} %); "
        f"all-stages p99 {m['p99']:.2f} ms"
    )
    return lines


@pytest.mark.benchmark
def test_live_benchmark() -> None:
    for line in report():
        print(line)


if __name__ == "__main__":
    for line in report():
        print(line, flush=True)
