"""Many episodes on both cores: one scenario × K seeds, or the paper's Table II grid.

Episodes run in worker processes (``concurrent.futures.ProcessPoolExecutor`` with the ``spawn``
start method, so nothing depends on fork-inherited state; the worker function is a top-level
function that re-imports highway-env), or on the workers of a Dask cluster (``dask_address``, or
an executor from ``stylepredict.sim.cluster.open_executor``). Each worker simulates one episode
and writes its MCAP and sidecars itself, so only a small summary crosses the process boundary.
Episode k of a scenario uses seed ``seed + k``; the result does not depend on the number of
workers or on where they run.

The parent writes ``<out>/episodes.parquet`` (one row per episode: id, seed, scenario, paths,
counts, wall time, the worker that ran it), the index a sweep's evaluation starts from.

Episodes are simulated by ``DEFAULT_ENGINE`` (the vector simulator, checked against highway-env
in tests/sim/test_vector*.py) unless ``engine="highway-env"`` is asked for.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from dataclasses import replace
from pathlib import Path
from typing import Any

import polars as pl

from stylepredict.sim.cluster import open_executor, worker_name
from stylepredict.sim.recorder import (
    ENGINES,
    Engine,
    ScenarioConfig,
    SimulationError,
    simulate_episode,
)

TABLE2_VEHICLES: tuple[int, ...] = (5, 13, 20, 25)  # the paper's Table II density axis N
TABLE2_LANES: tuple[int, ...] = (2, 4, 6, 8)  # the paper's Table II lanes axis L
INDEX_FILE = "episodes.parquet"
DEFAULT_ENGINE: Engine = "vector"  # the faster simulator; same start states and dynamics

INDEX_SCHEMA: dict[str, pl.DataType] = {
    "episode_id": pl.String(),
    "seed": pl.Int64(),
    "vehicles": pl.Int32(),
    "lanes": pl.Int32(),
    "aggressive_share": pl.Float64(),
    "duration": pl.Float64(),
    "n_agents": pl.Int32(),
    "n_aggressive": pl.Int32(),
    "n_maneuvers": pl.Int32(),
    "n_crashed": pl.Int32(),
    "sim_steps": pl.Int64(),
    "wall_s": pl.Float64(),
    "mcap": pl.String(),
    "labels": pl.String(),
    "maneuvers": pl.String(),
    "worker": pl.String(),
}

Job = tuple[ScenarioConfig, int]


def default_workers() -> int:
    """Both cores of the project's machine: ``min(2, cpu_count)``."""
    return max(1, min(2, os.cpu_count() or 1))


def scenario_jobs(config: ScenarioConfig, episodes: int, seed: int) -> list[Job]:
    """K episodes of one scenario: seeds ``seed, seed + 1, ...``.

    Raises:
        SimulationError: ``episodes`` < 1.
    """
    if episodes < 1:
        raise SimulationError(f"episodes must be >= 1, got {episodes}")
    config.validate()
    return [(config, seed + k) for k in range(episodes)]


def grid_jobs(
    base: ScenarioConfig,
    episodes: int,
    seed: int,
    vehicles: Sequence[int] = TABLE2_VEHICLES,
    lanes: Sequence[int] = TABLE2_LANES,
) -> list[Job]:
    """The Table II grid: every (N, L) cell with ``episodes`` seeds each.

    Each cell uses seeds ``seed, seed + 1, ...``; ids differ by N and L.

    Raises:
        SimulationError: an empty axis or a bad value.
    """
    if not vehicles or not lanes:
        raise SimulationError("the sweep needs at least one vehicles value and one lanes value")
    jobs: list[Job] = []
    for n in vehicles:
        for n_lanes in lanes:
            jobs.extend(
                scenario_jobs(replace(base, vehicles=int(n), lanes=int(n_lanes)), episodes, seed)
            )
    return jobs


