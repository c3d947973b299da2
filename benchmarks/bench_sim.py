"""Simulation speed: vehicle-steps per second, ours vs highway-env's stock ``env.step`` loop.

Scenario: N = 20 other vehicles (+ the ego), L = 4 lanes, 40 s episodes, 20 Hz integration,
recording at 10 Hz; every variant also writes each episode (MCAP + labels and maneuvers
sidecars) to a temporary folder, inside the timing. Measured in the same run:

- reference: highway-env's stock loop — ``env.step(IDLE)`` at 10 Hz (two 20 Hz simulation steps
  each, observation and reward built every call) on highway-env's stock ``Road``, one process;
- highway-env, one process: ``road.act(); road.step(dt)`` on ``FastRoad``, no observation;
- highway-env, both cores: the same in a 2-process ``spawn`` pool (pool start-up included);
- vector, one process: ``engine="vector"`` (numba kernels, numpy MCAP writer), after one
  warm-up episode that loads the compiled kernels (the load time is printed separately).

The recorded tracks, labels and maneuvers of the highway-env variants must be identical; the
vector variant's labels and maneuvers must be identical and its tracks within 1e-6 (m, m/s,
rad) of the reference. Wall-clock ratios suffer on a shared machine; the CPU-time ratios of the
single-process variants are printed as well.

Navigation (``run_nav``): decisions per second of highway-env's stock ``highway-v0`` (stock
``Road``, 15 Hz simulation, 1 Hz policy, n = 20, 4 lanes, seeded random actions) against
``make_env(..., engine="vector")`` with the same settings, default (stock) traffic and mixed
aggressive traffic, measured in the same run.

Run: ``.venv/bin/pytest -m benchmark -s -p no:cacheprovider benchmarks/bench_sim.py``
or ``.venv/bin/python benchmarks/bench_sim.py [episodes]``.
"""

from __future__ import annotations

import multiprocessing
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from stylepredict.sim.recorder import ScenarioConfig, SimEpisode, simulate_episode

CONFIG = ScenarioConfig(vehicles=20, lanes=4, aggressive_share=0.3, duration=40.0)
EPISODES = 6
VECTOR_EPISODES = 60  # the vector engine is fast: more episodes for a stable figure
TRACK_TOLERANCE = 1e-6  # [m, m/s, rad] vector vs reference tracks


def _simulate_and_write(seed: int, out_dir: str, **options: Any) -> SimEpisode:
    """One episode, simulated and written (the unit every variant times)."""
    episode = simulate_episode(CONFIG, seed, **options)
    episode.write(Path(out_dir) / options.get("engine", "highway-env"))
    return episode


def _same_up_to_rounding(ours: SimEpisode, ref: SimEpisode) -> None:
    assert ours.labels.equals(ref.labels), ref.episode_id
    assert ours.maneuvers.equals(ref.maneuvers), ref.episode_id
    for column in ("x", "y", "vx", "vy", "heading"):
        diff = np.abs(ours.tracks[column].to_numpy() - ref.tracks[column].to_numpy())
        assert diff.max() <= TRACK_TOLERANCE, (ref.episode_id, column)


def _vehicle_steps(episodes: list[SimEpisode]) -> int:
    return sum(ep.labels.height * ep.sim_steps for ep in episodes)


