"""``stylepredict simulate-sweep --dask-address`` on a real Dask cluster: a ``dask scheduler`` and
two ``dask worker`` processes on 127.0.0.1. The episodes must run on those workers and the logs
must be byte-identical to a single-process sweep."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import polars as pl
import pytest
from real_servers import dask_cluster

from stylepredict.sim.cluster import (
    CONNECT_TIMEOUT_ENV,
    CONNECT_TIMEOUT_S,
    connect_timeout_s,
)
from stylepredict.sim.recorder import SimulationError

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
CLI = Path(sys.executable).parent / "stylepredict"
SWEEP = ["--vehicles", "5", "--lanes", "2,3", "-k", "2", "--duration", "5", "--seed", "4"]
N_EPISODES = 1 * 2 * 2  # vehicles × lanes × episodes above
RUN_TIMEOUT_S = 300


def _sweep(out: Path, *extra: str) -> pl.DataFrame:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    args = [str(CLI), "simulate-sweep", "-o", str(out), "--no-progress", *SWEEP, *extra]
    done = subprocess.run(args, env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert done.returncode == 0, done.stderr[-3000:]
    return pl.read_parquet(out / "episodes.parquet")


def test_sweep_runs_on_the_cluster_workers_and_matches_one_process(tmp_path: Path) -> None:
    from distributed import Client

    single = _sweep(tmp_path / "single", "--workers", "1")
    with dask_cluster(tmp_path, 2) as cluster, Client(cluster["address"]) as client:
        client.get_task_stream()  # installs the scheduler's task-stream plugin
        start = time.time()
        spread = _sweep(tmp_path / "dask", "--dask-address", cluster["address"])
        stream = client.get_task_stream(start=start)

    ran = [(str(t["key"]), str(t["worker"])) for t in stream if "run_job" in str(t["key"])]
    assert len(ran) == N_EPISODES, ran
    assert {w for _, w in ran} <= cluster["workers"]
    assert set(spread["worker"]) <= cluster["workers"]
    assert all(w.startswith("pid:") for w in single["worker"])

    same = [
        c for c in single.columns if c not in ("wall_s", "worker", "mcap", "labels", "maneuvers")
    ]
    assert spread.select(same).equals(single.select(same))
    for a, b in zip(single.iter_rows(named=True), spread.iter_rows(named=True), strict=True):
        assert Path(b["mcap"]).is_absolute() and Path(b["mcap"]).parent == tmp_path / "dask"
        assert Path(a["mcap"]).read_bytes() == Path(b["mcap"]).read_bytes()
        for sidecar in ("labels", "maneuvers"):
            assert pl.read_parquet(a[sidecar]).equals(pl.read_parquet(b[sidecar]))


def test_sweep_names_an_unreachable_scheduler(tmp_path: Path) -> None:
    from real_servers import free_port

    address = f"tcp://127.0.0.1:{free_port()}"
    # Dask's own connect timeout, as a user sets it: 2 s instead of the default 10 s
    env = {**os.environ, "PYTHONPATH": str(REPO), CONNECT_TIMEOUT_ENV: "2s"}
    args = [str(CLI), "simulate-sweep", "-o", str(tmp_path), "--no-progress", *SWEEP]
    done = subprocess.run(
        [*args, "--dask-address", address],
        env=env,
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
    )
    assert done.returncode == 2
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and address in lines[0] and "Dask scheduler" in lines[0], done.stderr
    assert "after 2 s" in lines[0], lines[0]  # Dask's message, with the timeout it used


def test_connect_timeout_follows_dasks_own_setting(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(CONNECT_TIMEOUT_ENV, raising=False)
    assert connect_timeout_s() == CONNECT_TIMEOUT_S
    monkeypatch.setenv(CONNECT_TIMEOUT_ENV, "1.5 minutes")
    assert connect_timeout_s() == 90.0
    for bad in ("soon", "0s"):
        monkeypatch.setenv(CONNECT_TIMEOUT_ENV, bad)
        with pytest.raises(SimulationError, match=CONNECT_TIMEOUT_ENV):
            connect_timeout_s()
