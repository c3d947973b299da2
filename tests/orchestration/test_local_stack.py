"""The work-pool route end to end, with real processes: ``infra/start-local.sh`` → ``stylepredict
deploy`` → a run of the deployment over a folder holding a new simulated log → COMPLETED →
per-agent scores with predictions → ``infra/stop-local.sh`` → no process left."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import polars as pl
import pytest
from orchestration_helpers import register_example_champion
from real_servers import free_port

# minutes of real processes on a shared machine: run with `pytest -m slow tests/orchestration`
pytestmark = [pytest.mark.integration, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
RUN_TIMEOUT_S = 420  # the worker starts a fresh Python per flow run on a shared machine


def _group_alive(pgid: int) -> bool:
    """Whether process group ``pgid`` has a process that is not a zombie."""
    out = subprocess.run(
        ["ps", "-eo", "pgid=,stat="], capture_output=True, text=True, check=True
    ).stdout
    return any(
        int(fields[0]) == pgid and not fields[1].startswith("Z")
        for fields in (line.split() for line in out.splitlines())
        if len(fields) == 2
    )


def _wait_final(flow_run_id: Any, timeout: float) -> Any:
    from prefect.client.orchestration import get_client

    deadline = time.monotonic() + timeout
    with get_client(sync_client=True) as client:
        while time.monotonic() < deadline:
            run = client.read_flow_run(flow_run_id)
            if run.state is not None and run.state.is_final():
                return run
            time.sleep(2)
        return client.read_flow_run(flow_run_id)


def test_start_deploy_run_score_stop(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from stylepredict.engine.features import EngineParams
    from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

    state = tmp_path / "servers"
    mport, pport = free_port(), free_port()
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("PREFECT_API_URL", "MLFLOW_TRACKING_URI", "PREFECT_HOME")
    }
    env.update(
        STATE=str(state),
        BIN=str(BIN),
        MLFLOW_PORT=str(mport),
        PREFECT_PORT=str(pport),
        PYTHONPATH=str(REPO),  # the worker's flow runs import this checkout
        GRACE="20",
    )
    mlflow_url = f"http://127.0.0.1:{mport}"
    prefect_url = f"http://127.0.0.1:{pport}/api"
    pids: dict[str, int] = {}
    try:
        start = subprocess.run(
            [str(REPO / "infra" / "start-local.sh")],
            env=env,
            capture_output=True,
            text=True,
            timeout=400,
            check=False,
        )
        pids = {p.stem: int(p.read_text()) for p in state.glob("*.pid")}
        assert start.returncode == 0, start.stderr[-3000:]
        assert set(pids) == {"mlflow", "prefect", "worker"}
        # the recorded PID is the server itself (env execs it): its job runner is off
        import psutil

        server_env = psutil.Process(pids["mlflow"]).environ()
        assert server_env.get("MLFLOW_SERVER_ENABLE_JOB_EXECUTION") == "false"
        assert f"export PREFECT_API_URL={prefect_url}" in start.stdout

        monkeypatch.setenv("MLFLOW_TRACKING_URI", mlflow_url)
        monkeypatch.setenv("PREFECT_API_URL", prefect_url)
        register_example_champion(tmp_path, EngineParams(kinematic_features=True), ("lr",))

        incoming = tmp_path / "incoming"
        episode = simulate_episode(ScenarioConfig(vehicles=6, lanes=2, duration=8.0), 5)
        episode.write(incoming)
        deploy = subprocess.run(
            [
                str(BIN / "stylepredict"),
                "deploy",
                str(incoming),
                "--data-dir",
                str(tmp_path / "data"),
            ],
            env={**env, "PREFECT_API_URL": prefect_url, "MLFLOW_TRACKING_URI": mlflow_url},
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=180,
            check=False,
        )
        assert deploy.returncode == 0, deploy.stderr[-3000:]
        assert "nightly/nightly-pool" in deploy.stdout

        from prefect.client.orchestration import get_client
        from prefect.settings import PREFECT_API_URL, temporary_settings

        with temporary_settings(updates={PREFECT_API_URL: prefect_url}):
            with get_client(sync_client=True) as client:
                deployment = client.read_deployment_by_name("nightly/nightly-pool")
                assert deployment.work_pool_name == "stylepredict"
                assert [s.schedule.cron for s in deployment.schedules] == ["0 2 * * *"]
                flow_run = client.create_flow_run_from_deployment(deployment.id)
            final = _wait_final(flow_run.id, RUN_TIMEOUT_S)
        worker_log = (state / "worker.log").read_text()[-3000:]
        assert final.state is not None and final.state.type.value == "COMPLETED", worker_log
        scores = list((tmp_path / "data" / "scores").glob("*.parquet"))
        assert len(scores) == 1, worker_log
        table = pl.read_parquet(scores[0])
        assert table.height == episode.labels.height  # every agent of the log
        assert table["behavior"].null_count() == 0
        assert set(table["behavior"]) <= {"aggressive", "conservative"}
        assert table["p_aggressive"].is_between(0.0, 1.0).all()
    finally:
        stop = subprocess.run(
            [str(REPO / "infra" / "stop-local.sh")],
            env=env,
            capture_output=True,
            text=True,
            timeout=200,
            check=False,
        )
    assert stop.returncode == 0, stop.stderr
    for name in pids:
        assert f"stopped {name} (" in stop.stdout, stop.stdout
    time.sleep(1)
    left = [name for name, pid in pids.items() if _group_alive(pid)]
    assert not left, f"still running after stop-local.sh: {left}"
    assert not list(state.glob("*.pid"))
