"""Integration: the flows on a real Prefect server and a real MLflow server (127.0.0.1).

One tiny simulated batch runs through ``pipeline`` once; later tests re-run it to check
caching, retries, tracking outages, schedules and Dask fan-out against it.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import polars as pl
import pytest

pytestmark = pytest.mark.integration

TINY: dict[str, Any] = {
    "simulate_episodes": 3,
    "vehicles": 8,
    "lanes": 3,
    "duration": 12.0,
    "folds": 2,
    "seed": 3,
    "models": ["lr", "mlp", "cheung"],
    "permutation_rounds": 0,
}


def _task_states(flow_run_id: Any, timeout: float = 20.0, expect: int = 1) -> list[Any]:
    """Task runs of a flow run and of its subflows, polled until ``expect`` of them are final.

    The stand-in task runs that represent subflow calls in their parent are left out.
    """
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import (
        FlowRunFilter,
        FlowRunFilterParentFlowRunId,
    )

    deadline = time.monotonic() + timeout
    runs: list[Any] = []
    while time.monotonic() < deadline:
        with get_client(sync_client=True) as client:
            ids = [flow_run_id]
            children = client.read_flow_runs(
                flow_run_filter=FlowRunFilter(
                    parent_flow_run_id=FlowRunFilterParentFlowRunId(any_=[flow_run_id])
                )
            )
            ids += [c.id for c in children]
            stand_ins = {c.parent_task_run_id for c in children}
            runs = []
            for fid in ids:
                runs += client.read_task_runs(flow_run_filter=FlowRunFilter(id={"any_": [fid]}))
            runs = [r for r in runs if r.id not in stand_ins]
        final = [r for r in runs if r.state is not None and r.state.is_final()]
        if len(final) >= expect and len(final) == len(runs):
            return runs
        time.sleep(0.5)
    return runs


def _run_pipeline(root: Path, **overrides: Any) -> tuple[Any, dict[str, Any]]:
    from flows.pipeline import pipeline_flow

    state = pipeline_flow(root=str(root), return_state=True, **{**TINY, **overrides})
    return state, state.result(raise_on_failure=False)


@pytest.fixture()
def first_run(on_servers: dict[str, Any], tmp_path: Path) -> tuple[Any, dict[str, Any], Path]:
    state, out = _run_pipeline(tmp_path / "data")
    assert state.is_completed(), state.message
    return state, out, tmp_path / "data"


def test_pipeline_on_real_servers(
    first_run: tuple[Any, dict[str, Any], Path], on_servers: dict[str, Any]
) -> None:
    import mlflow
    from mlflow.tracking import MlflowClient
    from prefect.client.orchestration import get_client

    state, out, _ = first_run
    with get_client(sync_client=True) as client:
        flow_run = client.read_flow_run(state.state_details.flow_run_id)
    assert flow_run.state is not None and flow_run.state.type.value == "COMPLETED"

    mlflow.set_tracking_uri(on_servers["mlflow"].url)
    run = MlflowClient(on_servers["mlflow"].url).get_run(out["mlflow"]["run_id"])
    metrics = run.data.metrics
    params = run.data.params
    for t in (5, 15, 31):
        assert metrics[f"kappa_raw_T{t}"] > metrics[f"kappa_scaled_T{t}"] >= 1.0
        assert f"kappa_reg_T{t}" in metrics
    assert any(k.startswith("weighted_accuracy_") for k in metrics), sorted(metrics)
    assert "tde_all_n" in metrics
    assert params["engine.radius"] == "20.0"
    assert params["simulation.vehicles"] == str(TINY["vehicles"])
    artifacts = {
        a.path
        for a in MlflowClient(on_servers["mlflow"].url).list_artifacts(run.info.run_id, "tables")
    }
    assert {
        "tables/condition_numbers.md",
        "tables/condition_numbers.csv",
        "tables/tde_summary.md",
    } <= artifacts
    client = MlflowClient(on_servers["mlflow"].url)
    top = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"figures", "models", "schema", "tables"} <= top
    figures = {a.path for a in client.list_artifacts(run.info.run_id, "figures")}
    assert figures == {"figures/fig5_condition.png"}
    for name, weights in (("lr", "model.skops"), ("mlp", "weights.pt")):
        files = {a.path for a in client.list_artifacts(run.info.run_id, f"models/{name}")}
        assert f"models/{name}/{weights}" in files
    logged = mlflow.search_logged_models(
        experiment_ids=[run.info.experiment_id], output_format="list"
    )
    lr = [m for m in logged if m.name == "lr-sklearn" and m.source_run_id == run.info.run_id]
    assert lr, [m.name for m in logged]
    signature = mlflow.models.get_model_info(lr[0].model_uri).signature
    assert "degree_rate" in signature.inputs.input_names()


def test_second_run_hits_the_cache(first_run: tuple[Any, dict[str, Any], Path]) -> None:
    _, out1, root = first_run
    state, out2 = _run_pipeline(root)
    assert state.is_completed()
    runs = _task_states(state.state_details.flow_run_id, expect=5)
    cached = [r for r in runs if r.state.name == "Cached"]
    computed = [r for r in runs if r.state.name == "Completed" and not r.name.startswith("track")]
    assert cached, [(r.name, r.state.name) for r in runs]
    assert not computed, [(r.name, r.state.name) for r in computed]
    assert out1["features"] == out2["features"]


def test_task_failing_once_is_retried(
    on_servers: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    marker = tmp_path / "failed-once"
    monkeypatch.setenv("STYLEPREDICT_FAIL_ONCE", f"features:{marker}")
    from flows.pipeline import features_flow, ingest_flow, simulate_flow

    sims = simulate_flow(
        str(tmp_path / "sim"), episodes=1, vehicles=6, lanes=2, duration=8.0, seed=1
    )
    ingested = ingest_flow([sims[0]["mcap"]], str(tmp_path))
    state = features_flow([ingested["ingested"][0]["tracks"]], str(tmp_path), return_state=True)
    assert marker.exists(), "the injected failure did not fire"
    assert state.is_completed(), state.message
    runs = _task_states(state.state_details.flow_run_id)
    assert [r.run_count for r in runs] == [2]


def test_tracking_outage_keeps_outputs_and_rerun_logs_without_recomputing(
    on_servers: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        closed_port = s.getsockname()[1]
    root = tmp_path / "data"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"http://127.0.0.1:{closed_port}")  # nobody there
    state, _ = _run_pipeline(root)
    assert state.is_failed()
    assert "MLflow at http://127.0.0.1" in (state.message or "") or "MLflow" in str(
        state.result(raise_on_failure=False)
    )
    assert list((root / "features").glob("*.features.parquet")), "computed features were lost"
    assert list((root / "tracks").glob("*.parquet"))

    monkeypatch.setenv("MLFLOW_TRACKING_URI", on_servers["mlflow"].url)
    state, out = _run_pipeline(root)
    assert state.is_completed(), state.message
    assert out["mlflow"]["run_id"]
    runs = _task_states(state.state_details.flow_run_id, expect=5)
    recomputed = [
        r.name for r in runs if r.state.name == "Completed" and not r.name.startswith("track")
    ]
    assert not recomputed


def test_nightly_deployment_schedule_is_registered(
    on_servers: dict[str, Any], tmp_path: Path
) -> None:
    from prefect.client.orchestration import get_client

    from flows.deployments import NIGHTLY_NAME, register

    register(str(tmp_path / "incoming"), str(tmp_path / "data"), cron="30 3 * * *")
    with get_client(sync_client=True) as client:
        deployment = client.read_deployment_by_name(f"nightly/{NIGHTLY_NAME}")
    crons = [s.schedule.cron for s in deployment.schedules]
    assert crons == ["30 3 * * *"]
    assert deployment.parameters["folder"] == str(tmp_path / "incoming")


def test_dask_local_cluster_gives_the_same_features(
    on_servers: dict[str, Any], tmp_path: Path
) -> None:
    from flows.pipeline import features_flow, ingest_flow, simulate_flow, task_runner

    sims = simulate_flow(
        str(tmp_path / "sim"), episodes=2, vehicles=6, lanes=2, duration=8.0, seed=5
    )
    ingested = ingest_flow([s["mcap"] for s in sims], str(tmp_path))
    tracks = sorted(r["tracks"] for r in ingested["ingested"])
    threads = features_flow(tracks, str(tmp_path / "threads"))
    dask_flow = features_flow.with_options(task_runner=task_runner(dask_local=True))
    dask = dask_flow(tracks, str(tmp_path / "dask"))
    assert len(threads) == len(dask) == 2
    for a, b in zip(
        sorted(threads, key=lambda r: r["tracks"]),
        sorted(dask, key=lambda r: r["tracks"]),
        strict=True,
    ):
        fa, fb = pl.read_parquet(a["features"]), pl.read_parquet(b["features"])
        assert fa.equals(fb)
        assert pl.read_parquet(a["styles"]).equals(pl.read_parquet(b["styles"]))


def test_nightly_processes_each_log_once_and_lists_failures(
    on_servers: dict[str, Any], tmp_path: Path
) -> None:
    from flows.nightly import nightly_flow, read_manifest
    from flows.pipeline import simulate_flow

    incoming = tmp_path / "incoming"
    simulate_flow(str(incoming), episodes=1, vehicles=6, lanes=2, duration=8.0, seed=2)
    (incoming / "broken.mcap").write_bytes(b"\x89MCAP0\r\n" + b"garbage" * 20)
    (incoming / "broken.mcap.done").touch()  # no footer: the producer's marker says complete
    first = nightly_flow(str(incoming), str(tmp_path / "data"))
    assert first["new"] == 2
    assert len(first["done"]) == 1 and first["done"][0].endswith("s2.mcap")
    assert [Path(p).name for p, _ in first["failed"]] == ["broken.mcap"]
    manifest = read_manifest(tmp_path / "data")
    assert sorted(e["status"] for e in manifest.values()) == ["done", "failed"]
    again = nightly_flow(str(incoming), str(tmp_path / "data"))
    assert again["new"] == 0
