"""``evaluate`` logs every compared model as an MLflow model and registers the champion by the
written rule (best weighted accuracy, ties to the simpler model), through the pipeline's code."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest
from orchestration_helpers import example_traffic

from stylepredict.cli import main
from stylepredict.engine.features import EngineParams, compute_features
from stylepredict.tracks import write_tracks

SIMPLEST_FIRST = ("lr", "svm", "mlp", "rnn")  # the champion candidates, as documented
RADIUS_M = 15.0  # [m] not the default radius: the registered model must carry it


def _rule(models: list[dict[str, Any]]) -> str:
    """The champion rule, applied here to the JSON table."""
    scores = {str(m["model"]): m["weighted_accuracy"] for m in models}
    best: tuple[str, float] | None = None
    for name in SIMPLEST_FIRST:
        value = scores.get(name)
        if value is not None and (best is None or float(value) > best[1] + 1e-9):
            best = (name, float(value))
    assert best is not None
    return best[0]


def test_evaluate_logs_every_model_and_registers_the_champion(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import mlflow
    from mlflow.tracking import MlflowClient

    from stylepredict.models import make_model
    from stylepredict.models.labels import join_labels

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    tracks, labels = example_traffic(4, 0)
    path = write_tracks(tracks, tmp_path / "tracks.parquet")
    labels.write_csv(tmp_path / "labels.csv")
    out = tmp_path / "table.json"
    argv = ["evaluate", "--tracks", str(path), "--labels", str(tmp_path / "labels.csv")]
    argv += ["--models", "lr,svm,cheung", "--folds", "2", "--no-tune", "--permutations", "0"]
    argv += ["--bootstrap", "0", "--no-references", "--radius", str(RADIUS_M), "--json", str(out)]
    assert main(argv) == 0
    err = capsys.readouterr().err
    payload = json.loads(out.read_text())
    logged = payload["mlflow"]
    assert sorted(logged["models"]) == ["cheung", "lr", "svm"]  # every trained model
    chosen = _rule(payload["models"])
    assert logged["champion"]["model"] == chosen
    assert f"registered {chosen} as stylepredict-behavior@champion" in err

    client = MlflowClient(uri)
    version = client.get_model_version_by_alias("stylepredict-behavior", "champion")
    assert version.tags["model"] == chosen
    run = client.get_run(logged["run"]["run_id"])
    assert run.info.status == "FINISHED"
    assert client.get_experiment(run.info.experiment_id).name == "stylepredict-evaluate"
    assert json.loads(run.data.params["engine.radius"]) == RADIUS_M
    children = client.search_runs(
        [run.info.experiment_id], f"tags.mlflow.parentRunId = '{run.info.run_id}'"
    )
    by_model = {r.data.tags["stylepredict.model"]: r for r in children}
    assert set(by_model) == {m["model"] for m in payload["models"]}
    for m in payload["models"]:
        got = by_model[m["model"]].data.metrics.get("weighted_accuracy")
        assert got == pytest.approx(m["weighted_accuracy"])
    assert version.source == logged["models"][chosen]  # the chosen model's logged model
    assert version.run_id == by_model[chosen].info.run_id

    # the registered model is the chosen model refitted on every labelled agent
    mlflow.set_tracking_uri(uri)
    pyfunc = mlflow.pyfunc.load_model("models:/stylepredict-behavior@champion")
    feats = compute_features(tracks, EngineParams(radius=RADIUS_M))
    columns = pyfunc.metadata.get_input_schema().input_names()
    joined = join_labels(feats.select("episode_id", "agent_id"), labels)
    X = feats.select(columns).to_numpy().astype(np.float64)
    memory = make_model(chosen, random_state=0).fit(
        X[joined["_pos"].to_numpy()], joined["behavior"].to_numpy().astype(str)
    )
    want = memory.predict_proba(X)[:, list(memory.classes_).index("aggressive")]
    got = pyfunc.predict(feats.select(columns).to_pandas())
    np.testing.assert_allclose(got["p_aggressive"].to_numpy(), want, rtol=0, atol=1e-12)


def _quick_evaluate(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """``evaluate`` argv of one quick LR comparison on a store in ``tmp_path``."""
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    tracks, labels = example_traffic(4, 0)
    path = write_tracks(tracks, tmp_path / "tracks.parquet")
    labels.write_csv(tmp_path / "labels.csv")
    argv = ["evaluate", "--tracks", str(path), "--labels", str(tmp_path / "labels.csv")]
    argv += ["--models", "lr", "--folds", "2", "--no-tune", "--permutations", "0"]
    return [*argv, "--bootstrap", "0", "--no-references"]


def test_registering_again_prints_our_lines_not_mlflows_notices(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """MLflow's fluent ``register_model`` prints "Registered model … already exists" and
    "Created version …" on its own stream (no log level hides them); the second registration
    says which version it made in our words only."""
    argv = _quick_evaluate(tmp_path, monkeypatch)
    for version in (1, 2):
        assert main(argv) == 0
        captured = capsys.readouterr()
        out = captured.out + captured.err
        assert "already exists" not in out and "Created version" not in out, out
        assert f"registered lr as stylepredict-behavior@champion (version {version}," in out
        assert "MLflow: run " in out
    from mlflow.tracking import MlflowClient

    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    champion = client.get_model_version_by_alias("stylepredict-behavior", "champion")
    assert str(champion.version) == "2" and champion.description.startswith("lr: ")
    logged = client.get_logged_model(champion.source.removeprefix("models:/"))
    assert json.loads(logged.tags["mlflow.modelVersions"]) == [
        {"name": "stylepredict-behavior", "version": 2}
    ]  # the logged model links the version registered from it, as register_model does


@pytest.mark.parametrize("fault", ["refused", "not_a_list"])
def test_a_version_link_that_cannot_be_set_still_moves_the_champion(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    caplog: pytest.LogCaptureFixture,
    fault: str,
) -> None:
    """The logged model's link to its versions is decoration: mlflow.register_model warns
    when it cannot set it, and so do we; the new version still becomes the champion (a
    review found the first form raised, leaving the old champion under the alias; another,
    that a tag holding a JSON object crashed with AttributeError after the alias moved)."""
    from mlflow.exceptions import MlflowException
    from mlflow.tracking import MlflowClient

    argv = _quick_evaluate(tmp_path, monkeypatch)
    assert main(argv) == 0

    if fault == "refused":

        def refuse(*_a: Any, **_k: Any) -> None:
            raise MlflowException("tags are read-only today")

        monkeypatch.setattr(MlflowClient, "set_logged_model_tags", refuse)
        says = "read-only"
    else:
        get = MlflowClient.get_logged_model

        def odd_tag(self: MlflowClient, model_id: str) -> Any:
            logged = get(self, model_id)
            logged.tags["mlflow.modelVersions"] = '{"name": "x"}'
            return logged

        monkeypatch.setattr(MlflowClient, "get_logged_model", odd_tag)
        says = "tag is no JSON list"
    with caplog.at_level("WARNING", logger="stylepredict.tracking.models"):
        assert main(argv) == 0
    assert "could not link logged model" in caplog.text and says in caplog.text
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    champion = client.get_model_version_by_alias("stylepredict-behavior", "champion")
    assert str(champion.version) == "2"


def test_evaluate_no_mlflow_writes_no_store(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.chdir(tmp_path)
    tracks, labels = example_traffic(4, 0)
    path = write_tracks(tracks, tmp_path / "tracks.parquet")
    labels.write_csv(tmp_path / "labels.csv")
    argv = ["evaluate", "--tracks", str(path), "--labels", str(tmp_path / "labels.csv")]
    argv += ["--models", "lr", "--folds", "2", "--no-tune", "--permutations", "0"]
    argv += ["--bootstrap", "0", "--no-references", "--no-mlflow"]
    assert main(argv) == 0
    assert not (tmp_path / "mlflow.db").exists()
    assert pl.read_csv(tmp_path / "labels.csv").height == labels.height


def test_evaluate_with_mlflow_unreachable_fails_before_any_work(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import socket

    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"http://127.0.0.1:{port}")
    tracks, labels = example_traffic(2, 0)
    path = write_tracks(tracks, tmp_path / "tracks.parquet")
    labels.write_csv(tmp_path / "labels.csv")
    argv = ["evaluate", "--tracks", str(path), "--labels", str(tmp_path / "labels.csv")]
    assert main([*argv, "--models", "lr"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and str(port) in err[0], err
