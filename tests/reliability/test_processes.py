"""No process outlives the command that started it: kill -9, SIGTERM, Ctrl-C on ``serve``.

The commands run for real (Prefect's temporary server is a real ``uvicorn`` child); the test
waits for that server, records every descendant, delivers the signal and checks that none of
them is alive a few seconds later.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest
from real_servers import Server

from reliability.helpers import SCRIPT
from stylepredict.process_guard import GRACE_S, route_prefect_logs, stop_processes

#: Longest wait for Prefect's temporary server to appear [s] (it takes 8-14 s alone).
SERVER_WAIT_S = 120.0
#: After the signal: the grace period, plus time to notice and reap [s].
SETTLE_S = GRACE_S + 10.0

pytestmark = pytest.mark.integration


def _server_started(proc: psutil.Process) -> list[psutil.Process]:
    deadline = time.monotonic() + SERVER_WAIT_S
    while time.monotonic() < deadline:
        if not proc.is_running() or proc.status() == psutil.STATUS_ZOMBIE:
            pytest.fail("the command ended before its server started")
        kids = proc.children(recursive=True)
        if any("uvicorn" in " ".join(k.cmdline()) for k in kids):
            return kids
        time.sleep(0.3)
    pytest.fail("no Prefect server child appeared")


def _cmdlines(pids: list[int]) -> list[str]:
    out = []
    for pid in pids:
        with contextlib.suppress(psutil.Error):
            out.append(f"{pid}: {' '.join(psutil.Process(pid).cmdline())[:160]}")
    return out


def _all_gone(procs: list[psutil.Process]) -> list[int]:
    deadline = time.monotonic() + SETTLE_S
    alive = procs
    while time.monotonic() < deadline:
        alive = [p for p in alive if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
        if not alive:
            return []
        time.sleep(0.3)
    return [p.pid for p in alive]


@pytest.fixture()
def launched(tmp_path: Path) -> Iterator[dict[str, object]]:
    box: dict[str, object] = {}
    yield box
    for p in box.get("tree", []):  # type: ignore[attr-defined]
        with contextlib.suppress(psutil.Error):
            p.kill()


def _start(args: list[str], cwd: Path, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    base = {k: v for k, v in os.environ.items() if k not in ("PREFECT_API_URL",)}
    # a Prefect home of the test's own: the temporary server's database is not shared with
    # the user's ~/.prefect or with a test running beside it (pytest-xdist)
    own = {"PYTHONPATH": os.pathsep.join(sys.path), "PREFECT_HOME": str(cwd / "prefect-home")}
    return subprocess.Popen(
        [str(SCRIPT), *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**base, **own, **(env or {})},
    )


DEMO = ["demo", "--data-dir", "d", "--episodes", "2", "--vehicles", "4", "--duration", "6"]


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["kill-9", "sigterm"])
def test_killed_demo_leaves_no_process(
    tmp_path: Path, launched: dict[str, object], sig: signal.Signals
) -> None:
    cli = _start([*DEMO, "--folds", "2"], tmp_path)
    tree = _server_started(psutil.Process(cli.pid))
    launched["tree"] = tree
    os.kill(cli.pid, sig)
    code = cli.wait(timeout=SETTLE_S + 20)
    assert code != 0
    left = _all_gone(tree)
    assert left == [], f"orphaned processes: {_cmdlines(left)}"


def test_serve_stops_on_the_first_ctrl_c(
    tmp_path: Path, launched: dict[str, object], servers: dict[str, Server]
) -> None:
    """``serve`` on a real Prefect server (it refuses the temporary one) stops on one SIGINT."""
    (tmp_path / "inbox").mkdir()
    env = {
        "PREFECT_API_URL": servers["prefect"].url,
        "MLFLOW_TRACKING_URI": servers["mlflow"].url,
    }
    cli = _start(["serve", "inbox", "--data-dir", "s", "--cron", "0 3 * * *"], tmp_path, env)
    proc = psutil.Process(cli.pid)
    _deployment_registered(servers["prefect"].url, cli)
    tree = [proc, *proc.children(recursive=True)]
    launched["tree"] = tree
    time.sleep(2.0)  # let the runner's loop take over the signal handlers, if it would
    os.kill(cli.pid, signal.SIGINT)  # once
    code = cli.wait(timeout=SETTLE_S + 10)
    assert code == 128 + signal.SIGINT
    assert _all_gone(tree) == []
    assert "stopping on SIGINT" in (cli.stderr.read() if cli.stderr else "")


def _deployment_registered(api_url: str, cli: subprocess.Popen[str]) -> None:
    """Wait until ``serve`` has registered its deployment on the server."""
    import json
    import urllib.request

    deadline = time.monotonic() + SERVER_WAIT_S
    while time.monotonic() < deadline:
        if cli.poll() is not None:
            pytest.fail(f"serve ended early: {cli.stderr.read() if cli.stderr else ''}")
        request = urllib.request.Request(
            f"{api_url}/deployments/filter",
            data=b"{}",
            headers={"Content-Type": "application/json"},
            method="POST",
        )
        with contextlib.suppress(OSError), urllib.request.urlopen(request, timeout=5) as resp:
            if any(d.get("name") == "nightly-serve" for d in json.loads(resp.read())):
                return
        time.sleep(0.5)
    pytest.fail("serve registered no deployment")


STUBBORN = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(60)"


def test_stop_processes_kills_what_ignores_sigterm() -> None:
    child = subprocess.Popen([sys.executable, "-c", STUBBORN])
    time.sleep(0.5)
    start = time.monotonic()
    killed = stop_processes([psutil.Process(child.pid)], grace_s=0.5)
    assert killed == [child.pid]
    child.wait(timeout=5)  # already reaped by psutil: the status is no longer readable
    assert not psutil.pid_exists(child.pid)
    assert time.monotonic() - start < 5


def test_prefect_logs_go_to_a_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import yaml

    monkeypatch.delenv("PREFECT_LOGGING_SETTINGS_PATH", raising=False)
    log = route_prefect_logs(tmp_path)
    settings = Path(os.environ["PREFECT_LOGGING_SETTINGS_PATH"])
    config = yaml.safe_load(settings.read_text())
    assert config["handlers"]["console"]["filename"] == str(log)
    assert config["handlers"]["console"]["class"] == "logging.FileHandler"
    assert "prefect" in config["loggers"]
