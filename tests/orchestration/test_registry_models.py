"""Every model type as an MLflow model: rnn, dane and cheung (and lr for reference) are logged
pickle-free with a signature that matches ``predict`` and an input example; loaded back by URI
they give the same probabilities as the same model fitted here in memory on the same inputs;
``score`` serves rnn and cheung from a log's tracks and refuses dane in one line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest
from orchestration_helpers import example_traffic

from stylepredict.engine.features import EngineParams, agent_sequences, compute_features
from stylepredict.tracks import write_tracks

CLI = str(Path(sys.executable).parent / "stylepredict")
ENGINE = EngineParams(window=11)  # not the default window: the features must follow the model
FAST = {"rnn": {"epochs": 3, "hidden_size": 8}}  # a small RNN: seconds to fit
TYPES = ("lr", "rnn", "cheung", "dane")
SEED = 0


def _reference_inputs(tracks: pl.DataFrame) -> dict[str, Any]:
    """Every kind of input built here from the engine's public functions (not models.serving)."""
    from stylepredict.engine.graph import accumulated_edges
    from stylepredict.models.inputs import build_inputs

    feats = compute_features(tracks, ENGINE)
    return {
        "features_df": feats,
        "inputs": build_inputs(
            feats,
            sequences=agent_sequences(tracks, ENGINE),
            edges_df=accumulated_edges(tracks, ENGINE.radius),
            tracks=tracks,
            random_state=SEED,
        ),
    }


