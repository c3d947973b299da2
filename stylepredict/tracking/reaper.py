"""Runs of a killed command are marked ``KILLED`` in MLflow when the next command starts.

A command that is killed (``kill -9``, power loss) cannot end its MLflow run, which would
stay ``RUNNING`` for ever. Each flow command therefore holds a *lease*, a file
``<data_dir>/.stylepredict-leases/<host>-<pid>.json`` naming its host, pid, the pid's start
time and when the command started; a normal exit removes it. At start, :func:`reap` looks for
leases of this host whose process is gone (or whose pid now belongs to another process), and
marks ``KILLED`` every ``RUNNING`` run whose owner is such a lease; then it removes the dead
lease. A run's owner is the lease that started last before the run did: exact for commands
run one after another, a guess when two commands on one host share a data folder and overlap
(a run is then attributed to the later one). Leases of other hosts are left alone (their
processes cannot be examined from here).
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path

LEASE_DIR = ".stylepredict-leases"


@dataclass(frozen=True)
class Lease:
    """One command's claim on the runs it starts."""

    path: Path
    host: str
    pid: int
    pid_started: float
    started_ms: int

    def alive(self) -> bool:
        """The lease's process still runs (same pid and same start time)."""
        import psutil

        try:
            started: float = psutil.Process(self.pid).create_time()
            return abs(started - self.pid_started) < 1e-3
        except psutil.Error:
            return False


def _read_leases(data_dir: Path) -> list[Lease]:
    out = []
    for path in sorted((data_dir / LEASE_DIR).glob("*.json")):
        try:
            d = json.loads(path.read_text())
            out.append(
                Lease(path, str(d["host"]), int(d["pid"]), float(d["pid_started"]), int(d["ms"]))
            )
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return out


def take_lease(data_dir: str | Path) -> Path:
    """Write this command's lease (removed again at a normal exit) and return its path."""
    import psutil

    folder = Path(data_dir).resolve() / LEASE_DIR
    folder.mkdir(parents=True, exist_ok=True)
    host = socket.gethostname()
    path = folder / f"{host}-{os.getpid()}.json"
    record = {
        "host": host,
        "pid": os.getpid(),
        "pid_started": psutil.Process().create_time(),
        "ms": int(time.time() * 1000),
    }
    path.write_text(json.dumps(record))
    atexit.register(lambda: path.unlink(missing_ok=True))
    return path


def reap(data_dir: str | Path, tracking_uri: str | None = None) -> list[str]:
    """Mark the runs of dead commands ``KILLED``; return their run ids.

    Args:
        data_dir: the data folder holding the leases.
        tracking_uri: the MLflow store (default: ``stylepredict.tracking.tracking_uri()``).

    Returns:
        The run ids marked ``KILLED`` (MLflow is not contacted when no lease is dead).
    """
    root = Path(data_dir).resolve()
    host = socket.gethostname()
    leases = [lease for lease in _read_leases(root) if lease.host == host]
    dead = [lease for lease in leases if not lease.alive()]
    if not dead:
        return []
    from mlflow.tracking import MlflowClient

    from stylepredict.tracking.config import tracking_uri as default_uri

    client = MlflowClient(tracking_uri or default_uri())
    starts = sorted((lease.started_ms, lease.path) for lease in leases)
    experiments = [e.experiment_id for e in client.search_experiments()]
    running = (
        client.search_runs(experiments, filter_string="attributes.status = 'RUNNING'")
        if experiments
        else []
    )
    dead_paths = {lease.path for lease in dead}
    killed = []
    for run in running:
        start = run.info.start_time or 0
        owners = [path for ms, path in starts if ms <= start]
        if owners and owners[-1] in dead_paths:
            client.set_terminated(run.info.run_id, status="KILLED")
            killed.append(run.info.run_id)
    for lease in dead:
        with contextlib.suppress(OSError):
            lease.path.unlink()
    return killed
