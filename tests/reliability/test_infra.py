"""The deployment's security settings: checked in the compose file, and on real servers.

``compose.yaml`` cannot run here (no Docker engine), so its settings are read and checked
(pinned images, loopback-only publishing, internal backend network, non-root image), and the
two authentication mechanisms it turns on are started for real on 127.0.0.1: MLflow's
basic-auth app and Prefect's API auth string, each refusing a request without credentials.
"""

from __future__ import annotations

import base64
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import psutil
import pytest
import yaml
from real_servers import MLFLOW_SERVER_ENV, Server

INFRA = Path(__file__).resolve().parents[2] / "infra"
BIN = Path(sys.executable).parent
START_TIMEOUT_S = 150.0
#: One request on a loaded 2-core machine (a password check is a deliberate PBKDF2) [s].
REQUEST_TIMEOUT_S = 90.0


def compose() -> dict:
    return yaml.safe_load((INFRA / "compose.yaml").read_text())


def test_every_image_is_pinned_and_the_app_is_not_root() -> None:
    services = compose()["services"]
    for name, svc in services.items():
        image = svc["image"]
        assert ":" in image and not image.endswith(":latest"), (name, image)
    dockerfile = (INFRA / "Dockerfile").read_text().splitlines()
    base = next(line for line in dockerfile if line.startswith("FROM "))
    assert base.count(".") >= 2, base  # python:X.Y.Z-..., not a floating minor tag
    users = [line for line in dockerfile if line.startswith("USER ")]
    assert users and users[-1].split()[1].split(":")[0] not in ("0", "root")
    for name, svc in services.items():
        if svc["image"].startswith("stylepredict:"):
            assert svc.get("user") == "10001:10001", name


def test_only_loopback_ports_and_an_internal_backend() -> None:
    doc = compose()
    assert doc["networks"]["backend"].get("internal") is True
    published = {}
    for name, svc in doc["services"].items():
        for port in svc.get("ports", []):
            assert str(port).startswith("127.0.0.1:"), (name, port)
            published[name] = port
        if name in ("postgres", "minio", "minio-init", "dask-scheduler", "dask-worker"):
            assert svc.get("networks", ["backend"]) == ["backend"] or "networks" not in svc, name
    assert sorted(published) == ["mlflow", "prefect"]


def test_auth_is_on_in_compose() -> None:
    services = compose()["services"]
    assert "--app-name basic-auth" in " ".join(services["mlflow"]["command"])
    assert "PREFECT_SERVER_API_AUTH_STRING" in services["prefect"]["environment"]
    mlflow_env = services["mlflow"]["environment"]
    assert mlflow_env["AWS_ACCESS_KEY_ID"] == "${MINIO_APP_USER}"  # not the root account
    assert "MINIO_ROOT_USER" not in mlflow_env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _status(url: str, auth: tuple[str, str] | None = None, data: bytes | None = None) -> int:
    req = urllib.request.Request(url, data=data, method="POST" if data is not None else "GET")
    if data is not None:
        req.add_header("Content-Type", "application/json")
    if auth is not None:
        token = base64.b64encode(f"{auth[0]}:{auth[1]}".encode()).decode()
        req.add_header("Authorization", f"Basic {token}")
    try:
        with urllib.request.urlopen(req, timeout=REQUEST_TIMEOUT_S) as resp:
            return int(resp.status)
    except urllib.error.HTTPError as exc:
        return int(exc.code)


def _wait(proc: subprocess.Popen[bytes], url: str, log: Path) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"server exited: {log.read_text()[-2000:]}")
        try:
            _status(url)
            return
        except OSError:
            time.sleep(0.5)
    pytest.fail(f"server not up: {log.read_text()[-2000:]}")


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


def test_compose_mlflow_runs_no_job_runner() -> None:
    env = compose()["services"]["mlflow"]["environment"]
    assert env["MLFLOW_SERVER_ENABLE_JOB_EXECUTION"] == "false"
    # the command that starts the server, not the header comment that names the variable
    # (tests/orchestration/test_local_stack.py reads the running server's environment)
    starts = [
        line
        for line in (INFRA / "start-local.sh").read_text().splitlines()
        if line.startswith("start mlflow ")
    ]
    assert len(starts) == 1, starts
    assert (
        'env MLFLOW_SERVER_ENABLE_JOB_EXECUTION="${MLFLOW_SERVER_ENABLE_JOB_EXECUTION:-false}"'
        in starts[0]
    )


