"""Fan-out on a real Dask cluster: ``dask scheduler`` and two ``dask worker`` processes on
127.0.0.1; the pipeline's ingest and features tasks must run on those workers."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from real_servers import dask_cluster as start_dask_cluster

from stylepredict.commands.flows import load_flows

pytestmark = pytest.mark.integration

N_WORKERS = 2


@pytest.fixture()
def dask_cluster(tmp_path: Path) -> Iterator[dict[str, Any]]:
    """A scheduler and ``N_WORKERS`` single-threaded workers, each its own process group."""
    with start_dask_cluster(tmp_path, N_WORKERS) as cluster:
        yield cluster


def test_pipeline_tasks_run_on_the_cluster_workers(
    on_servers: dict[str, Any], dask_cluster: dict[str, Any], tmp_path: Path
) -> None:
    from distributed import Client

    flows = load_flows("pipeline")
    task_runner = load_flows("runners").task_runner
    sims = flows.simulate_flow(
        str(tmp_path / "sim"), episodes=2, vehicles=6, lanes=2, duration=8.0, seed=7
    )
    logs = [s["mcap"] for s in sims]
    with Client(dask_cluster["address"]) as client:
        client.get_task_stream()  # installs the scheduler's task-stream plugin
        start = time.time()
        flow = flows.pipeline_flow.with_options(
            task_runner=task_runner(dask_address=dask_cluster["address"])
        )
        state = flow(root=str(tmp_path / "data"), logs=logs, return_state=True)
        assert state.is_completed(), state.message
        stream = client.get_task_stream(start=start)
    out = state.result()
    assert len(out["features"]) == 2 and not out["failed"]
    ran = [(str(t["key"]), t["worker"]) for t in stream]
    by_kind = {kind: {w for k, w in ran if kind in k} for kind in ("ingest", "features")}
    assert by_kind["ingest"] and by_kind["features"], ran
    assert set().union(*by_kind.values()) <= dask_cluster["workers"]
    assert len([k for k, _ in ran if "features" in k]) >= 2
