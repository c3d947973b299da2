"""Task runners and fan-out: every task of a flow runs on the runner the user asked for.

Thread pool (capped at ``DEFAULT_WORKERS``) by default; ``dask_address`` (an existing
``dask scheduler``) or ``dask_local`` (a local cluster of processes) switch to prefect-dask's
``DaskTaskRunner``. The flows fan out inside one flow (no subflows), so the runner set on the
flow the user called is the one every task uses.
"""

from __future__ import annotations

from typing import Any

from prefect.futures import wait
from prefect.task_runners import ThreadPoolTaskRunner

DEFAULT_WORKERS = 2  # the machine's cores; decoding and the engine are mostly GIL-bound numpy


def task_runner(
    dask_address: str | None = None, dask_local: bool = False, max_workers: int = DEFAULT_WORKERS
) -> Any:
    """The task runner: thread pool, or Dask (an existing scheduler, or a local cluster)."""
    if dask_address or dask_local:
        from prefect_dask.task_runners import DaskTaskRunner

        if dask_address:
            return DaskTaskRunner(address=dask_address)
        return DaskTaskRunner(
            cluster_kwargs={
                "n_workers": max_workers,
                "threads_per_worker": 1,
                "dashboard_address": None,
            }
        )
    return ThreadPoolTaskRunner(max_workers=max_workers)


def results(
    futures: list[Any], inputs: list[str] | None = None
) -> tuple[list[dict[str, Any]], list[tuple[str, str]]]:
    """Results of finished futures, and ``(input, error)`` for the ones that failed."""
    wait(futures)
    ok, failed = [], []
    for i, fut in enumerate(futures):
        if fut.state.is_completed():
            ok.append(fut.result())
            continue
        try:
            fut.result()
        except Exception as exc:
            name = inputs[i] if inputs is not None else "?"
            failed.append((name, " ".join(str(exc).split())))
    return ok, failed
