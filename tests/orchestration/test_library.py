"""The library side of orchestration, without servers: cache keys, tracking runs, the champion
rule, nightly folder checks, the serve/deploy refusals, and who may import what."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import polars as pl
import pytest

from stylepredict import pipeline
from stylepredict.pipeline import cache

CLI = str(Path(sys.executable).parent / "stylepredict")
PACKAGE = Path(pipeline.__file__).resolve().parents[1]


def test_cache_key_changes_with_the_package_source(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    src = tmp_path / "pkg"
    src.mkdir()
    (src / "a.py").write_text("x = 1\n")
    data = tmp_path / "log.bin"
    data.write_bytes(b"abc")
    monkeypatch.setattr(cache, "PACKAGE_ROOT", src)
    cache.source_fingerprint.cache_clear()
    before = cache.cache_key("ingest", [data], rate=10.0)
    assert cache.cache_key("ingest", [data], rate=10.0) == before
    (src / "a.py").write_text("x = 2\n")
    cache.source_fingerprint.cache_clear()
    after = cache.cache_key("ingest", [data], rate=10.0)
    cache.source_fingerprint.cache_clear()
    assert after != before


def test_each_input_is_hashed_once_while_unchanged(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import hashlib

    calls: list[str] = []
    real = cache.content_hash

    def counting(path: str | Path | bytes) -> str:
        calls.append(str(path))
        return real(path)

    monkeypatch.setattr(cache, "content_hash", counting)
    log = tmp_path / "big.mcap"
    log.write_bytes(b"x" * 1000)
    keys = {cache.cache_key(step, [log]) for step in ("ingest", "features", "score")}
    assert len(keys) == 3 and calls == [str(log)]
    assert cache.input_hash(log) == hashlib.sha256(b"x" * 1000).hexdigest()
    log.write_bytes(b"y" * 1001)  # a changed file is hashed again
    assert cache.input_hash(log) == hashlib.sha256(b"y" * 1001).hexdigest()
    assert len(calls) == 2


@pytest.mark.parametrize(
    ("scores", "champion", "beats"),
    [
        ({"lr": 0.8, "svm": 0.9, "mlp": 0.85, "majority": 0.5}, "svm", True),
        ({"lr": 0.9, "svm": 0.9, "mlp": 0.9, "majority": 0.5}, "lr", True),  # ties: simplest
        ({"mlp": 0.7, "svm": 0.7, "rnn": 0.99, "majority": 0.5}, "rnn", True),
        ({"mlp": 0.7, "rnn": 0.7, "majority": 0.5}, "mlp", True),  # a tie: mlp < rnn
        # the baselines are logged but never champion
        ({"lr": 0.6, "cheung": 0.99, "dane": 0.99, "majority": 0.5}, "lr", True),
        ({"lr": 0.5, "mlp": 0.45, "majority": 0.5}, "lr", False),
    ],
)
def test_champion_rule(scores: dict[str, float], champion: str, beats: bool) -> None:
    table = pl.DataFrame({"model": list(scores), "weighted_accuracy": list(scores.values())})
    chosen = pipeline.choose_champion(table)
    assert chosen["model"] == champion
    assert chosen["beats_majority"] is beats


def test_run_fails_on_error_and_children_nest(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mlflow.tracking import MlflowClient

    from stylepredict import tracking

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    with pytest.raises(RuntimeError, match="boom"), tracking.start_run("t", "failing") as run:
        assert run is not None
        failed_id = run.run_id
        child = run.child("failing / child")
        child.metrics({"weighted_accuracy": 0.75, "skipped": float("nan")})
        child.end()
        run.metrics({"kappa_raw": 10.0}, step=5)
        run.metrics({"kappa_raw": 20.0}, step=15)
        raise RuntimeError("boom")
    client = MlflowClient(uri)
    parent = client.get_run(failed_id)
    assert parent.info.status == "FAILED"
    assert parent.info.run_name == "failing"
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=PACKAGE, check=False
    ).stdout.strip()
    assert parent.data.tags.get("mlflow.source.git.commit") == (commit or None)
    history = client.get_metric_history(failed_id, "kappa_raw")
    assert sorted((m.step, m.value) for m in history) == [(5, 10.0), (15, 20.0)]
    (kid,) = client.search_runs(
        [parent.info.experiment_id], f"tags.mlflow.parentRunId = '{failed_id}'"
    )
    assert kid.info.status == "FINISHED"
    assert kid.data.metrics == {"weighted_accuracy": 0.75}
    assert client.get_experiment(parent.info.experiment_id).name == "stylepredict-t"


def test_unreachable_store_names_server_and_experiment(monkeypatch: pytest.MonkeyPatch) -> None:
    import socket

    from stylepredict import tracking

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"http://127.0.0.1:{port}")
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_TIMEOUT", "2")
    with pytest.raises(tracking.TrackingError) as err, tracking.start_run("pipeline", "x"):
        pass
    text = str(err.value)
    assert f"127.0.0.1:{port}" in text and "stylepredict-pipeline" in text


def test_nightly_refuses_a_missing_folder(tmp_path: Path) -> None:
    from stylepredict.errors import ConfigError
    from stylepredict.pipeline.nightly import new_logs

    with pytest.raises(ConfigError, match="no such folder"):
        new_logs(tmp_path / "nope", tmp_path)


def _cli(args: list[str], tmp_path: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "PREFECT_API_URL"}
    env["PREFECT_HOME"] = str(tmp_path / "prefect-home")
    return subprocess.run(
        [CLI, *args], capture_output=True, text=True, timeout=120, cwd=tmp_path, env=env
    )


@pytest.mark.parametrize("command", ["serve", "deploy"])
def test_serve_and_deploy_refuse_the_temporary_server(tmp_path: Path, command: str) -> None:
    (tmp_path / "incoming").mkdir()
    proc = _cli([command, str(tmp_path / "incoming")], tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "temporary server cannot schedule" in lines[0], lines
    assert "infra/start-local.sh" in lines[0]


def test_serve_refuses_a_missing_folder(tmp_path: Path) -> None:
    proc = _cli(["serve", str(tmp_path / "missing")], tmp_path)
    assert proc.returncode == 2
    assert "no such folder" in proc.stderr and "Traceback" not in proc.stderr


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _violations(root: Path) -> list[str]:
    bad = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        for name in _imports(path):
            top = name.split(".")[0]
            if top == "mlflow" and not rel.startswith("tracking/"):
                bad.append(f"{rel} imports {name}")
            if top in ("flows", "stylepredict_flows") and not rel.startswith("commands/"):
                bad.append(f"{rel} imports {name}")
            if top == "prefect" and not rel.startswith("commands/"):
                bad.append(f"{rel} imports {name}")
    return bad


def test_only_tracking_imports_mlflow_and_only_the_cli_loads_flows(tmp_path: Path) -> None:
    assert _violations(PACKAGE) == []
    # the check can fail: a forbidden import in a copy of the package is reported
    copy = tmp_path / "stylepredict"
    (copy / "pipeline").mkdir(parents=True)
    (copy / "pipeline" / "bad.py").write_text("import mlflow\nfrom flows.tasks import x\n")
    assert sorted(_violations(copy)) == [
        "pipeline/bad.py imports flows.tasks",
        "pipeline/bad.py imports mlflow",
    ]


def test_each_route_has_its_own_deployment_and_a_loadable_entrypoint() -> None:
    import yaml
    from prefect.flows import load_flow_from_entrypoint

    from stylepredict.commands.flows import load_flows

    deployments = load_flows("deployments")
    served = deployments.serve_deployment("/data/in", "/data/root", cron="* * * * *")
    path = served.entrypoint.split(":")[0]
    assert Path(path).is_absolute() and Path(path).is_file()
    assert load_flow_from_entrypoint(served.entrypoint).name == "nightly"
    repo = PACKAGE.parent
    spec = yaml.safe_load((repo / "prefect.yaml").read_text())
    (yaml_deployment,) = spec["deployments"]
    assert "pull" not in spec  # prefect deploy records the clone's folder itself
    assert (repo / yaml_deployment["entrypoint"].split(":")[0]).is_file()
    assert yaml_deployment["work_pool"]["name"] == deployments.WORK_POOL
    names = {served.name, deployments.POOL_NAME, yaml_deployment["name"]}
    assert len(names) == 3
