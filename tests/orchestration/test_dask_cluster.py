"""Fan-out on a real Dask cluster: ``dask scheduler`` and two ``dask worker`` processes on
127.0.0.1; the pipeline's ingest and features tasks must run on those workers."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from real_servers import free_port

from stylepredict.commands.flows import load_flows

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
N_WORKERS = 2
START_TIMEOUT_S = 120


@pytest.fixture()
def dask_cluster(tmp_path: Path) -> Iterator[dict[str, Any]]:
    """A scheduler and ``N_WORKERS`` single-threaded workers, each its own process group."""
    from distributed import Client

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    procs: list[subprocess.Popen[bytes]] = []
    logs = []
    try:
        log = open(tmp_path / "scheduler.log", "wb")  # noqa: SIM115 - closed below
        logs.append(log)
        procs.append(
            subprocess.Popen(
                [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                 "--dashboard-address", ":0", "--no-show"],
                stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True,
            )
        )  # fmt: skip
        for k in range(N_WORKERS):
            log = open(tmp_path / f"worker{k}.log", "wb")  # noqa: SIM115 - closed below
            logs.append(log)
            procs.append(
                subprocess.Popen(
                    [str(BIN / "dask"), "worker", address, "--nthreads", "1",
                     "--host", "127.0.0.1", "--no-dashboard", "--name", f"w{k}"],
                    stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True,
                    cwd=tmp_path,
                )
            )  # fmt: skip
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            try:
                with Client(address, timeout=5) as client:
                    client.wait_for_workers(N_WORKERS, timeout=START_TIMEOUT_S)
                    workers = set(client.scheduler_info()["workers"])
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(1)
        yield {"address": address, "workers": workers}
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.killpg(proc.pid, 15)
        for proc in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, 9)
                proc.wait(timeout=5)
        for log in logs:
            log.close()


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
