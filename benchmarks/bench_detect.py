"""Detection speed: events for 100 agents against real time, beside the paper detector.

Run: ``.venv/bin/pytest -m benchmark -s -p no:cacheprovider benchmarks/bench_detect.py`` or
``python benchmarks/bench_detect.py``. Prints the real-time factor (seconds of traffic
per second of computation) of the kinematic, the lanes, the learned and the paper's SLE-argmax
detector on the same simulated episode, and the ratios to the paper detector; and the lanes
detector without its road-path check (``RoadPathParams(share=0)``) and with one lattice phase
for the whole road (``LaneModelParams(phase_window_m=0)``), for the costs of the check and of
the phase along the road. Not a timed test.
"""

from __future__ import annotations

import time

import pytest

from stylepredict.detection import detect
from stylepredict.detection.api import DetectParams
from stylepredict.detection.lanes import LaneModelParams
from stylepredict.detection.road_paths import RoadPathParams
from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

AGENTS = 100  # vehicles in view, the ego included
DURATION_S = 60.0  # [s] of simulated traffic
REPEATS = 3  # best of


def _best(fn: object, repeats: int = REPEATS) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()  # type: ignore[operator]
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> dict[str, float]:
    ep = simulate_episode(ScenarioConfig(vehicles=AGENTS - 1, duration=DURATION_S), seed=0)
    tracks = ep.tracks
    # one untimed call of each detector: numba's kernels are compiled or loaded from its cache,
    # and the modules imported (lazily since the package's lazy re-exports), outside the timing
    for name in ("kinematic", "lanes", "learned", "paper"):
        detect(tracks, detector=name)
    kin = _best(lambda: detect(tracks, detector="kinematic"))
    lanes = _best(lambda: detect(tracks, detector="lanes"))
    no_paths = DetectParams(road_paths=RoadPathParams(share=0.0))
    lanes_plain = _best(lambda: detect(tracks, detector="lanes", params=no_paths))
    one_phase = DetectParams(lanes=LaneModelParams(phase_window_m=0.0))
    lanes_flat = _best(lambda: detect(tracks, detector="lanes", params=one_phase))
    learned = _best(lambda: detect(tracks, detector="learned"))
    paper = _best(lambda: detect(tracks, detector="paper"))
    agents = tracks["agent_id"].n_unique()
    print(f"{agents} agents, {DURATION_S:.0f} s of traffic, {tracks.height} rows")
    print(f"kinematic: {kin:.3f} s  = {DURATION_S / kin:.0f}x real time")
    print(f"lanes:     {lanes:.3f} s  = {DURATION_S / lanes:.0f}x real time")
    print(f"lanes, no road paths: {lanes_plain:.3f} s  = {DURATION_S / lanes_plain:.0f}x")
    print(f"lanes, one phase: {lanes_flat:.3f} s  = {DURATION_S / lanes_flat:.0f}x")
    print(f"learned:   {learned:.3f} s  = {DURATION_S / learned:.0f}x real time")
    print(f"paper:     {paper:.3f} s  = {DURATION_S / paper:.0f}x real time")
    print(f"ratio kinematic / paper speed: {paper / kin:.1f}")
    print(f"ratio lanes / paper speed: {paper / lanes:.1f}")
    print(f"ratio learned / paper speed: {paper / learned:.1f}")
    print(f"ratio lanes / lanes without the road-path check, speed: {lanes_plain / lanes:.2f}")
    print(f"ratio lanes / lanes with one phase for the road, speed: {lanes_flat / lanes:.2f}")
    return {
        "kinematic_x_realtime": DURATION_S / kin,
        "lanes_x_realtime": DURATION_S / lanes,
        "learned_x_realtime": DURATION_S / learned,
        "paper_x_realtime": DURATION_S / paper,
    }


@pytest.mark.benchmark
def test_detect_speed() -> None:
    figures = main()
    assert figures["kinematic_x_realtime"] > 1.0  # faster than real time, at the very least
    assert figures["lanes_x_realtime"] > 1.0
    assert figures["learned_x_realtime"] > 1.0


if __name__ == "__main__":
    main()
