"""Registry and scoring: a model registered in MLflow scores new traffic exactly as the same
model's own ``predict_proba`` does on independently computed features."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest
from orchestration_helpers import example_traffic, register_example_champion

from stylepredict.engine.features import EngineParams, compute_features
from stylepredict.tracks import write_tracks

CLI = str(Path(sys.executable).parent / "stylepredict")
ENGINE = EngineParams(kinematic_features=True, window=11)  # not the default window


def _episodes(n: int, first_seed: int) -> tuple[pl.DataFrame, pl.DataFrame]:
    return example_traffic(n, first_seed)  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def registered(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """LR and MLP fitted on four episodes, logged to a SQLite MLflow, LR registered champion."""
    root = tmp_path_factory.mktemp("registry")
    uri = f"sqlite:///{root / 'mlflow.db'}"
    old = os.environ.get("MLFLOW_TRACKING_URI")
    os.environ["MLFLOW_TRACKING_URI"] = uri
    try:
        made = register_example_champion(root, ENGINE)
    finally:
        if old is None:
            os.environ.pop("MLFLOW_TRACKING_URI", None)
        else:
            os.environ["MLFLOW_TRACKING_URI"] = old
    return {"uri": uri, "root": root, **made}


def test_champion_is_registered_with_signature_and_children(registered: dict[str, Any]) -> None:
    import mlflow
    from mlflow.tracking import MlflowClient

    client = MlflowClient(registered["uri"])
    version = client.get_model_version_by_alias("stylepredict-behavior", "champion")
    assert version.tags["model"] == "lr"  # the tie went to the simpler model
    assert registered["logged"]["registered"]["version"] == str(version.version)
    mlflow.set_tracking_uri(registered["uri"])
    info = mlflow.models.get_model_info("models:/stylepredict-behavior@champion")
    spec = json.loads((Path(registered["bundles"]["lr"]) / "scoring.json").read_text())
    assert info.signature.inputs.input_names() == spec["columns"]
    assert spec["engine"]["window"] == ENGINE.window and spec["engine"]["kinematic_features"]
    assert info.signature.outputs.input_names() == ["behavior", "p_aggressive"]
    children = client.search_runs(
        [registered["run"]["experiment_id"]],
        f"tags.mlflow.parentRunId = '{registered['run']['run_id']}'",
    )
    assert sorted(r.data.tags["stylepredict.model"] for r in children) == ["lr", "majority", "mlp"]
    assert all(r.info.status == "FINISHED" for r in children)
    assert {r.data.metrics["weighted_accuracy"] for r in children} == {0.9, 0.5}
    logged = mlflow.search_logged_models(
        experiment_ids=[registered["run"]["experiment_id"]], output_format="list"
    )
    assert sorted(m.name for m in logged) == ["lr", "mlp"]  # in the run's own experiment
    assert {m.source_run_id for m in logged} <= {r.info.run_id for r in children}


def test_score_with_registered_model_equals_predict_proba(
    registered: dict[str, Any], tmp_path: Path
) -> None:
    from stylepredict.models import load_model

    tracks, _ = _episodes(2, 10)  # traffic the model has not seen
    path = write_tracks(tracks, tmp_path / "new.parquet")
    out = tmp_path / "scores.parquet"
    proc = subprocess.run(
        [CLI, "score", str(path), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env={**os.environ, "MLFLOW_TRACKING_URI": registered["uri"]},
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    scores = pl.read_parquet(out)
    assert scores.columns[:5] == [
        "episode_id",
        "agent_id",
        "behavior",
        "p_aggressive",
        "dominant_style",
    ]
    # the reference: the same fitted LR, features computed here with the training parameters
    model = load_model(registered["bundles"]["lr"])
    feats = compute_features(tracks, ENGINE)
    from stylepredict.engine.features import OBSERVATION_LENGTH_COLUMNS
    from stylepredict.models.bundle import read_scoring_spec

    # the features the engine computes, less the observation-length columns (a confound the
    # classifiers never read); the bundle names the same columns in the same order
    cols = [
        c
        for c in feats.columns
        if c not in ("episode_id", "agent_id") and c not in OBSERVATION_LENGTH_COLUMNS
    ]
    assert read_scoring_spec(registered["bundles"]["lr"])["columns"] == cols
    expected = model.predict_proba(feats.select(cols).to_numpy().astype(np.float64))
    p_ref = expected[:, list(model.classes_).index("aggressive")]
    joined = feats.select(
        pl.col("episode_id").cast(pl.String), pl.col("agent_id").cast(pl.String)
    ).with_columns(pl.Series("p_ref", p_ref))
    both = joined.join(scores, on=["episode_id", "agent_id"], how="inner")
    assert both.height == feats.height == scores.height
    np.testing.assert_allclose(both["p_aggressive"], both["p_ref"], rtol=0, atol=1e-12)
    want = np.where(both["p_ref"].to_numpy() >= 0.5, "aggressive", "conservative")
    assert both["behavior"].to_list() == want.tolist()


def test_pyfunc_predict_matches_the_bundle(registered: dict[str, Any]) -> None:
    import mlflow

    from stylepredict.models.bundle import load_scoring_model

    mlflow.set_tracking_uri(registered["uri"])
    pyfunc = mlflow.pyfunc.load_model("models:/stylepredict-behavior@champion")
    bundle = load_scoring_model(registered["bundles"]["lr"])
    feats = compute_features(_episodes(1, 20)[0], bundle.engine)
    got = pyfunc.predict(feats.select(bundle.columns).to_pandas())
    want = bundle.predict_table(feats)
    np.testing.assert_allclose(got["p_aggressive"].to_numpy(), want["p_aggressive"].to_numpy())
    assert got["behavior"].tolist() == want["behavior"].to_list()


def test_score_without_a_registered_model_is_one_line(tmp_path: Path) -> None:
    tracks, _ = _episodes(1, 0)
    path = write_tracks(tracks, tmp_path / "t.parquet")
    proc = subprocess.run(
        [CLI, "score", str(path), "-o", str(tmp_path / "s.parquet")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env={k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"},
        check=False,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "stylepredict-behavior@champion" in lines[0], lines
    assert "stylepredict demo" in lines[0]
    assert not (tmp_path / "mlflow.db").exists(), "probing for a model created a store"


def test_a_model_folder_scores_with_its_own_engine_parameters(
    registered: dict[str, Any], tmp_path: Path
) -> None:
    """The bundle's window (11) is not the engine default: features follow the model."""
    from stylepredict.models.bundle import load_scoring_model
    from stylepredict.pipeline.score import score_inputs

    tracks, _ = _episodes(1, 30)
    path = write_tracks(tracks, tmp_path / "t.parquet")
    bundle = load_scoring_model(registered["bundles"]["mlp"])
    assert bundle.engine == ENGINE
    got = score_inputs([path], bundle)
    default = compute_features(tracks, replace(ENGINE, window=15))
    same = compute_features(tracks, ENGINE)
    X_same = same.select(bundle.columns).to_numpy().astype(np.float64)
    X_default = default.select(bundle.columns).to_numpy().astype(np.float64)
    assert not np.allclose(X_same, X_default)
    p = bundle.predict_proba(X_same)[:, bundle.classes.index("aggressive")]
    np.testing.assert_allclose(got["p_aggressive"].to_numpy(), p)


