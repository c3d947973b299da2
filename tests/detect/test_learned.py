"""The learned lane-change detector: its forward pass, its weights file, hand-built scenes."""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest
from sklearn.neural_network import MLPClassifier

from detect.scenes import LANE, lane_change_scene, scene
from stylepredict.detection import detect
from stylepredict.detection.learned import FEATURE_NAMES, LearnedModel, load_model
from stylepredict.errors import ConfigError

WIDTH = len(FEATURE_NAMES)


def _lane_changes(events: pl.DataFrame) -> pl.DataFrame:
    return events.filter(pl.col("style") == "lane_change")


@functools.cache
def _fitted() -> tuple[MLPClassifier, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    x = rng.normal(size=(300, WIDTH))
    y = (x[:, 0] + 0.5 * x[:, 3] > 0).astype(int)
    mean, scale = x.mean(axis=0), x.std(axis=0)
    clf = MLPClassifier(hidden_layer_sizes=(6, 4), max_iter=2000, random_state=0)
    clf.fit((x - mean) / scale, y)
    return clf, x, mean, scale


def test_forward_pass_matches_scikit_learn() -> None:
    clf, x, mean, scale = _fitted()
    model = LearnedModel(mean, scale, tuple(clf.coefs_), tuple(clf.intercepts_))
    expected = clf.predict_proba((x - mean) / scale)[:, 1]
    assert np.allclose(model.predict(x), expected, atol=1e-10)


def test_weights_round_trip_through_json(tmp_path: Path) -> None:
    clf, x, mean, scale = _fitted()
    model = LearnedModel(mean, scale, tuple(clf.coefs_), tuple(clf.intercepts_), threshold=0.4)
    path = tmp_path / "m.json"
    path.write_text(json.dumps(model.to_json()))
    back = load_model(path)
    assert back.threshold == 0.4
    assert np.allclose(back.predict(x), model.predict(x))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.update(features=["x"] * WIDTH), "features"),
        (lambda d: d.update(mean=[0.0] * (WIDTH - 1)), "shapes"),
        (lambda d: d["weights"].pop(), "shapes"),
        (lambda d: d.update(threshold=1.5), "threshold"),
        (lambda d: d.pop("scale"), "not a learned-detector model"),
    ],
)
def test_bad_weights_file_is_refused(tmp_path: Path, edit: object, message: str) -> None:
    clf, _, mean, scale = _fitted()
    data: dict[str, Any] = LearnedModel(
        mean, scale, tuple(clf.coefs_), tuple(clf.intercepts_)
    ).to_json()
    edit(data)  # type: ignore[operator]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match=message):
        load_model(path)


def test_unreadable_weights_file_is_one_error(tmp_path: Path) -> None:
    path = tmp_path / "junk.json"
    path.write_text("{not json")
    with pytest.raises(ConfigError, match=r"junk\.json"):
        load_model(path)


def test_shipped_model_loads() -> None:
    model = load_model()
    assert 0 < model.threshold < 1
    assert "simulator" in model.trained_on


@pytest.mark.parametrize("angle_deg", [0.0, 90.0, 223.0])
def test_one_lane_change_near_the_crossing(angle_deg: float) -> None:
    tracks, t_cross = lane_change_scene(angle=math.radians(angle_deg), shift=(40.0, -900.0))
    lc = _lane_changes(detect(tracks, detector="learned"))
    assert lc.height == 1
    row = lc.row(0, named=True)
    assert (row["agent_id"], row["direction"], row["detector"]) == ("lc", "left", "learned")
    assert abs(row["t"] - t_cross) <= 0.3


def test_right_and_rotated_scenes_agree() -> None:
    tracks, t_cross = lane_change_scene(lateral=-LANE)
    base = _lane_changes(detect(tracks, detector="learned"))
    moved = _lane_changes(
        detect(lane_change_scene(lateral=-LANE, angle=2.0, shift=(7.0, 3.0))[0], detector="learned")
    )
    assert base["direction"].to_list() == ["right"]
    assert np.allclose(base["t"].to_numpy(), moved["t"].to_numpy(), atol=1e-6)
    assert abs(base["t"][0] - t_cross) <= 0.3


def test_lane_keepers_and_a_small_drift_give_nothing() -> None:
    drift, _ = lane_change_scene(lateral=0.5)
    assert _lane_changes(detect(drift, detector="learned")).height == 0
    keepers = {k: (s0, 15.0, d0, None) for k, s0, d0 in [("a", 0, 0), ("b", 20, 0), ("c", 5, LANE)]}
    assert _lane_changes(detect(scene(keepers), detector="learned")).height == 0


def test_cli_selects_the_learned_detector(tmp_path: Path) -> None:
    from stylepredict.cli import main

    tracks, t_cross = lane_change_scene()
    src = tmp_path / "tracks.parquet"
    tracks.write_parquet(src)
    out = tmp_path / "events.parquet"
    assert main(["detect", str(src), "-o", str(out), "--detector", "learned"]) == 0
    lc = _lane_changes(pl.read_parquet(out))
    assert lc["detector"].to_list() == ["learned"]
    assert abs(lc["t"][0] - t_cross) <= 0.3
