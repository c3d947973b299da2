"""Simulation speed: vehicle-steps per second, ours vs highway-env's stock ``env.step`` loop.

Scenario: N = 20 other vehicles (+ the ego), L = 4 lanes, 40 s episodes, 20 Hz integration,
recording at 10 Hz. Measured in the same run:

- reference: highway-env's stock loop — ``env.step(IDLE)`` at 10 Hz (two 20 Hz simulation steps
  each, observation and reward built every call) on highway-env's stock ``Road``, one process;
- ours, one process: ``road.act(); road.step(dt)`` on ``FastRoad``, no observation;
- ours, both cores: the same in a 2-process ``spawn`` pool (pool start-up included).

The recorded tracks, labels and maneuvers of every episode must be identical across the three.
Wall-clock ratios suffer on a shared machine; the CPU-time ratio of the single-process variants
is printed as well.

Run: ``.venv/bin/pytest -m benchmark -s -p no:cacheprovider benchmarks/bench_sim.py``
or ``.venv/bin/python benchmarks/bench_sim.py [episodes]``.
"""

from __future__ import annotations

import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from functools import partial

import pytest

from stylepredict.sim.recorder import ScenarioConfig, SimEpisode, simulate_episode

CONFIG = ScenarioConfig(vehicles=20, lanes=4, aggressive_share=0.3, duration=40.0)
EPISODES = 6


def _vehicle_steps(episodes: list[SimEpisode]) -> int:
    return sum(ep.labels.height * ep.sim_steps for ep in episodes)


def run(episodes: int = EPISODES) -> dict[str, float]:
    """Run the three variants on ``episodes`` seeds; print and return the figures."""
    seeds = list(range(episodes))
    t0, c0 = time.perf_counter(), time.process_time()
    reference = [simulate_episode(CONFIG, s, stepping="env", fast_road=False) for s in seeds]
    t_ref, c_ref = time.perf_counter() - t0, time.process_time() - c0

    t0, c0 = time.perf_counter(), time.process_time()
    fast = partial(simulate_episode, CONFIG)  # picklable for spawn workers
    one_core = [fast(s) for s in seeds]
    t_one, c_one = time.perf_counter() - t0, time.process_time() - c0

    t0 = time.perf_counter()
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=2, mp_context=ctx) as pool:
        two_core = list(pool.map(fast, seeds))
    t_two = time.perf_counter() - t0

    for ref, a, b in zip(reference, one_core, two_core, strict=True):
        for other in (a, b):
            assert other.tracks.equals(ref.tracks), ref.episode_id
            assert other.labels.equals(ref.labels), ref.episode_id
            assert other.maneuvers.equals(ref.maneuvers), ref.episode_id

    vs = _vehicle_steps(reference)
    figures = {
        "episodes": float(episodes),
        "vehicle_steps": float(vs),
        "reference_vs_per_s": vs / t_ref,
        "ours_1core_vs_per_s": vs / t_one,
        "ours_2core_vs_per_s": vs / t_two,
        "ratio_1core": t_ref / t_one,
        "ratio_2core": t_ref / t_two,
        "ratio_1core_cpu": c_ref / c_one,
    }
    print(
        f"\nsim N=20 L=4 40 s, {episodes} episodes, {vs} vehicle-steps (20 Hz), output identical\n"
        f"  stock env.step loop (1 process):     {figures['reference_vs_per_s']:9.0f} veh-steps/s\n"
        f"  road.step + FastRoad (1 process):    {figures['ours_1core_vs_per_s']:9.0f} veh-steps/s"
        f"  ({figures['ratio_1core']:.2f}x)\n"
        f"  road.step + FastRoad (2 processes):  {figures['ours_2core_vs_per_s']:9.0f} veh-steps/s"
        f"  ({figures['ratio_2core']:.2f}x, pool start-up included)\n"
        f"  CPU time per process (load-independent): reference {c_ref:.1f} s, ours {c_one:.1f} s"
        f"  ({figures['ratio_1core_cpu']:.2f}x)"
    )
    return figures


@pytest.mark.benchmark
def test_bench_sim() -> None:
    figures = run()
    assert figures["ratio_1core"] > 0  # the figures are the result; identity is asserted in run()


if __name__ == "__main__":
    run(int(sys.argv[1]) if len(sys.argv) > 1 else EPISODES)