def run(episodes: int = EPISODES, vector_episodes: int = VECTOR_EPISODES) -> dict[str, float]:
    """Run the four variants; print and return the figures."""
    seeds = list(range(episodes))
    tmp = tempfile.TemporaryDirectory()
    out = tmp.name
    t0, c0 = time.perf_counter(), time.process_time()
    reference = [
        _simulate_and_write(s, out, stepping="env", fast_road=False, engine="highway-env")
        for s in seeds
    ]
    t_ref, c_ref = time.perf_counter() - t0, time.process_time() - c0

    t0, c0 = time.perf_counter(), time.process_time()
    one_core = [_simulate_and_write(s, out, engine="highway-env") for s in seeds]
    t_one, c_one = time.perf_counter() - t0, time.process_time() - c0

    t0 = time.perf_counter()
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=2, mp_context=ctx) as pool:
        futures = [pool.submit(_simulate_and_write, s, out, engine="highway-env") for s in seeds]
        two_core = [f.result() for f in futures]
    t_two = time.perf_counter() - t0

    t0 = time.perf_counter()
    simulate_episode(ScenarioConfig(vehicles=2, lanes=2, duration=1.0), 0, engine="vector")
    t_load = time.perf_counter() - t0
    vector_seeds = list(range(max(vector_episodes, episodes)))
    t0, c0 = time.perf_counter(), time.process_time()
    vector = [_simulate_and_write(s, out, engine="vector") for s in vector_seeds]
    t_vec, c_vec = time.perf_counter() - t0, time.process_time() - c0
    tmp.cleanup()

    for ref, a, b in zip(reference, one_core, two_core, strict=True):
        for other in (a, b):
            assert other.tracks.equals(ref.tracks), ref.episode_id
            assert other.labels.equals(ref.labels), ref.episode_id
            assert other.maneuvers.equals(ref.maneuvers), ref.episode_id
    for ref, ours in zip(reference, vector, strict=False):
        _same_up_to_rounding(ours, ref)

    vs = _vehicle_steps(reference)
    ref_rate, ref_cpu_rate = vs / t_ref, vs / c_ref
    vs_vec = _vehicle_steps(vector)
    figures = {
        "episodes": float(episodes),
        "vehicle_steps": float(vs),
        "reference_vs_per_s": ref_rate,
        "ours_1core_vs_per_s": vs / t_one,
        "ours_2core_vs_per_s": vs / t_two,
        "vector_vs_per_s": vs_vec / t_vec,
        "ratio_1core": t_ref / t_one,
        "ratio_2core": t_ref / t_two,
        "ratio_vector": vs_vec / t_vec / ref_rate,
        "ratio_1core_cpu": c_ref / c_one,
        "ratio_vector_cpu": vs_vec / c_vec / ref_cpu_rate,
        "vector_load_s": t_load,
    }
    print(
        f"\nsim N=20 L=4 40 s with writing, {episodes} episodes ({len(vector)} vector), "
        f"{vs} vehicle-steps per {episodes} episodes (20 Hz)\n"
        f"  stock env.step loop (1 process):     {ref_rate:9.0f} veh-steps/s\n"
        f"  road.step + FastRoad (1 process):    {figures['ours_1core_vs_per_s']:9.0f} veh-steps/s"
        f"  ({figures['ratio_1core']:.2f}x)\n"
        f"  road.step + FastRoad (2 processes):  {figures['ours_2core_vs_per_s']:9.0f} veh-steps/s"
        f"  ({figures['ratio_2core']:.2f}x, pool start-up included)\n"
        f"  vector engine (1 process):           {figures['vector_vs_per_s']:9.0f} veh-steps/s"
        f"  ({figures['ratio_vector']:.1f}x; kernels loaded once in {t_load:.2f} s, not timed)\n"
        f"  CPU time per vehicle-step (load-independent): "
        f"FastRoad {figures['ratio_1core_cpu']:.2f}x, vector {figures['ratio_vector_cpu']:.1f}x"
        f" the reference"
    )
    return figures


NAV_SECONDS = 10.0  # [s] of wall time per navigation variant


def _decisions_per_second(env: Any, seconds: float) -> tuple[float, int]:
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    steps, episode = 0, 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, terminated, truncated, _ = env.step(int(rng.integers(5)))
        steps += 1
        if terminated or truncated:
            episode += 1
            env.reset(seed=episode)
    return steps / (time.perf_counter() - start), steps


def run_nav(seconds: float = NAV_SECONDS) -> dict[str, float]:
    """Decisions/s of stock highway-v0 and of the vector navigation env; print and return."""
    import warnings

    from highway_env.envs.highway_env import HighwayEnv

    from stylepredict.nav.env import make_env
    from stylepredict.nav.settings import EnvSettings

    settings = EnvSettings(traffic="default", vehicles=20, simulation_frequency=15)
    mixed = EnvSettings(traffic="aggressive", vehicles=20, simulation_frequency=15)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        stock, n_stock = _decisions_per_second(
            HighwayEnv(config=settings.highway_config()), seconds
        )
    make_env(settings, seed=0, engine="vector").step(1)  # load the compiled kernels
    ours, n_ours = _decisions_per_second(make_env(settings, engine="vector"), seconds)
    ours_mixed, _ = _decisions_per_second(make_env(mixed, engine="vector"), seconds)
    figures = {
        "stock_dps": stock,
        "vector_dps": ours,
        "vector_mixed_dps": ours_mixed,
        "ratio": ours / stock,
        "ratio_mixed": ours_mixed / stock,
    }
    print(
        f"\nnav env n=20 L=4, 15 Hz simulation, 1 Hz decisions, random actions, "
        f"{seconds:g} s per variant\n"
        f"  stock highway-v0 (Road):          {stock:9.1f} decisions/s ({n_stock} decisions)\n"
        f"  vector env, default traffic:      {ours:9.1f} decisions/s  ({ours / stock:.1f}x,"
        f" {n_ours} decisions)\n"
        f"  vector env, mixed aggressive:     {ours_mixed:9.1f} decisions/s"
        f"  ({ours_mixed / stock:.1f}x)"
    )
    return figures


@pytest.mark.benchmark
def test_bench_nav_vector() -> None:
    figures = run_nav()
    assert figures["ratio"] > 0  # the figures are the result; identity: tests/sim/test_vector*


@pytest.mark.benchmark
def test_bench_sim() -> None:
    figures = run()
    assert figures["ratio_1core"] > 0  # the figures are the result; identity is asserted in run()


if __name__ == "__main__":
    run(int(sys.argv[1]) if len(sys.argv) > 1 else EPISODES)
    run_nav()