def test_annotate_uses_the_registered_models_features(
    registered: dict[str, Any], tmp_path: Path
) -> None:
    """A model trained with kinematic features annotates a log (the engine follows the model)."""
    from mcap.reader import make_reader

    from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

    episode = simulate_episode(ScenarioConfig(vehicles=6, lanes=2, duration=8.0), 4)
    log = episode.write(tmp_path)["mcap"]
    out = tmp_path / "annotated.mcap"
    proc = subprocess.run(
        [CLI, "annotate", str(log), "-o", str(out), "--model", "models:/stylepredict-behavior/1"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env={**os.environ, "MLFLOW_TRACKING_URI": registered["uri"]},
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "model:lr" in proc.stdout
    with open(out, "rb") as fh:
        topics = {c.topic for c in make_reader(fh).get_summary().channels.values()}
    assert "/stylepredict/behavior" in topics


def test_a_batch_with_a_bad_input_scores_the_others_and_names_it(
    registered: dict[str, Any], tmp_path: Path
) -> None:
    """One corrupt log among good ones: the good ones are scored and written, the bad one is
    named, the exit status is not 0; the scores say which registered version made them and
    how long each agent was seen, and the downloaded model does not outlive the command."""
    from mlflow.tracking import MlflowClient

    first, _ = _episodes(1, 0)
    second, _ = _episodes(1, 1)
    good = [
        write_tracks(first, tmp_path / "a.parquet"),
        write_tracks(second, tmp_path / "c.parquet"),
    ]
    bad = tmp_path / "b.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"not a log" * 30)
    out = tmp_path / "scores.parquet"
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    proc = subprocess.run(
        [CLI, "score", str(good[0]), str(bad), str(good[1]), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env={**os.environ, "MLFLOW_TRACKING_URI": registered["uri"], "TMPDIR": str(scratch)},
        check=False,
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert str(bad) in proc.stderr and "1 of 3 input(s) could not be scored" in proc.stderr
    scores = pl.read_parquet(out)
    assert sorted(set(scores["source"])) == sorted(str(p) for p in good)
    expected = pl.concat([first, second]).group_by("episode_id", "agent_id").len()
    assert scores.height == expected.height
    counts = scores.join(
        expected.with_columns(pl.col("agent_id").cast(pl.String)),
        on=["episode_id", "agent_id"],
    )
    assert counts.height == scores.height and (counts["n_frames"] == counts["len"]).all()
    version = MlflowClient(registered["uri"]).get_model_version_by_alias(
        "stylepredict-behavior", "champion"
    )
    assert set(scores["model_uri"]) == {f"models:/stylepredict-behavior/{version.version}"}
    assert set(scores["model"]) == {"lr"}
    assert not list(scratch.glob("stylepredict-model-*")), "the downloaded model was left behind"
