"""The simulated study behind the tables: simulate every cell, ingest the logs, run the engine.

Simulated traffic enters through the same door as real logs (SPEC §9): each episode is written
as MCAP with its ground-truth sidecars and read back with ``stylepredict.ingest.ingest_file``.
With ``speed_matched_episodes`` the default cell is also simulated under the speed-matched
control (``sim.drivers.speed_matched_params``), for Table IV's speed-matched rows. The sizes
come from the report's presets (``stylepredict.report.presets.Preset``), read through
``StudySizes`` so that this layer does not import the report.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

import polars as pl

from stylepredict.engine.features import EngineParams, EngineResult, run_engine


class StudySizes(Protocol):
    """The sizes of one simulated study (``stylepredict.report.presets.Preset`` has them)."""

    @property
    def episodes(self) -> int:
        """Simulated episodes per (N, L) cell."""

    @property
    def duration(self) -> float:
        """Episode length [s]."""

    @property
    def epsilons(self) -> tuple[float, ...]:
        """Centrality noise values run on the default cell."""

    @property
    def default_vehicles(self) -> int:
        """N of the default cell."""

    @property
    def default_lanes(self) -> int:
        """L of the default cell."""

    @property
    def aggressive_share(self) -> float:
        """Share of aggressive drivers."""

    @property
    def speed_matched_episodes(self) -> int:
        """Episodes of the default cell under the speed-matched control (0: none)."""

    @property
    def workers(self) -> int:
        """Simulation processes (1: in this process)."""

    def settings(self) -> list[tuple[int, int]]:
        """The distinct (N, L) cells to simulate, the default one first."""


@dataclass
class SpeedMatched:
    """The default cell simulated under the speed-matched control, with the engine run.

    Attributes:
        tracks: the ingested tracks.
        labels: one row per agent.
        result: the noise-free engine result.
    """

    tracks: pl.DataFrame
    labels: pl.DataFrame
    result: EngineResult


@dataclass
class SimData:
    """The simulated episodes of one run, read back through ingestion, with the engine run.

    Attributes:
        tracks: (N, L) → tracks of that cell's episodes.
        labels: (N, L) → labels (one row per agent).
        maneuvers: (N, L) → ground-truth maneuver intervals.
        results: (N, L) → the noise-free engine result.
        noisy: ε → the engine result on the default cell with centrality noise ε.
        index: the simulator's episode index (one row per episode).
        seconds: wall time per stage.
        speed_matched: the speed-matched control on the default cell (``tracks``, ``labels``
            and ``result``), or None.
    """

    tracks: dict[tuple[int, int], pl.DataFrame]
    labels: dict[tuple[int, int], pl.DataFrame]
    maneuvers: dict[tuple[int, int], pl.DataFrame]
    results: dict[tuple[int, int], EngineResult]
    noisy: dict[float, EngineResult]
    index: pl.DataFrame
    seconds: dict[str, float] = field(default_factory=dict)
    speed_matched: SpeedMatched | None = None

    def all_tracks(self) -> pl.DataFrame:
        """Every cell's tracks stacked."""
        return pl.concat(list(self.tracks.values()), how="vertical_relaxed")

    def all_labels(self) -> pl.DataFrame:
        """Every cell's labels stacked."""
        return pl.concat(list(self.labels.values()), how="vertical_relaxed")

    def all_maneuvers(self) -> pl.DataFrame:
        """Every cell's maneuvers stacked."""
        return pl.concat(list(self.maneuvers.values()), how="vertical_relaxed")