@pytest.fixture(scope="module")
def logged(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """lr, rnn, cheung and dane fitted on four episodes and logged to a SQLite MLflow; the
    comparison table makes rnn the champion."""
    from stylepredict import tracking
    from stylepredict.engine.graph import accumulated_edges
    from stylepredict.pipeline import fit_final_models
    from stylepredict.pipeline.record import log_comparison

    root = tmp_path_factory.mktemp("models")
    uri = f"sqlite:///{root / 'mlflow.db'}"
    old = os.environ.get("MLFLOW_TRACKING_URI")
    os.environ["MLFLOW_TRACKING_URI"] = uri
    tracks, labels = example_traffic(4, 0)
    ref = _reference_inputs(tracks)
    try:
        bundles = fit_final_models(
            ref["features_df"],
            labels,
            root / "models",
            ENGINE,
            seed=SEED,
            names=TYPES,
            sequences=agent_sequences(tracks, ENGINE),
            edges_df=accumulated_edges(tracks, ENGINE.radius),
            tracks=tracks,
            model_params=FAST,
        )
        assert sorted(bundles) == sorted(TYPES)
        table = pl.DataFrame(
            {
                "model": [*TYPES, "majority"],
                "weighted_accuracy": [0.7, 0.8, 0.9, 0.9, 0.5],
                "accuracy": [0.7, 0.8, 0.9, 0.9, 0.6],
            }
        )
        table.write_parquet(root / "table.parquet")
        (root / "details.json").write_text("{}")
        ref["features_df"].write_parquet(root / "features.parquet")
        cmp = {
            "table": str(root / "table.parquet"),
            "details": str(root / "details.json"),
            "models": bundles,
        }
        with tracking.start_run("test-models", "every model type") as run:
            assert run is not None
            out = log_comparison(run, "every model type", cmp, str(root / "features.parquet"))
    finally:
        if old is None:
            os.environ.pop("MLFLOW_TRACKING_URI", None)
        else:
            os.environ["MLFLOW_TRACKING_URI"] = old
    return {"uri": uri, "root": root, "bundles": bundles, "tracks": tracks, "labels": labels, **out}


def _in_memory(name: str, inputs: Any, labels: pl.DataFrame) -> Any:
    """The same model fitted here, on the same labelled rows, with the same seed."""
    from stylepredict.models import make_model
    from stylepredict.models.labels import join_labels
    from stylepredict.models.registry import MODEL_INPUTS

    joined = join_labels(inputs.keys, labels)
    rows = joined["_pos"].to_numpy()
    X_all = inputs.get(MODEL_INPUTS[name])
    X = [X_all[i] for i in rows] if name == "rnn" else X_all[rows]
    model = make_model(name, random_state=SEED, **FAST.get(name, {}))
    return model.fit(X, joined["behavior"].to_numpy().astype(str))


def _pyfunc_frame(name: str, inputs: Any, columns: list[str]) -> pl.DataFrame:
    """What the logged model reads, for every agent, built without models.serving."""
    keys = inputs.keys
    if name == "rnn":
        parts = []
        for (ep, ag), seq in zip(keys.iter_rows(), inputs.sequences, strict=True):
            part = pl.DataFrame(np.asarray(seq, dtype=np.float64), schema=columns, orient="row")
            parts.append(
                part.with_columns(
                    pl.lit(ep).alias("episode_id"),
                    pl.lit(ag).alias("agent_id"),
                    pl.int_range(pl.len(), dtype=pl.Int64).alias("step"),
                )
            )
        # frames shuffled across agents: the model must regroup and reorder them itself
        return pl.concat(parts).sample(fraction=1.0, shuffle=True, seed=3)
    matrix = {"lr": inputs.features}.get(name)
    if matrix is None:
        matrix = inputs.get(name)
    return pl.DataFrame(np.asarray(matrix), schema=columns, orient="row")


@pytest.mark.parametrize("name", TYPES)
def test_logged_model_loads_by_uri_and_equals_the_in_memory_model(
    logged: dict[str, Any], name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    import mlflow

    from stylepredict.models.bundle import load_scoring_model
    from stylepredict.tracking import download_model

    uri = logged["models"][name]
    monkeypatch.setenv("MLFLOW_TRACKING_URI", logged["uri"])
    mlflow.set_tracking_uri(logged["uri"])
    info = mlflow.models.get_model_info(uri)
    spec = json.loads((Path(logged["bundles"][name]) / "scoring.json").read_text())
    assert spec["engine"]["window"] == ENGINE.window
    ref = _reference_inputs(logged["tracks"])
    inputs = ref["inputs"]
    memory = _in_memory(name, inputs, logged["labels"])
    frame = _pyfunc_frame(name, inputs, spec["columns"])
    got = mlflow.pyfunc.load_model(uri).predict(frame.to_pandas())
    # the signature names exactly what predict reads and returns
    assert list(got.columns) == info.signature.outputs.input_names()
    want_in = (["episode_id", "agent_id", "step"] if name == "rnn" else []) + spec["columns"]
    assert info.signature.inputs.input_names() == want_in
    assert info.saved_input_example_info is not None
    X = inputs.sequences if name == "rnn" else _pyfunc_frame(name, inputs, spec["columns"])
    proba = memory.predict_proba(X if name == "rnn" else X.to_numpy())
    p_ref = proba[:, list(memory.classes_).index("aggressive")]
    if name == "rnn":  # one row per agent, keyed
        keys = inputs.keys.with_columns(pl.Series("p_ref", p_ref))
        both = keys.join(pl.from_pandas(got), on=["episode_id", "agent_id"], how="inner")
        assert both.height == keys.height
        np.testing.assert_allclose(both["p_aggressive"], both["p_ref"], rtol=0, atol=1e-6)
    else:
        np.testing.assert_allclose(got["p_aggressive"].to_numpy(), p_ref, rtol=0, atol=1e-12)
    # the scoring bundle fetched by the same URI gives the same probabilities
    bundle = load_scoring_model(download_model(uri))
    assert bundle.input == {"lr": "features", "rnn": "sequences"}.get(name, name)
    np.testing.assert_allclose(
        bundle.predict_proba(X if name == "rnn" else X.to_numpy()), proba, rtol=0, atol=1e-6
    )


def test_weights_are_not_pickles(logged: dict[str, Any]) -> None:
    """torch: a state_dict read with weights_only; scikit-learn: skops under the allow-list."""
    from stylepredict.safeload import audit_skops, audit_torch_weights

    for name, folder in logged["bundles"].items():
        files = {p.name for p in Path(folder).iterdir()}
        assert not any(f.endswith((".pkl", ".pickle", ".joblib")) for f in files), files
        if name == "rnn":
            audit_torch_weights(Path(folder) / "weights.pt")
        else:
            audit_skops(Path(folder) / "model.skops")


def test_rnn_champion_scores_a_new_log_like_the_in_memory_model(
    logged: dict[str, Any], tmp_path: Path
) -> None:
    """``score`` with the registered rnn recomputes each agent's sequence from the tracks."""
    from stylepredict.models import load_model

    assert logged["champion"]["model"] == "rnn"  # cheung and dane score higher: baselines
    tracks, _ = example_traffic(2, 10)
    path = write_tracks(tracks, tmp_path / "new.parquet")
    out = tmp_path / "scores.parquet"
    proc = subprocess.run(
        [CLI, "score", str(path), "-o", str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env={**os.environ, "MLFLOW_TRACKING_URI": logged["uri"]},
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout)["model_name"] == "rnn"
    scores = pl.read_parquet(out)
    model = load_model(logged["bundles"]["rnn"])
    keys, seqs = agent_sequences(tracks, ENGINE)
    p = model.predict_proba(seqs)[:, list(model.classes_).index("aggressive")]
    ref = keys.with_columns(pl.Series("p_ref", p))
    both = ref.join(scores, on=["episode_id", "agent_id"], how="inner")
    assert both.height == scores.height == keys.height
    np.testing.assert_allclose(both["p_aggressive"], both["p_ref"], rtol=0, atol=1e-6)


def test_cheung_model_scores_from_the_tracks(logged: dict[str, Any], tmp_path: Path) -> None:
    from stylepredict.models import load_model
    from stylepredict.models.bundle import load_scoring_model
    from stylepredict.models.cheung import trajectory_features
    from stylepredict.pipeline.score import score_inputs

    tracks, _ = example_traffic(1, 20)
    path = write_tracks(tracks, tmp_path / "t.parquet")
    bundle = load_scoring_model(logged["bundles"]["cheung"])
    got = score_inputs([path], bundle)
    traj = trajectory_features(tracks)
    model = load_model(logged["bundles"]["cheung"])
    p = model.predict_proba(traj.select(bundle.columns).to_numpy())
    ref = traj.select("episode_id", "agent_id").with_columns(
        pl.Series("p_ref", p[:, list(model.classes_).index("aggressive")])
    )
    both = ref.join(got, on=["episode_id", "agent_id"], how="inner")
    assert both.height == got.height == traj.height
    np.testing.assert_allclose(both["p_aggressive"], both["p_ref"], rtol=0, atol=1e-12)
    assert "duration_s" not in bundle.columns  # observation length: never a classifier input


def test_dane_cannot_score_new_traffic_one_line(logged: dict[str, Any], tmp_path: Path) -> None:
    tracks, _ = example_traffic(1, 30)
    path = write_tracks(tracks, tmp_path / "t.parquet")
    argv = [CLI, "score", str(path), "-o", str(tmp_path / "s.parquet")]
    proc = subprocess.run(
        [*argv, "--model", logged["models"]["dane"]],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env={**os.environ, "MLFLOW_TRACKING_URI": logged["uri"]},
        check=False,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "transductive" in lines[0] and "dane" in lines[0], lines
    assert not (tmp_path / "s.parquet").exists()


@pytest.mark.parametrize("name", ["rnn", "cheung"])
def test_annotate_with_an_rnn_or_cheung_model(
    logged: dict[str, Any], tmp_path: Path, name: str
) -> None:
    """``annotate --model`` recomputes the sequences / trajectory features from the log."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from stylepredict.ingest import ingest_file
    from stylepredict.models import load_model
    from stylepredict.models.cheung import trajectory_features
    from stylepredict.report.annotate import annotate_log
    from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

    episode = simulate_episode(ScenarioConfig(vehicles=6, lanes=2, duration=8.0), 4)
    log = episode.write(tmp_path)["mcap"]
    result = annotate_log(log, tmp_path / "out.mcap", model=logged["bundles"][name])
    assert result.predictor == f"model:{name}"
    tracks = ingest_file(log).tracks
    model = load_model(logged["bundles"][name])
    if name == "rnn":
        keys, X = agent_sequences(tracks, ENGINE)
    else:
        traj = trajectory_features(tracks)
        keys = traj.select("episode_id", "agent_id")
        spec = json.loads((Path(logged["bundles"][name]) / "scoring.json").read_text())
        X = traj.select(spec["columns"]).to_numpy()
    p = model.predict_proba(X)[:, list(model.classes_).index("aggressive")]
    expected = dict(zip(keys["agent_id"].cast(pl.String), p, strict=True))
    seen = set()
    with open(tmp_path / "out.mcap", "rb") as fh:
        reader = make_reader(fh, validate_crcs=True, decoder_factories=[DecoderFactory()])
        for _, _, _, decoded in reader.iter_decoded_messages(topics=["/stylepredict/behavior"]):
            for agent in decoded.agents:
                assert agent.p_aggressive == pytest.approx(expected[agent.id], abs=1e-6)
                seen.add(agent.id)
    assert seen == set(expected)


@pytest.mark.parametrize("name", ["rnn", "cheung"])
def test_nightly_score_step_serves_rnn_and_cheung(
    logged: dict[str, Any], tmp_path: Path, name: str
) -> None:
    """The nightly step reads the polynomials / tracks the features step left beside them and
    scores as ``score`` does (itself checked against the in-memory model above)."""
    from stylepredict.models.bundle import load_scoring_model
    from stylepredict.pipeline.nightly import score_step
    from stylepredict.pipeline.score import score_inputs
    from stylepredict.pipeline.steps import features_step

    tracks, _ = example_traffic(1, 5)  # an episode the models have not seen
    path = write_tracks(tracks, tmp_path / "ep5.parquet")
    feats = features_step(path, tmp_path / "data", ENGINE)
    done = score_step(
        feats["features"], logged["bundles"][name], tmp_path / "data", feats["tracks"]
    )
    got = pl.read_parquet(done["scores"])
    want = score_inputs([path], load_scoring_model(logged["bundles"][name]))
    both = want.join(got, on=["episode_id", "agent_id"], how="inner", suffix="_nightly")
    assert both.height == want.height == got.height > 0
    np.testing.assert_allclose(both["p_aggressive_nightly"], both["p_aggressive"], atol=1e-12)


def test_logging_a_model_emits_no_warning(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, recwarn: pytest.WarningsRecorder
) -> None:
    """MLflow's "Add type hints to the `predict` method" UserWarning (raised under its own
    ``simplefilter("once")``, so a caller's filter cannot hide it) is not raised: ``predict``
    carries hints MLflow accepts; the logged signature is still the explicit one."""
    import warnings

    import mlflow

    from stylepredict import tracking
    from stylepredict.models import make_model
    from stylepredict.models.bundle import save_scoring_model

    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    rng = np.random.default_rng(0)
    columns = ["closeness_mean", "degree_mean"]
    X = rng.normal(size=(40, 2))
    y = np.where(X[:, 0] > 0, "aggressive", "conservative")
    model = make_model("lr", random_state=0).fit(X, y)
    bundle = save_scoring_model(model, tmp_path / "lr", "lr", columns, ENGINE)
    example = pl.DataFrame(X, schema=columns, orient="row")
    warnings.simplefilter("always")
    with tracking.start_run("test-models", "no warnings") as run:
        assert run is not None
        uri = tracking.log_behavior_model(run, bundle, example)
    hints = [w for w in recwarn.list if "type hint" in str(w.message).lower()]
    assert hints == [], [str(w.message) for w in hints]
    # what a user sees: every warning but the deprecations Python hides by default
    shown = [w for w in recwarn.list if not issubclass(w.category, DeprecationWarning)]
    assert shown == [], [f"{w.filename}: {w.message}" for w in shown]
    signature = mlflow.models.get_model_info(uri).signature
    assert signature is not None
    assert [c.name for c in signature.inputs.inputs] == columns
