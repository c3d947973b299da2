"""Real servers for the integration tests: ``mlflow server`` and ``prefect server`` on free
loopback ports, started once per session (``servers`` fixture, shared by every test folder
through ``tests/conftest.py``) and stopped by PID whatever happens; and a real Dask cluster
(``dask_cluster``: a scheduler and worker processes) for the fan-out tests."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import psutil
import pytest

BIN = Path(sys.executable).parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Server:
    name: str
    url: str
    process: subprocess.Popen[bytes]
    log: Path

    def stop(self) -> None:
        if self.process.poll() is None:
            try:
                os.killpg(self.process.pid, signal.SIGTERM)
                self.process.wait(timeout=15)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(timeout=5)


def listens(pid: int, port: int) -> bool:
    """Whether the process ``pid`` or one of its children listens on ``port``: the server
    answering there is ours, not another test process's that took the same free port."""
    try:
        root = psutil.Process(pid)
        tree = [root, *root.children(recursive=True)]
    except psutil.Error:
        return False
    for proc in tree:
        with suppress(psutil.Error):
            for conn in proc.net_connections(kind="inet"):
                if conn.status == psutil.CONN_LISTEN and conn.laddr.port == port:
                    return True
    return False


def _wait_healthy(server: Server, health: str, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    port = urllib.parse.urlsplit(server.url).port
    assert port is not None, server.url
    while time.monotonic() < deadline:
        if server.process.poll() is not None:
            raise RuntimeError(f"{server.name} exited: {server.log.read_text()[-2000:]}")
        try:
            with urllib.request.urlopen(server.url + health, timeout=2) as resp:
                if resp.status == 200 and listens(server.process.pid, port):
                    return
        except OSError:
            pass
        time.sleep(0.5)
    raise RuntimeError(
        f"{server.name} not healthy after {timeout} s: {server.log.read_text()[-2000:]}"
    )


def _start(name: str, cmd: list[str], url: str, log: Path, env: dict[str, str]) -> Server:
    fh = open(log, "wb")  # noqa: SIM115 - the server owns it until it stops
    proc = subprocess.Popen(
        cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, start_new_session=True
    )
    return Server(name, url, proc, log)


# MLflow 3's server starts a job runner by default (eight huey consumers, for its GenAI jobs),
# which StylePredict never submits to: about 65 CPU-s per server start on this machine (38 CPU-s
# to healthy and 45 more in the next 45 s, against 16 and 0.1 without), a core and a half for
# half a minute on a 2-core CI box. The tracking API, the part under test, is the same either way.
MLFLOW_SERVER_ENV = {"MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}


@pytest.fixture(scope="session")
def servers(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Server]]:
    """Both servers, healthy; stopped at the end of the session."""
    root = tmp_path_factory.mktemp("servers")
    env = {
        **os.environ,
        "PREFECT_HOME": str(root / "prefect-home"),
        "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
        **MLFLOW_SERVER_ENV,
    }
    env.pop("PREFECT_API_URL", None)
    mport, pport = free_port(), free_port()
    started: list[Server] = []
    try:
        mlflow_server = _start(
            "mlflow",
            [
                str(BIN / "mlflow"),
                "server",
                "--host",
                "127.0.0.1",
                "--port",
                str(mport),
                "--workers",
                "1",
                "--backend-store-uri",
                f"sqlite:///{root / 'mlflow.db'}",
                "--artifacts-destination",
                str(root / "artifacts"),
            ],
            f"http://127.0.0.1:{mport}",
            root / "mlflow.log",
            env,
        )
        started.append(mlflow_server)
        prefect_server = _start(
            "prefect",
            [str(BIN / "prefect"), "server", "start", "--host", "127.0.0.1", "--port", str(pport)],
            f"http://127.0.0.1:{pport}/api",
            root / "prefect.log",
            env,
        )
        started.append(prefect_server)
        _wait_healthy(mlflow_server, "/health")
        _wait_healthy(prefect_server, "/health")
        yield {"mlflow": mlflow_server, "prefect": prefect_server}
    finally:
        for server in started:
            server.stop()


DASK_START_TIMEOUT_S = 120  # [s] for the scheduler to answer and every worker to register


@contextmanager
def dask_cluster(folder: Path, n_workers: int = 2) -> Iterator[dict[str, Any]]:
    """A real ``dask scheduler`` and ``n_workers`` single-threaded ``dask worker`` processes on
    127.0.0.1, each its own process group, importing this checkout (``PYTHONPATH``); logs in
    ``folder``. Yields ``address`` and ``workers`` (the workers' addresses)."""
    from distributed import Client

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    procs: list[subprocess.Popen[bytes]] = []
    logs = []
    try:
        log = open(folder / "scheduler.log", "wb")  # noqa: SIM115 - closed below
        logs.append(log)
        procs.append(
            subprocess.Popen(
                [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                 "--dashboard-address", ":0", "--no-show"],
                stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True,
            )
        )  # fmt: skip
        for k in range(n_workers):
            log = open(folder / f"worker{k}.log", "wb")  # noqa: SIM115 - closed below
            logs.append(log)
            procs.append(
                subprocess.Popen(
                    [str(BIN / "dask"), "worker", address, "--nthreads", "1",
                     "--host", "127.0.0.1", "--no-dashboard", "--name", f"w{k}"],
                    stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True,
                    cwd=folder,
                )
            )  # fmt: skip
        deadline = time.monotonic() + DASK_START_TIMEOUT_S
        while True:
            try:
                with Client(address, timeout=5) as client:
                    client.wait_for_workers(n_workers, timeout=DASK_START_TIMEOUT_S)
                    workers = set(client.scheduler_info()["workers"])
                if not listens(procs[0].pid, port):  # another test process's scheduler
                    raise RuntimeError(f"port {port} was taken by another process: {folder}")
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(1)
        yield {"address": address, "workers": workers}
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)
        for log in logs:
            log.close()
