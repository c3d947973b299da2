"""Does the file route give the events of the direct route on noisy highway traffic?

Usage: python scripts/cli_route_check.py

`stylepredict detect FILE` reads a CSV through ``read_tracks`` (plausibility filter,
resampling); the highway check calls ``detect`` on the table. One highway-check episode
(seed 300, 101 vehicles, 5 lanes, 180 s, rotated by −117°) with white position noise of 0.3
and 0.5 m, velocities dropped, is detected both ways and scored against the simulator's
references. Results in docs/DETECTION.md, *Inputs as a user writes them*.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import polars as pl

from stylepredict.detection import detect
from stylepredict.detection.reference import simulator_references
from stylepredict.detection.scoring import score_events
from stylepredict.engine.noise import add_position_noise
from stylepredict.sim.recorder import ScenarioConfig, simulate_episode
from stylepredict.tracks import read_tracks
from stylepredict.tracks.plausibility import ImplausibleDataError, Limits, using_limits


def main() -> None:
    from highway_check import rotate  # scripts/ is on sys.path when this script runs

    config = ScenarioConfig(vehicles=101, lanes=5, duration=180.0, name="hw")
    episode = simulate_episode(config, seed=300, engine="vector")
    refs = simulator_references(episode.tracks, episode.maneuvers)
    clean = rotate(episode.tracks, -117.0, 3e3, -1.5e3)
    no_velocity = [pl.lit(None, pl.Float64).alias("vx"), pl.lit(None, pl.Float64).alias("vy")]
    for sigma in (0.3, 0.5):
        noisy = add_position_noise(clean, sigma, seed=1).with_columns(no_velocity)
        direct = detect(noisy, styles=("lane_change",))
        path = Path(tempfile.gettempdir()) / f"cli_route_{sigma}.csv"
        noisy.select("episode_id", "agent_id", "t", "x", "y").write_csv(path)
        read, report = read_tracks(path)
        via = detect(read, styles=("lane_change",))
        a = score_events(direct, refs, noisy, "lane_change")
        b = score_events(via, refs, read, "lane_change")
        print(
            f"σ = {sigma} m: read_tracks dropped {report.summary()}; "
            f"direct {direct.height} events, recall {a.recall:.3f}, precision {a.precision:.3f}; "
            f"via CSV {via.height} events, recall {b.recall:.3f}, precision {b.precision:.3f}"
        )
        # the control: the plausibility filter's fixed 1 m slack alone (before noise_factor)
        try:
            with using_limits(Limits(noise_factor=1e-9)):
                _, fixed = read_tracks(path)
            print(f"  fixed slack only: dropped {fixed.summary()}")
        except ImplausibleDataError as exc:
            print(f"  fixed slack only: refused ({str(exc)[:110]}...)")


if __name__ == "__main__":
    main()
