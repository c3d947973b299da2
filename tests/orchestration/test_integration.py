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
from polars.testing import assert_frame_equal

from stylepredict.commands.flows import load_flows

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
    pipeline_flow = load_flows("pipeline").pipeline_flow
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
    client = MlflowClient(on_servers["mlflow"].url)
    run = client.get_run(out["mlflow"]["run_id"])
    assert run.info.status == "FINISHED"
    assert run.info.run_name == "pipeline sim 3×8 vehicles seed3"
    assert out["mlflow"]["experiment"] == "stylepredict-pipeline"
    assert run.data.tags.get("mlflow.source.git.commit")
    # the run opened when the flow started: before its first task ran
    tasks = _task_states(state.state_details.flow_run_id, expect=5)
    first_task = min(r.start_time for r in tasks if r.start_time is not None)
    assert run.info.start_time / 1000 <= first_task.timestamp()
    # κ per window as stepped metrics, one name for every window
    raw = {m.step: m.value for m in client.get_metric_history(run.info.run_id, "kappa_raw")}
    scaled = {m.step: m.value for m in client.get_metric_history(run.info.run_id, "kappa_scaled")}
    for t in (5, 15, 31):
        assert raw[t] > scaled[t] >= 1.0
    metrics = run.data.metrics
    assert "tde_n/ALL" in metrics and "kappa_reg" in metrics
    assert 0.0 <= metrics["weighted_accuracy"] <= 1.0  # the champion's, a fraction
    params = run.data.params
    assert params["engine.radius"] == "20.0"
    assert params["simulation.vehicles"] == str(TINY["vehicles"])
    datasets = run.inputs.dataset_inputs
    assert len(datasets) == TINY["simulate_episodes"]
    assert all(d.dataset.name.endswith(".mcap") for d in datasets)
    assert {t.value for d in datasets for t in d.tags} == {"input"}
    artifacts = {a.path for a in client.list_artifacts(run.info.run_id, "tables")}
    assert {
        "tables/condition_numbers.md",
        "tables/condition_numbers.csv",
        "tables/tde_summary.md",
        "tables/table_iv.csv",
    } <= artifacts
    figures = {a.path for a in client.list_artifacts(run.info.run_id, "figures")}
    assert figures == {"figures/fig5_condition.png"}
    # one child run per compared model, same metric names, fractions
    children = client.search_runs(
        [run.info.experiment_id], f"tags.mlflow.parentRunId = '{run.info.run_id}'"
    )
    by_model = {c.data.tags["stylepredict.model"]: c for c in children}
    from stylepredict.models.evaluation import REFERENCE_ROWS

    # every compared row: the models asked for, the majority class and the reference rows
    # (observation length only, speed only, ...) whose inputs the run has
    assert (
        {*TINY["models"], "majority"}
        <= set(by_model)
        <= {
            *TINY["models"],
            "majority",
            *REFERENCE_ROWS,
        }
    )
    for child in children:
        assert child.info.status == "FINISHED"
        assert 0.0 <= child.data.metrics["weighted_accuracy"] <= 1.0
    # the scoreable models are MLflow models with the predict signature; one is the champion
    logged = mlflow.search_logged_models(
        experiment_ids=[run.info.experiment_id], output_format="list"
    )
    names = {m.name for m in logged if m.source_run_id in {c.info.run_id for c in children}}
    assert {"lr", "mlp"} <= names, names
    info = mlflow.models.get_model_info("models:/stylepredict-behavior@champion")
    assert "degree_rate" in info.signature.inputs.input_names()
    assert info.signature.outputs.input_names() == ["behavior", "p_aggressive"]
    assert out["champion"]["model"] in ("lr", "mlp")
    assert out["registered"]["alias"] == "champion"


def test_second_run_hits_the_cache(first_run: tuple[Any, dict[str, Any], Path]) -> None:
    _, out1, root = first_run
    state, out2 = _run_pipeline(root)
    assert state.is_completed()
    runs = _task_states(state.state_details.flow_run_id, expect=5)
    cached = [r for r in runs if r.state.name == "Cached"]
    computed = [r for r in runs if r.state.name == "Completed"]
    assert cached, [(r.name, r.state.name) for r in runs]
    assert not computed, [(r.name, r.state.name) for r in computed]
    assert out1["features"] == out2["features"]