def run_job(job: Job, out_dir: str, engine: Engine = DEFAULT_ENGINE) -> dict[str, Any]:
    """Simulate and write one episode (the worker function; top level so ``spawn`` finds it).

    Args:
        job: the (scenario, seed) pair.
        out_dir: the output folder.
        engine: ``"vector"`` or ``"highway-env"``.

    Returns:
        One row of the index table (``worker``: the Dask worker's address, or ``pid:<id>``).
    """
    config, seed = job
    start = time.perf_counter()
    episode = simulate_episode(config, seed, engine=engine)
    paths = episode.write(out_dir)
    labels = episode.labels
    return {
        "episode_id": episode.episode_id,
        "seed": int(seed),
        "vehicles": config.vehicles,
        "lanes": config.lanes,
        "aggressive_share": config.aggressive_share,
        "duration": config.duration,
        "n_agents": labels.height,
        "n_aggressive": int((labels["behavior"] == "aggressive").sum()),
        "n_maneuvers": episode.maneuvers.height,
        "n_crashed": int(labels["crashed"].sum()),
        "sim_steps": episode.sim_steps,
        "wall_s": time.perf_counter() - start,
        "mcap": str(paths["mcap"]),
        "labels": str(paths["labels"]),
        "maneuvers": str(paths["maneuvers"]),
        "worker": worker_name(),
    }


def simulate_batch(
    jobs: Iterable[Job],
    out_dir: str | Path,
    *,
    workers: int | None = None,
    progress: bool | Callable[[dict[str, Any]], None] = True,
    engine: Engine = DEFAULT_ENGINE,
    dask_address: str | None = None,
    executor: Executor | None = None,
) -> pl.DataFrame:
    """Simulate and write every job; return (and write) the episode index.

    Args:
        jobs: (scenario, seed) pairs (``scenario_jobs`` / ``grid_jobs``).
        out_dir: the folder for ``<id>.mcap``, sidecars and ``episodes.parquet``.
        workers: processes (default ``default_workers()``); 1 runs in this process.
        progress: True for a rich progress bar on stderr, False for none, or a callback called
            with each finished episode's index row.
        engine: the simulator, ``"vector"`` (default) or ``"highway-env"``.
        dask_address: ``tcp://host:port`` of a ``dask scheduler`` whose workers simulate the
            episodes (they must see ``out_dir``; ``workers`` is then ignored).
        executor: an open executor to submit the episodes to (overrides ``workers`` and
            ``dask_address``), e.g. one shared by several batches.

    Returns:
        The index table (``INDEX_SCHEMA``), sorted by episode id.

    Raises:
        SimulationError: no jobs, duplicate episode ids, an unknown engine, an episode
            failed, or the Dask scheduler cannot be reached.
    """
    job_list = list(jobs)
    if not job_list:
        raise SimulationError("nothing to simulate (no jobs)")
    ids = [cfg.episode_id(seed) for cfg, seed in job_list]
    if len(set(ids)) != len(ids):
        raise SimulationError("two jobs would write the same episode id (same scenario and seed)")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SimulationError(f"cannot create output folder {out}: {exc}") from exc
    if engine not in ENGINES:
        raise SimulationError(f"engine must be one of {ENGINES}, got {engine!r}")
    n_workers = default_workers() if workers is None else int(workers)
    if n_workers < 1:
        raise SimulationError(f"workers must be >= 1, got {workers}")

    rows: list[dict[str, Any]] = []
    callback = progress if callable(progress) else None
    bar: Any = None
    task: Any = None
    if progress is True:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        bar = Progress(
            TextColumn("simulate"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            transient=False,
        )
        bar.start()
        task = bar.add_task("episodes", total=len(job_list))

    def done(row: dict[str, Any]) -> None:
        rows.append(row)
        if bar is not None:
            bar.advance(task)
        if callback is not None:
            callback(row)

    remote = str(out.absolute())  # a Dask worker may run in another folder
    try:
        if executor is not None:
            _run_on(executor, job_list, remote, engine, done)
        elif dask_address:
            with open_executor(dask_address) as cluster:
                assert cluster is not None
                _run_on(cluster, job_list, remote, engine, done)
        elif n_workers == 1 or len(job_list) == 1:
            for job in job_list:
                done(run_job(job, str(out), engine))
        else:
            with open_executor(None, n_workers) as pool:
                assert pool is not None
                _run_on(pool, job_list, str(out), engine, done)
    finally:
        if bar is not None:
            bar.stop()
    index = pl.DataFrame(rows, schema=INDEX_SCHEMA).sort("episode_id")
    index.write_parquet(out / INDEX_FILE)
    return index


def _run_on(
    executor: Executor,
    job_list: list[Job],
    out: str,
    engine: Engine,
    done: Callable[[dict[str, Any]], None],
) -> None:
    """Submit every job to ``executor``; call ``done`` with each row as it finishes."""
    pending: set[Future[dict[str, Any]]] = {
        executor.submit(run_job, job, out, engine) for job in job_list
    }
    try:
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                done(fut.result())
    except BaseException:
        for fut in pending:  # one failed episode stops the batch without waiting
            fut.cancel()
        raise