def simulate_data(
    out_dir: str | Path,
    preset: StudySizes,
    seed: int = 0,
    params: EngineParams | None = None,
    progress: Callable[[str], None] | None = None,
) -> SimData:
    """Simulate every Table II cell, ingest the MCAP logs, run the engine.

    Args:
        out_dir: folder for the simulated logs (``out_dir/sim``).
        preset: the sizes.
        seed: first simulation seed of every cell (episode k uses ``seed + k``); the engine's
            noise uses ``seed`` too.
        params: engine parameters (default ``EngineParams()``).
        progress: called with one-line messages.

    Returns:
        The data.

    Raises:
        SimulationError: the simulator failed.
        IngestError: a written log could not be read back.
    """
    from stylepredict.ingest import ingest_file
    from stylepredict.sim.batch import scenario_jobs, simulate_batch
    from stylepredict.sim.recorder import ScenarioConfig

    say = progress or (lambda _msg: None)
    params = params or EngineParams()
    sim_dir = Path(out_dir) / "sim"
    seconds: dict[str, float] = {}
    jobs = []
    for n, n_lanes in preset.settings():
        config = ScenarioConfig(
            vehicles=n,
            lanes=n_lanes,
            aggressive_share=preset.aggressive_share,
            duration=preset.duration,
            name="tables",
        )
        jobs += scenario_jobs(config, preset.episodes, seed)
    say(f"simulating {len(jobs)} episodes ({len(preset.settings())} settings)")
    start = time.perf_counter()
    index = simulate_batch(jobs, sim_dir, workers=preset.workers, progress=False).sort("episode_id")
    seconds["simulate"] = time.perf_counter() - start

    start = time.perf_counter()
    tracks: dict[tuple[int, int], list[pl.DataFrame]] = {}
    labels: dict[tuple[int, int], list[pl.DataFrame]] = {}
    maneuvers: dict[tuple[int, int], list[pl.DataFrame]] = {}
    for row in index.iter_rows(named=True):
        cell = (int(row["vehicles"]), int(row["lanes"]))
        tracks.setdefault(cell, []).append(ingest_file(row["mcap"]).tracks)
        labels.setdefault(cell, []).append(pl.read_parquet(row["labels"]))
        maneuvers.setdefault(cell, []).append(pl.read_parquet(row["maneuvers"]))
    seconds["ingest"] = time.perf_counter() - start

    say("running the engine")
    start = time.perf_counter()
    stacked = {c: pl.concat(v, how="vertical_relaxed") for c, v in tracks.items()}
    results = {c: run_engine(t, params) for c, t in stacked.items()}
    default = (preset.default_vehicles, preset.default_lanes)
    noisy = {
        float(eps): run_engine(stacked[default], replace(params, centrality_noise=eps, seed=seed))
        for eps in preset.epsilons
    }
    seconds["engine"] = time.perf_counter() - start
    matched = None
    if preset.speed_matched_episodes > 0:
        say(f"simulating {preset.speed_matched_episodes} speed-matched episode(s)")
        start = time.perf_counter()
        matched = _speed_matched(sim_dir.parent / "sim-speed-matched", preset, seed, params)
        seconds["speed_matched"] = time.perf_counter() - start
    return SimData(
        tracks=stacked,
        labels={c: pl.concat(v, how="vertical_relaxed") for c, v in labels.items()},
        maneuvers={c: pl.concat(v, how="vertical_relaxed") for c, v in maneuvers.items()},
        results=results,
        noisy=noisy,
        index=index,
        seconds=seconds,
        speed_matched=matched,
    )


def _speed_matched(out: Path, preset: StudySizes, seed: int, params: EngineParams) -> SpeedMatched:
    """Simulate, ingest and run the engine on the speed-matched default cell."""
    from stylepredict.ingest import ingest_file
    from stylepredict.sim.batch import scenario_jobs, simulate_batch
    from stylepredict.sim.drivers import speed_matched_params
    from stylepredict.sim.recorder import ScenarioConfig

    config = ScenarioConfig(
        vehicles=preset.default_vehicles,
        lanes=preset.default_lanes,
        aggressive_share=preset.aggressive_share,
        duration=preset.duration,
        driver_params=speed_matched_params(),
        name="tables-speed-matched",
    )
    jobs = scenario_jobs(config, preset.speed_matched_episodes, seed)
    index = simulate_batch(jobs, out, workers=preset.workers, progress=False).sort("episode_id")
    tracks = pl.concat(
        [ingest_file(r["mcap"]).tracks for r in index.iter_rows(named=True)],
        how="vertical_relaxed",
    )
    labels = pl.concat(
        [pl.read_parquet(r["labels"]) for r in index.iter_rows(named=True)],
        how="vertical_relaxed",
    )
    return SpeedMatched(tracks=tracks, labels=labels, result=run_engine(tracks, params))
