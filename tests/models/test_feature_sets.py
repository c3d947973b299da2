"""Feature sets (paper / events / paper+events): the event columns against a hand count, the
comparison's event rows, and scoring that recomputes a model's own feature set."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stylepredict.detection import DEFAULT_DETECTOR, EVENT_STYLES, detect, empty_events
from stylepredict.engine.features import EngineParams, compute_features
from stylepredict.errors import ConfigError
from stylepredict.examples import example_episode
from stylepredict.models.feature_sets import (
    EVENT_FEATURE_KINDS,
    event_model_columns,
    event_table,
    feature_matrix,
    model_table,
)
from stylepredict.models.inputs import build_inputs

ENGINE = EngineParams(window=11)  # not the default window: scoring must follow the model


@pytest.fixture(scope="module")
def traffic() -> tuple[pl.DataFrame, pl.DataFrame, pl.DataFrame, pl.DataFrame]:
    """Four example episodes (one aggressive weaver each), their features and events."""
    tracks, labels = [], []
    for k in range(4):
        t, lab = example_episode(
            duration_s=20.0,
            vehicles_per_lane=3,
            aggressive_speed=30.0 + 2 * k,
            seed=k,
            episode_id=f"ep{k}",
        )
        tracks.append(t)
        labels.append(lab)
    all_tracks = pl.concat(tracks)
    return (
        all_tracks,
        pl.concat(labels),
        compute_features(all_tracks, ENGINE),
        detect(all_tracks),
    )


def _hand_events() -> tuple[pl.DataFrame, pl.DataFrame]:
    """Two agents observed 0–29.9 s and 0–59.9 s at 10 Hz; three events by hand."""
    rows = []
    for agent, n in (("a", 300), ("b", 600)):
        for f in range(n):
            rows.append({"episode_id": "e", "agent_id": agent, "frame": f, "t": f / 10.0})
    tracks = pl.DataFrame(rows)
    ev = empty_events().vstack(
        pl.DataFrame(
            {
                "episode_id": ["e", "e", "e"],
                "agent_id": ["a", "a", "b"],
                "style": ["lane_change", "lane_change", "overtaking"],
                "t": [5.0, 12.0, 40.0],
                "t_start": [4.0, 11.0, 39.0],
                "t_end": [6.0, 13.0, 41.0],
                "score": [2.0, 4.0, 7.0],
                "direction": ["left", "right", "left"],
                "detector": ["kinematic"] * 3,
                "other_agent_id": [None, None, "a"],
            },
            schema=empty_events().schema,
        )
    )
    return tracks, ev


def test_event_columns_are_rates_and_intensities_by_hand() -> None:
    tracks, ev = _hand_events()
    keys = pl.DataFrame({"episode_id": ["e", "e"], "agent_id": ["b", "a"]})
    got = event_table(keys, tracks, ev)
    assert got["agent_id"].to_list() == ["b", "a"]  # in the order of the keys
    assert got.columns[2:] == event_model_columns()
    assert not [c for c in got.columns if c.endswith("_count") or c == "observed_s"]
    a = got.filter(pl.col("agent_id") == "a").row(0, named=True)
    b = got.filter(pl.col("agent_id") == "b").row(0, named=True)
    # observed time = last t − first t + one frame: 30 s for a, 60 s for b
    assert a["event_lane_change_per_min"] == pytest.approx(2 / 0.5)
    assert a["event_lane_change_score_mean"] == pytest.approx(3.0)
    assert a["event_lane_change_score_max"] == pytest.approx(4.0)
    assert a["event_overtaking_per_min"] == 0.0
    assert b["event_overtaking_per_min"] == pytest.approx(1 / 1.0)
    assert b["event_overtaking_score_max"] == pytest.approx(7.0)
    assert b["event_lane_change_per_min"] == 0.0
    assert len(EVENT_FEATURE_KINDS) * len(EVENT_STYLES) == len(event_model_columns())


def test_feature_sets_hold_their_columns(traffic: tuple) -> None:
    tracks, _, feats, events = traffic
    paper, paper_cols, _ = feature_matrix(feats, "paper")
    ev, ev_cols, _ = feature_matrix(feats, "events", tracks, events)
    both, both_cols, _ = feature_matrix(feats, "paper+events", tracks, events)
    assert ev_cols == event_model_columns()
    assert both_cols == paper_cols + ev_cols
    assert "n_frames" not in paper_cols and "duration_s" not in paper_cols
    np.testing.assert_array_equal(both, np.hstack([paper, ev]))
    # the events are detected on the tracks when not given: the same matrix
    np.testing.assert_array_equal(feature_matrix(feats, "events", tracks)[0], ev)
    # an agent's lane-change rate: its lane-change events per minute of its own track
    table, _ = model_table(feats, "events", tracks, events)
    agent = table.filter((pl.col("episode_id") == "ep1") & (pl.col("agent_id") == "aggressive"))
    n = events.filter(
        (pl.col("episode_id") == "ep1")
        & (pl.col("agent_id") == "aggressive")
        & (pl.col("style") == "lane_change")
    ).height
    t = tracks.filter((pl.col("episode_id") == "ep1") & (pl.col("agent_id") == "aggressive"))["t"]
    minutes = (t.max() - t.min() + 0.1) / 60.0
    assert n > 0
    assert agent["event_lane_change_per_min"][0] == pytest.approx(n / minutes)
    inputs = build_inputs(feats, tracks=tracks, feature_set="paper+events", events=events)
    np.testing.assert_array_equal(inputs.features, both)
    np.testing.assert_array_equal(inputs.get("events"), ev)
    np.testing.assert_array_equal(inputs.get("centrality_kinematics")[:, : paper.shape[1]], paper)
    with pytest.raises(ConfigError, match="unknown feature set"):
        feature_matrix(feats, "everything")
    with pytest.raises(ConfigError, match="needs the tracks"):
        build_inputs(feats, feature_set="events")


def test_event_rows_by_the_same_protocol(traffic: tuple) -> None:
    """The event rows get an interval, a p-value and the paired comparison; with the events
    feature set, the lr row *is* the events row (same input, estimator and seed)."""
    from stylepredict.models.evaluation import compare_models

    tracks, labels, feats, events = traffic
    kw = {
        "tracks": tracks,
        "events": events,
        "models": ["lr"],
        "n_splits": 2,
        "tune": False,
        "permutation_rounds": 20,
        "n_bootstrap": 50,
    }
    paper = compare_models(feats, labels, **kw)
    rows = {r["model"]: r for r in paper.table.iter_rows(named=True)}
    for name in ("lr_events", "lr_paper_events"):
        assert rows[name]["ci_low"] is not None and rows[name]["p_value"] is not None
        assert rows[name]["baseline"] is not None
    assert rows["lr"]["label"] == "StylePredict (centrality) + LR"
    assert rows["lr_events"]["label"] == "detected events (LR)"
    ev = compare_models(feats, labels, feature_set="events", **kw)
    ev_rows = {r["model"]: r for r in ev.table.iter_rows(named=True)}
    assert "lr_events" not in ev_rows and "lr_paper_events" in ev_rows
    assert ev_rows["lr"]["label"] == "StylePredict (events) + LR"
    np.testing.assert_array_equal(ev.predictions["lr"], paper.predictions["lr_events"])
    assert ev_rows["lr"]["weighted_accuracy"] == rows["lr_events"]["weighted_accuracy"]
    assert ev.protocol["feature_set"] == "events"
    assert ev.protocol["feature_columns"] == event_model_columns()


@pytest.mark.parametrize("feature_set", ["events", "paper+events"])
def test_score_recomputes_the_models_feature_set(
    traffic: tuple, tmp_path: Path, feature_set: str
) -> None:
    """``score`` with the saved model equals ``predict_proba`` of the model on the same
    features built independently (``build_inputs``)."""
    from stylepredict.models.bundle import load_scoring_model
    from stylepredict.pipeline import fit_final_models
    from stylepredict.pipeline.score import score_inputs
    from stylepredict.tracks import write_tracks

    tracks, labels, feats, events = traffic
    folders = fit_final_models(
        feats,
        labels,
        tmp_path / "models",
        ENGINE,
        names=("lr",),
        feature_set=feature_set,
        tracks=tracks,
        events=events,
    )
    spec = json.loads((Path(folders["lr"]) / "scoring.json").read_text())
    assert spec["feature_set"] == feature_set and spec["detector"] == DEFAULT_DETECTOR
    model = load_scoring_model(folders["lr"])
    new, _ = example_episode(duration_s=20.0, vehicles_per_lane=3, seed=9, episode_id="new")
    path = write_tracks(new, tmp_path / "new.parquet")
    got = score_inputs([path], model)
    inputs = build_inputs(compute_features(new, ENGINE), tracks=new, feature_set=feature_set)
    assert inputs.feature_names == model.columns
    want = model.predict_proba(inputs.features)[:, model.classes.index("aggressive")]
    order = inputs.keys["agent_id"].to_list()
    got = got.sort(pl.col("agent_id").replace_strict({a: i for i, a in enumerate(order)}))
    np.testing.assert_allclose(got["p_aggressive"].to_numpy(), want)


def test_scores_list_each_agents_events(traffic: tuple) -> None:
    """The event columns of the scores against the events table, counted by hand."""
    from stylepredict.models import make_model
    from stylepredict.models.bundle import ScoringModel
    from stylepredict.pipeline.score import SCORE_COLUMNS, score_features

    tracks, labels, feats, events = traffic
    X, cols, _ = feature_matrix(feats, "paper")
    y = feats.select("episode_id", "agent_id").join(
        labels, on=["episode_id", "agent_id"], how="left", maintain_order="left"
    )["behavior"]
    est = make_model("lr").fit(X, y.to_numpy().astype(str))
    model = ScoringModel(est, "lr", cols, ENGINE)
    scores = score_features(feats, model, "x", tracks=tracks, events=events)
    assert scores.columns == list(SCORE_COLUMNS)
    for row in scores.iter_rows(named=True):
        mine = [
            e
            for e in events.iter_rows(named=True)
            if e["episode_id"] == row["episode_id"] and e["agent_id"] == row["agent_id"]
        ]
        for style in EVENT_STYLES:
            assert row[f"n_{style}"] == sum(e["style"] == style for e in mine)
        assert [e["t"] for e in row["events"]] == sorted(e["t"] for e in mine)
        assert row["event_detector"] == DEFAULT_DETECTOR
    assert scores["n_lane_change"].sum() > 0
    # on the input's clock: each episode's origin added to its events' times, and only there
    first = scores["episode_id"][0]
    shifted = score_features(
        feats, model, "x", tracks=tracks, events=events, origins={first: 350.0}
    )
    for a, b in zip(scores.iter_rows(named=True), shifted.iter_rows(named=True), strict=True):
        offset = 350.0 if a["episode_id"] == first else 0.0
        for ea, eb in zip(a["events"], b["events"], strict=True):
            for c in ("t", "t_start", "t_end"):
                assert eb[c] == pytest.approx(ea[c] + offset)
        assert (a["behavior"], a["p_aggressive"]) == (b["behavior"], b["p_aggressive"])
    no_tracks = score_features(feats, model, "x")
    assert no_tracks["n_lane_change"].null_count() == no_tracks.height
    events_model = ScoringModel(est, "lr", cols, ENGINE, feature_set="events")
    with pytest.raises(ConfigError, match="need the tracks"):
        score_features(feats, events_model, "x")


def test_evaluate_feature_set_option(
    traffic: tuple, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from stylepredict.cli import main

    tracks, labels, _, _ = traffic
    tracks.write_parquet(tmp_path / "tracks.parquet")
    labels.write_csv(tmp_path / "labels.csv")
    base = [
        "evaluate",
        "--tracks", str(tmp_path / "tracks.parquet"),
        "--labels", str(tmp_path / "labels.csv"),
        "--models", "lr", "--permutations", "0", "--no-tune", "--folds", "2",
        "--bootstrap", "0", "--no-mlflow",
    ]  # fmt: skip
    out = tmp_path / "out.json"
    assert main([*base, "--feature-set", "paper+events", "--json", str(out)]) == 0
    payload = json.loads(out.read_text())
    assert payload["protocol"]["feature_set"] == "paper+events"
    names = [m["model"] for m in payload["models"]]
    assert "lr_events" in names and "lr_paper_events" not in names
    capsys.readouterr()
    assert main([*base, "--feature-set", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown feature set 'nope'" in err[0], err


def test_annotate_with_an_events_model_predicts_as_score_does(
    traffic: tuple, tmp_path: Path
) -> None:
    """``annotate --model`` with a model of the events set: the BehaviorArray's p_aggressive of
    each agent equals ``score`` on the same log."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from stylepredict.models.bundle import load_scoring_model
    from stylepredict.pipeline import fit_final_models
    from stylepredict.pipeline.score import score_inputs
    from stylepredict.report.annotate import BEHAVIOR_TOPIC, annotate_log
    from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

    tracks, labels, feats, events = traffic
    folders = fit_final_models(
        feats, labels, tmp_path / "models", ENGINE, names=("lr",), feature_set="events",
        tracks=tracks, events=events,
    )  # fmt: skip
    log = simulate_episode(ScenarioConfig(vehicles=6, lanes=3, duration=8.0), 5).write(tmp_path)
    out = tmp_path / "annotated.mcap"
    annotate_log(log["mcap"], out, model=folders["lr"])
    scores = score_inputs([log["mcap"]], load_scoring_model(folders["lr"]))
    want = dict(zip(scores["agent_id"], scores["p_aggressive"], strict=True))
    seen: dict[str, float] = {}
    with open(out, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, _, _, decoded in reader.iter_decoded_messages(topics=[BEHAVIOR_TOPIC]):
            for agent in decoded.agents:
                seen[agent.id] = agent.p_aggressive
    assert set(seen) == set(want)
    for agent, p in seen.items():
        assert p == pytest.approx(want[agent])
