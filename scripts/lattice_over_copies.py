"""How long a road can one episode hold before the learned lane lattice drifts?

Usage: python scripts/lattice_over_copies.py

The highway check's speed layout (``highway_check.side_by_side``): copies of one simulated
highway episode (seed 300, 101 vehicles, 5 lanes, 180 s, rotated by −117°) 20 km apart along
one road, in one episode. For 1, 2, 3, 5 and 10 copies, the lane model's lattice width, its
fit ``R`` and whether it is confident. Results in docs/DETECTION.md, *Highway-scale check*
(the correction below the speed table).
"""

from __future__ import annotations

from highway_check import rotate, side_by_side  # scripts/ is on sys.path when this runs

from stylepredict.detection.lanes import lane_model
from stylepredict.detection.signals import compute_signals
from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

ANGLE_DEG = -117.0


def main() -> None:
    config = ScenarioConfig(vehicles=100, lanes=5, duration=180.0, name="highway")
    road = rotate(
        simulate_episode(config, seed=300, engine="vector").tracks, ANGLE_DEG, 3e3, -1.5e3
    )
    print("| copies (agents) | lattice width [m] | R | confident |\n|---|---|---|---|")
    for copies in (1, 2, 3, 5, 10):
        tracks = side_by_side(road, copies, ANGLE_DEG)
        for lanes in lane_model(compute_signals(tracks)).lanes:
            agents = tracks["agent_id"].n_unique()
            print(
                f"| {copies} ({agents}) | {lanes.width:.2f} | {lanes.resultant:.3f} | "
                f"{'yes' if lanes.confident else 'no'} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
