"""Real servers for the integration tests: ``mlflow server`` and ``prefect server`` on free
loopback ports, started once per session (``servers`` fixture, shared by every test folder
through ``tests/conftest.py``) and stopped by PID whatever happens."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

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


def _wait_healthy(server: Server, health: str, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if server.process.poll() is not None:
            raise RuntimeError(f"{server.name} exited: {server.log.read_text()[-2000:]}")
        try:
            with urllib.request.urlopen(server.url + health, timeout=2) as resp:
                if resp.status == 200:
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


@pytest.fixture(scope="session")
def servers(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Server]]:
    """Both servers, healthy; stopped at the end of the session."""
    root = tmp_path_factory.mktemp("servers")
    env = {
        **os.environ,
        "PREFECT_HOME": str(root / "prefect-home"),
        "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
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