def test_task_failing_once_is_retried(
    on_servers: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    marker = tmp_path / "failed-once"
    monkeypatch.setenv("STYLEPREDICT_FAIL_ONCE", f"features:{marker}")
    flows = load_flows("pipeline")
    sims = flows.simulate_flow(
        str(tmp_path / "sim"), episodes=1, vehicles=6, lanes=2, duration=8.0, seed=1
    )
    ingested = flows.ingest_flow([sims[0]["mcap"]], str(tmp_path))
    state = flows.features_flow(
        [ingested["ingested"][0]["tracks"]], str(tmp_path), return_state=True
    )
    assert marker.exists(), "the injected failure did not fire"
    assert state.is_completed(), state.message
    runs = _task_states(state.state_details.flow_run_id)
    assert [r.run_count for r in runs] == [2]


def test_tracking_outage_fails_fast_naming_server_and_experiment(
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
    message = str(state.result(raise_on_failure=False))
    assert f"127.0.0.1:{closed_port}" in message and "stylepredict-pipeline" in message
    assert not list(root.glob("tracks/*.parquet")), "work started although nothing is tracked"

    monkeypatch.setenv("MLFLOW_TRACKING_URI", on_servers["mlflow"].url)
    state, out = _run_pipeline(root)
    assert state.is_completed(), state.message
    assert out["mlflow"]["run_id"]


def test_nightly_deployment_binds_the_work_pool(on_servers: dict[str, Any], tmp_path: Path) -> None:
    from prefect.client.orchestration import get_client

    deployments = load_flows("deployments")
    deployments.register(str(tmp_path / "incoming"), str(tmp_path / "data"), cron="30 3 * * *")
    with get_client(sync_client=True) as client:
        deployment = client.read_deployment_by_name(f"nightly/{deployments.POOL_NAME}")
    assert [s.schedule.cron for s in deployment.schedules] == ["30 3 * * *"]
    assert deployment.parameters["folder"] == str(tmp_path / "incoming")
    assert deployment.work_pool_name == "stylepredict"
    assert deployment.entrypoint == "flows/nightly.py:nightly_flow"
    steps = deployment.pull_steps or []
    workdir = steps[0]["prefect.deployments.steps.set_working_directory"]["directory"]
    assert (
        Path(workdir).is_absolute()
        and (Path(workdir) / deployment.entrypoint.split(":")[0]).is_file()
    )
    assert deployments.SERVE_NAME != deployments.POOL_NAME != "nightly-yaml"


def test_deploy_command_prints_its_line_not_prefects_chatter(
    on_servers: dict[str, Any], tmp_path: Path
) -> None:
    """``flow.deploy`` prints a process-pool notice, "Successfully created/updated all
    deployments!" and a table on stdout; ``stylepredict deploy`` prints its one line."""
    import os
    import subprocess

    from real_servers import BIN

    (tmp_path / "incoming").mkdir()
    env = {**os.environ, "STYLEPREDICT_DATA_DIR": str(tmp_path / "data")}
    argv = [str(BIN / "stylepredict"), "deploy", str(tmp_path / "incoming")]
    argv += ["--data-dir", str(tmp_path / "data"), "--cron", "45 4 * * *"]
    proc = subprocess.run(
        argv, capture_output=True, text=True, timeout=180, cwd=tmp_path, env=env, check=False
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout + proc.stderr
    for chatter in ("Successfully created/updated", "process work pool", "Deployments"):
        assert chatter not in out, out
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("registered nightly/nightly-pool ("), lines
    assert "prefect worker start --pool stylepredict" in lines[0]
    from prefect.client.orchestration import get_client

    with get_client(sync_client=True) as client:
        deployment = client.read_deployment_by_name("nightly/nightly-pool")
    assert [s.schedule.cron for s in deployment.schedules] == ["45 4 * * *"]
    assert deployment.work_pool_name == "stylepredict"


def test_dask_local_cluster_gives_the_same_features(
    on_servers: dict[str, Any], tmp_path: Path
) -> None:
    flows = load_flows("pipeline")
    task_runner = load_flows("runners").task_runner
    sims = flows.simulate_flow(
        str(tmp_path / "sim"), episodes=2, vehicles=6, lanes=2, duration=8.0, seed=5
    )
    ingested = flows.ingest_flow([s["mcap"] for s in sims], str(tmp_path))
    tracks = sorted(r["tracks"] for r in ingested["ingested"])
    threads = flows.features_flow(tracks, str(tmp_path / "threads"))
    dask_flow = flows.features_flow.with_options(task_runner=task_runner(dask_local=True))
    dask = dask_flow(tracks, str(tmp_path / "dask"))
    assert len(threads) == len(dask) == 2
    for a, b in zip(
        sorted(threads, key=lambda r: r["tracks"]),
        sorted(dask, key=lambda r: r["tracks"]),
        strict=True,
    ):
        assert_frame_equal(pl.read_parquet(a["features"]), pl.read_parquet(b["features"]))
        assert_frame_equal(pl.read_parquet(a["styles"]), pl.read_parquet(b["styles"]))


def _lr_bundle(folder: Path) -> str:
    """An LR scoring bundle fitted on three example episodes (centrality with kinematics)."""
    from orchestration_helpers import example_traffic

    from stylepredict.engine.features import EngineParams, compute_features
    from stylepredict.pipeline import fit_final_models

    engine = EngineParams(kinematic_features=True)
    tracks, labels = example_traffic(3, 0)
    features = compute_features(tracks, engine)
    return str(fit_final_models(features, labels, folder, engine, names=("lr",))["lr"])


def test_nightly_scores_each_log_once_and_lists_failures(
    on_servers: dict[str, Any], tmp_path: Path
) -> None:
    from stylepredict.pipeline.nightly import read_manifest

    bundle = _lr_bundle(tmp_path / "models")
    incoming = tmp_path / "incoming"
    load_flows("pipeline").simulate_flow(
        str(incoming), episodes=1, vehicles=6, lanes=2, duration=8.0, seed=2
    )
    (incoming / "broken.mcap").write_bytes(b"\x89MCAP0\r\n" + b"garbage" * 20)
    (incoming / "broken.mcap.done").touch()  # no footer: the producer's marker says complete
    nightly_flow = load_flows("nightly").nightly_flow
    first = nightly_flow(str(incoming), str(tmp_path / "data"), model=bundle)
    assert first["new"] == 2
    assert len(first["done"]) == 1 and first["done"][0].endswith("s2.mcap")
    assert [Path(p).name for p, _ in first["failed"]] == ["broken.mcap"]
    log = first["done"][0]
    scores = pl.read_parquet(first["scores"][log])
    assert scores["behavior"].null_count() == 0 and scores.height > 0
    # the scores name their log (file and column) and the model folder that made them
    assert Path(first["scores"][log]).name.startswith(f"{Path(log).stem}-")
    assert set(scores["source"]) == {log}
    assert set(scores["model_uri"]) == {str(Path(bundle).resolve())}
    manifest = read_manifest(tmp_path / "data")
    assert sorted(e["status"] for e in manifest.values()) == ["done", "failed"]
    again = nightly_flow(str(incoming), str(tmp_path / "data"), model=bundle)
    assert again["new"] == 0


def test_nightly_scores_match_the_score_command_and_a_run_without_a_model_gives_logs_back(
    on_servers: dict[str, Any], tmp_path: Path
) -> None:
    """A log whose clock starts at 1000 s: the nightly flow's scores equal ``score``'s (events
    on the log's own clock). A run that cannot get its model fails and gives its claims back,
    so the next run, with a model, scores the log."""
    from orchestration_helpers import example_traffic

    from stylepredict.claims import claim_status
    from stylepredict.models.bundle import load_scoring_model
    from stylepredict.pipeline.cache import input_hash
    from stylepredict.pipeline.score import score_inputs
    from stylepredict.tracking import TrackingError

    bundle = _lr_bundle(tmp_path / "models")
    incoming = tmp_path / "incoming"
    incoming.mkdir()
    log = incoming / "drive-2026-12-25.csv"
    new, _ = example_traffic(1, 1)
    new.select("agent_id", (pl.col("t") + 1000.0).alias("t"), "x", "y").write_csv(log)
    (incoming / "drive-2026-12-25.csv.done").touch()
    nightly_flow = load_flows("nightly").nightly_flow
    data = tmp_path / "data"
    state = nightly_flow(
        str(incoming),
        str(data),
        model="models:/stylepredict-behavior@no-such-alias",
        return_state=True,
    )
    assert state.is_failed()
    with pytest.raises(TrackingError, match="no-such-alias"):
        state.result()
    assert claim_status(incoming, input_hash(log)) is None, "the log's claim was kept"
    run = nightly_flow(str(incoming), str(data), model=bundle)
    assert run["done"] == [str(log)]
    nightly = pl.read_parquet(run["scores"][str(log)])
    assert Path(run["scores"][str(log)]).name.startswith("drive-2026-12-25-")
    cli = score_inputs([log], load_scoring_model(bundle))
    assert cli.explode("events").drop_nulls("events").height > 0, "no events to compare"
    times = cli.explode("events").unnest("events").drop_nulls("t")["t"]
    assert times.min() >= 1000.0
    assert_frame_equal(
        nightly.drop("source", "model_uri").sort("agent_id"),
        cli.drop("source", "model_uri").sort("agent_id"),
    )
