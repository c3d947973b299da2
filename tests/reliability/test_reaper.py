"""A run left RUNNING by a killed command is marked KILLED at the next start (real MLflow
SQLite store); runs of a live command are left alone."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import psutil
from mlflow.tracking import MlflowClient

from stylepredict.tracking.reaper import LEASE_DIR, reap, take_lease


def _dead_lease(data_dir: Path, started_ms: int) -> Path:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    created = psutil.Process(child.pid).create_time()
    child.wait()
    folder = data_dir / LEASE_DIR
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{socket.gethostname()}-{child.pid}.json"
    record = {"host": socket.gethostname(), "pid": child.pid, "pid_started": created}
    path.write_text(json.dumps({**record, "ms": started_ms}))
    return path


def test_runs_of_a_killed_command_are_marked_killed(tmp_path: Path) -> None:
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = MlflowClient(uri)
    exp = client.create_experiment("stylepredict-test")
    t0 = int(time.time() * 1000)
    lease = _dead_lease(tmp_path, t0 - 10_000)
    orphan = client.create_run(exp, start_time=t0 - 5_000).info.run_id
    finished = client.create_run(exp, start_time=t0 - 4_000).info.run_id
    client.set_terminated(finished, status="FINISHED")
    before = client.create_run(exp, start_time=t0 - 20_000).info.run_id  # before the lease
    assert reap(tmp_path, uri) == [orphan]
    assert client.get_run(orphan).info.status == "KILLED"
    assert client.get_run(finished).info.status == "FINISHED"
    assert client.get_run(before).info.status == "RUNNING"
    assert not lease.exists()
    # a live command's runs (this process holds a lease) are not touched
    take_lease(tmp_path)
    mine = client.create_run(exp, start_time=int(time.time() * 1000) + 1).info.run_id
    assert reap(tmp_path, uri) == []
    assert client.get_run(mine).info.status == "RUNNING"