@pytest.mark.integration
def test_the_test_tracking_server_runs_no_job_runner(servers: dict[str, Server]) -> None:
    """``MLFLOW_SERVER_ENV`` takes effect: the session's ``mlflow server`` has no job-runner or
    huey process in its tree (with MLflow's default it has nine, and they cost a CPU-minute)."""
    tree = psutil.Process(servers["mlflow"].process.pid)
    cmdlines = [" ".join(p.cmdline()) for p in [tree, *tree.children(recursive=True)]]
    assert any("uvicorn" in c for c in cmdlines), cmdlines  # the tree is the server's
    assert not [c for c in cmdlines if "mlflow.server.jobs" in c or "huey" in c], cmdlines


@pytest.mark.integration
def test_mlflow_basic_auth_refuses_anonymous_requests(tmp_path: Path) -> None:
    port = _free_port()
    ini = tmp_path / "auth.ini"
    ini.write_text(
        "[mlflow]\ndefault_permission = NO_PERMISSIONS\nadmin_username = admin\n"
        f"database_uri = sqlite:///{tmp_path / 'auth.db'}\n"
        "authorization_function = mlflow.server.auth:authenticate_request_basic_auth\n"
    )
    env = {
        **os.environ,
        "MLFLOW_AUTH_CONFIG_PATH": str(ini),
        "MLFLOW_AUTH_ADMIN_PASSWORD": "a-long-test-password-1",
        "MLFLOW_FLASK_SERVER_SECRET_KEY": "test-secret",
        **MLFLOW_SERVER_ENV,
    }
    log = tmp_path / "mlflow.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [str(BIN / "mlflow"), "server", "--app-name", "basic-auth", "--host", "127.0.0.1",
             "--port", str(port), "--workers", "1",
             "--backend-store-uri", f"sqlite:///{tmp_path / 'runs.db'}"],
            stdout=out, stderr=subprocess.STDOUT, env=env, cwd=tmp_path,
            start_new_session=True,
        )  # fmt: skip
    try:
        base = f"http://127.0.0.1:{port}"
        _wait(proc, base + "/health", log)
        search = base + "/api/2.0/mlflow/experiments/search?max_results=1"
        assert _status(search) == 401
        assert _status(search, ("admin", "wrong")) == 401
        assert _status(search, ("admin", "a-long-test-password-1")) == 200
    finally:
        _stop(proc)


@pytest.mark.integration
def test_prefect_auth_string_refuses_anonymous_requests(tmp_path: Path) -> None:
    port = _free_port()
    env = {
        **os.environ,
        "PREFECT_HOME": str(tmp_path / "prefect"),
        "PREFECT_SERVER_API_AUTH_STRING": "ops:a-long-test-password-2",
        "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
        "PREFECT_UI_ENABLED": "false",
    }
    log = tmp_path / "prefect.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [str(BIN / "prefect"), "server", "start", "--host", "127.0.0.1", "--port", str(port)],
            stdout=out, stderr=subprocess.STDOUT, env=env, cwd=tmp_path,
            start_new_session=True,
        )  # fmt: skip
    try:
        base = f"http://127.0.0.1:{port}/api"
        _wait(proc, base + "/health", log)
        body = b"{}"
        assert _status(base + "/flows/filter", data=body) == 401
        assert _status(base + "/flows/filter", ("ops", "nope"), data=body) == 401
        assert _status(base + "/flows/filter", ("ops", "a-long-test-password-2"), data=body) == 200
    finally:
        _stop(proc)


def test_a_server_is_ours_only_where_our_process_tree_listens() -> None:
    # the fixtures take a free port and start a server on it; under pytest-xdist another
    # worker can take the same port, and a health check alone would then pass on its server
    from real_servers import free_port, listens

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        assert listens(os.getpid(), port)
        assert not listens(os.getpid(), free_port())
        child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
        try:
            assert not listens(child.pid, port)  # a process that does not hold the socket
        finally:
            child.kill()
            child.wait()
