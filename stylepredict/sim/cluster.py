"""Where fanned-out work runs: this process, a local process pool, or a Dask cluster's workers.

``open_executor`` yields a ``concurrent.futures.Executor`` (or None for "run here, one job after
the other"): a ``ProcessPoolExecutor`` with the ``spawn`` start method for local workers, or the
``concurrent.futures`` face of a ``distributed.Client`` connected to an existing ``dask
scheduler`` (``Client.get_executor``), whose tasks run on that scheduler's workers. Callers
submit top-level functions and collect results in submission order, so what they compute does
not depend on where it ran.

A Dask worker writes files where the caller asked: the paths sent to it are absolute, and the
workers must see the same file system (one machine, or a shared mount).

The scheduler must answer within ``CONNECT_TIMEOUT_S`` (10 s), or within Dask's own connect
timeout where the environment sets it (``DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT``, e.g.
``60s`` for a scheduler across a slow link). An address with no port or no ``host:port`` form
(``foo``) is refused before any client is made: ``distributed.Client`` fails on it only half
made, and its ``__del__`` then waits 20 s to close it.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager
from typing import Any

from stylepredict.sim.recorder import SimulationError

CONNECT_TIMEOUT_S = 10  # [s] to reach the Dask scheduler before giving up
CONNECT_TIMEOUT_ENV = "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT"  # Dask's own setting


def connect_timeout_s() -> float:
    """How long to wait for the Dask scheduler [s]: Dask's connect timeout where the
    environment sets it (``CONNECT_TIMEOUT_ENV``, read as Dask reads it), else
    ``CONNECT_TIMEOUT_S``.

    Raises:
        SimulationError: the variable holds no duration.
    """
    raw = os.environ.get(CONNECT_TIMEOUT_ENV, "").strip()
    if not raw:
        return float(CONNECT_TIMEOUT_S)
    from dask.utils import parse_timedelta

    try:
        value = parse_timedelta(raw, "s")
    except (TypeError, ValueError, KeyError) as exc:
        raise SimulationError(f"{CONNECT_TIMEOUT_ENV}={raw!r} is no duration: {exc}") from None
    if value is None or not value > 0:
        raise SimulationError(f"{CONNECT_TIMEOUT_ENV}={raw!r} must be a positive duration")
    return float(value)


def worker_name() -> str:
    """Who runs the calling code: the Dask worker's address, else ``pid:<process id>``."""
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):  # ValueError: not inside a Dask worker task
        return f"pid:{os.getpid()}"


def check_scheduler_address(address: str) -> None:
    """Refuse a scheduler address that names no host and port (``tcp://host:port``; a bare
    ``host:port`` takes Dask's default scheme).

    Raises:
        SimulationError: no port, a port that is no number, or an unknown scheme.
    """
    from distributed.comm.addressing import get_address_host_port

    try:
        get_address_host_port(address)
    except (ValueError, TypeError) as exc:
        message = " ".join(str(exc).split())
        raise SimulationError(
            f"{address!r} is no Dask scheduler address: {message} (give tcp://host:port)"
        ) from None


@contextmanager
def open_executor(dask_address: str | None = None, workers: int = 1) -> Iterator[Executor | None]:
    """The executor fanned-out jobs are submitted to.

    Args:
        dask_address: ``tcp://host:port`` of a running ``dask scheduler``; its workers run the
            jobs (``workers`` is then ignored).
        workers: local worker processes when no Dask address is given; 1 yields None (the
            caller runs the jobs in this process).

    Yields:
        The executor, or None.

    Raises:
        SimulationError: ``workers`` < 1, an address with no ``host:port``, or the scheduler
            cannot be reached.
    """
    if dask_address:
        from distributed import Client

        check_scheduler_address(dask_address)
        timeout = connect_timeout_s()
        try:
            client = Client(dask_address, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            message = " ".join(str(exc).split())
            raise SimulationError(
                f"cannot reach the Dask scheduler at {dask_address}: {message}"
            ) from None
        try:
            yield client.get_executor(pure=False)
        finally:
            client.close()
        return
    if workers < 1:
        raise SimulationError(f"workers must be >= 1, got {workers}")
    if workers == 1:
        yield None
        return
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        yield pool


def map_ordered(
    executor: Executor | None, fn: Callable[..., Any], jobs: Sequence[tuple[Any, ...]]
) -> list[Any]:
    """``[fn(*job) for job in jobs]``, on ``executor``'s workers when given.

    Every job is submitted at once; the results come back in the order of ``jobs``. When one
    job fails, the jobs not yet started are cancelled and its exception is raised.
    """
    if executor is None:
        return [fn(*job) for job in jobs]
    futures = [executor.submit(fn, *job) for job in jobs]
    try:
        return [f.result() for f in futures]
    except BaseException:
        for f in futures:
            f.cancel()
        raise
