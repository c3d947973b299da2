"""The simulated study behind the tables: simulate every cell, ingest the logs, run the engine.

Simulated traffic enters through the same door as real logs (SPEC §9): each episode is written
as MCAP with its ground-truth sidecars and read back with ``stylepredict.ingest.ingest_file``.
With ``speed_matched_episodes`` the default cell is also simulated under the speed-matched
control (``sim.drivers.speed_matched_params``), for Table IV's speed-matched rows. The sizes
come from the report's presets (``stylepredict.report.presets.Preset``), read through
``StudySizes`` so that this layer does not import the report.


The work fans out: episodes (``sim.batch.simulate_batch``) and then one task per cell (ingest
its logs, run the engine; one more per noise level ε on the default cell) run on the executor
of ``sim.cluster.open_executor`` — local worker processes, or a Dask cluster's workers. Each task
is the same call a single process makes, collected in the same order, so the data do not depend
on where they ran. ``combined_result`` joins the per-cell engine results into the result of the
engine on all cells at once (the engine treats each episode on its own), without computing it
again.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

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
    executor: Executor | None = None,
) -> SimData:
    """Simulate every Table II cell, ingest the MCAP logs, run the engine.

    Args:
        out_dir: folder for the simulated logs (``out_dir/sim``).
        preset: the sizes.
        seed: first simulation seed of every cell (episode k uses ``seed + k``); the engine's
            noise uses ``seed`` too.
        params: engine parameters (default ``EngineParams()``).
        progress: called with one-line messages.
        executor: where the episodes and the per-cell tasks run (default: ``preset.workers``
            local processes; see ``stylepredict.sim.cluster.open_executor``).

    Returns:
        The data.

    Raises:
        SimulationError: the simulator failed, or the Dask scheduler cannot be reached.
        IngestError: a written log could not be read back.
    """
    from stylepredict.sim.cluster import open_executor

    if executor is not None:
        return _simulate_data(out_dir, preset, seed, params, progress, executor)
    with open_executor(None, preset.workers) as local:
        return _simulate_data(out_dir, preset, seed, params, progress, local)


def _simulate_data(
    out_dir: str | Path,
    preset: StudySizes,
    seed: int,
    params: EngineParams | None,
    progress: Callable[[str], None] | None,
    executor: Executor | None,
) -> SimData:
    """``simulate_data`` on an open executor (None: in this process)."""
    from stylepredict.sim.batch import scenario_jobs, simulate_batch
    from stylepredict.sim.cluster import map_ordered
    from stylepredict.sim.recorder import ScenarioConfig

    say = progress or (lambda _msg: None)
    params = params or EngineParams()
    sim_dir = Path(out_dir).absolute() / "sim"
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
    index = _simulate(simulate_batch, jobs, sim_dir, executor)
    seconds["simulate"] = time.perf_counter() - start

    say("ingesting the logs and running the engine")
    start = time.perf_counter()
    cells: dict[tuple[int, int], list[dict[str, Any]]] = {}
    for row in index.iter_rows(named=True):
        cells.setdefault((int(row["vehicles"]), int(row["lanes"])), []).append(row)
    default = (preset.default_vehicles, preset.default_lanes)
    tasks: list[tuple[Any, ...]] = [(rows, params, True) for rows in cells.values()]
    tasks += [
        (cells[default], replace(params, centrality_noise=eps, seed=seed), False)
        for eps in preset.epsilons
    ]
    outputs = map_ordered(executor, cell_study, tasks)
    done = dict(zip(cells, outputs[: len(cells)], strict=True))
    noisy = {
        float(eps): out[3] for eps, out in zip(preset.epsilons, outputs[len(cells) :], strict=True)
    }
    seconds["engine"] = time.perf_counter() - start
    matched = None
    if preset.speed_matched_episodes > 0:
        say(f"simulating {preset.speed_matched_episodes} speed-matched episode(s)")
        start = time.perf_counter()
        matched = _speed_matched(
            sim_dir.parent / "sim-speed-matched", preset, seed, params, executor
        )
        seconds["speed_matched"] = time.perf_counter() - start
    return SimData(
        tracks={c: out[0] for c, out in done.items()},
        labels={c: out[1] for c, out in done.items()},
        maneuvers={c: out[2] for c, out in done.items()},
        results={c: out[3] for c, out in done.items()},
        noisy=noisy,
        index=index,
        seconds=seconds,
        speed_matched=matched,
    )


def _simulate(
    simulate_batch: Callable[..., pl.DataFrame],
    jobs: list[Any],
    out: Path,
    executor: Executor | None,
) -> pl.DataFrame:
    """The episode index of ``jobs`` simulated on ``executor`` (None: in this process)."""
    workers = 1 if executor is None else None
    return simulate_batch(jobs, out, workers=workers, progress=False, executor=executor).sort(
        "episode_id"
    )


def cell_study(
    rows: Sequence[dict[str, Any]], params: EngineParams, with_data: bool
) -> tuple[pl.DataFrame | None, pl.DataFrame | None, pl.DataFrame | None, EngineResult]:
    """Ingest one cell's episodes and run the engine on them (a worker task).

    Args:
        rows: the cell's rows of the episode index (``mcap``, ``labels``, ``maneuvers``), in
            episode order.
        params: engine parameters.
        with_data: also return the tracks, labels and maneuvers (False: only the result).

    Returns:
        ``(tracks, labels, maneuvers, result)``; the first three None without ``with_data``.

    Raises:
        IngestError: a log could not be read back.
    """
    from stylepredict.ingest import ingest_file

    tracks = pl.concat([ingest_file(r["mcap"]).tracks for r in rows], how="vertical_relaxed")
    result = run_engine(tracks, params)
    if not with_data:
        return None, None, None, result
    labels = pl.concat([pl.read_parquet(r["labels"]) for r in rows], how="vertical_relaxed")
    maneuvers = pl.concat([pl.read_parquet(r["maneuvers"]) for r in rows], how="vertical_relaxed")
    return tracks, labels, maneuvers, result


def combined_result(
    parts: Sequence[EngineResult], tracks: Sequence[pl.DataFrame], params: EngineParams
) -> EngineResult:
    """The engine's result on all ``tracks`` stacked, from its results on each part.

    The engine treats each episode on its own unless α is chosen by GCV (over all series) or
    position noise is drawn (over the whole table); then, or when the parts' episodes are not
    in sorted order one part after the other, the engine is run again on the stacked tracks.
    Otherwise the parts are stacked as the engine would have produced them: every table in
    the order of its sort, the segment ids numbered on, the style summary style by style.

    Args:
        parts: noise-free engine results, one per part, in the order of ``tracks``.
        tracks: the parts' tracks.
        params: the parameters the parts were run with.

    Returns:
        The result (equal to ``run_engine(pl.concat(tracks), params)``; tested).
    """
    from stylepredict.engine.styles import STYLES

    bounds = [
        (p.features["episode_id"].min(), p.features["episode_id"].max())
        for p in parts
        if p.features.height
    ]
    ordered = all(bounds[k][1] < bounds[k + 1][0] for k in range(len(bounds) - 1))  # type: ignore[operator]
    independent = (
        params.alpha_rule() != "gcv" and not params.position_noise and not params.centrality_noise
    )
    if not (ordered and independent and parts and all(p.params == params for p in parts)):
        return run_engine(pl.concat(list(tracks), how="vertical_relaxed"), params)
    polys, offset = [], 0
    for p in parts:
        polys.append(p.polynomials.with_columns(pl.col("segment") + offset))
        if p.polynomials.height:
            offset += int(p.polynomials["segment"].max()) + 1  # type: ignore[arg-type]
    summary = pl.concat([p.summary for p in parts], how="vertical_relaxed")
    order = {style: k for k, style in enumerate(STYLES)}
    summary = summary.with_columns(
        pl.col("style").replace_strict(order, return_dtype=pl.Int64).alias("_style")
    )
    summary = summary.sort("_style", maintain_order=True).drop("_style")
    rates: dict[str, float] = {}
    for p in parts:
        rates.update(p.rates)
    return EngineResult(
        params,
        pl.concat([p.centrality for p in parts], how="vertical_relaxed"),
        pl.concat(polys, how="vertical_relaxed"),
        pl.concat([p.styles for p in parts], how="vertical_relaxed"),
        summary,
        pl.concat([p.features for p in parts], how="vertical_relaxed"),
        parts[0].alpha,
        rates,
    )


def _speed_matched(
    out: Path, preset: StudySizes, seed: int, params: EngineParams, executor: Executor | None
) -> SpeedMatched:
    """Simulate, ingest and run the engine on the speed-matched default cell."""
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
    index = _simulate(simulate_batch, jobs, out, executor)
    rows = list(index.iter_rows(named=True))
    if executor is None:
        tracks, labels, _, result = cell_study(rows, params, True)
    else:
        tracks, labels, _, result = executor.submit(cell_study, rows, params, True).result()
    assert tracks is not None and labels is not None
    return SpeedMatched(tracks=tracks, labels=labels, result=result)
