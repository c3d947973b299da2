"""Per-agent features and RNN sequences (SPEC §7)."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from polars.testing import assert_frame_equal, assert_frame_not_equal

import stylepredict
from engine.strategies import RATE_HZ, moving_scene
from stylepredict.engine.features import (
    SEQUENCE_COLUMNS,
    EngineParams,
    agent_sequences,
    compute_features,
    feature_columns,
    read_features_metadata,
    run_engine,
    write_features,
)
from stylepredict.errors import ConfigError


def scene(n: int = 80, episode: str = "s") -> pl.DataFrame:
    t = np.arange(n) / RATE_HZ
    agents = {f"c{k}": (15.0 * k + 20.0 * t, np.zeros(n)) for k in range(4)}
    agents["fast"] = (-30.0 + 28.0 * t, np.full(n, 3.5))
    agents["late"] = (10.0 + 20.0 * t[: n // 2], np.full(n // 2, 7.0))  # leaves half-way
    return moving_scene(agents, episode_id=episode)


@pytest.mark.parametrize("kinematic", [False, True])
def test_one_row_per_agent_with_the_feature_columns(kinematic: bool) -> None:
    tracks = pl.concat([scene(), scene(60, episode="t")])
    params = EngineParams(kinematic_features=kinematic)
    feats = compute_features(tracks, params)
    assert feats.columns == ["episode_id", "agent_id", *feature_columns(params)]
    keys = tracks.select("episode_id", "agent_id").unique()
    assert feats.height == keys.height
    assert feats.select("episode_id", "agent_id").unique().height == feats.height
    values = feats.select(feature_columns(params)).to_numpy()
    assert np.isfinite(values).all()
    n_frames = dict(
        tracks.group_by("episode_id", "agent_id")
        .len()
        .select(pl.concat_str("episode_id", "agent_id", separator="/"), "len")
        .iter_rows()
    )
    for ep, ag, nf in feats.select("episode_id", "agent_id", "n_frames").iter_rows():
        assert nf == n_frames[f"{ep}/{ag}"]
    # the fast car gains degree, the platoon does not
    by_agent = feats.filter(pl.col("episode_id") == "s")
    gain = dict(zip(by_agent["agent_id"], by_agent["degree_gain"], strict=True))
    assert gain["fast"] > 0 and gain["c1"] == 0


def test_package_root_features_is_compute_features() -> None:
    tracks = scene()
    assert_frame_equal(
        stylepredict.features(tracks, radius=15.0),
        compute_features(tracks, radius=15.0),
    )


def test_parameters_round_trip_through_the_parquet_footer(tmp_path: Path) -> None:
    params = EngineParams(radius=17.0, window=11, alpha="gcv", centrality_noise=1e-3, seed=4)
    result = run_engine(scene(), params)
    path = write_features(result, tmp_path / "f.parquet")
    meta = read_features_metadata(path)
    assert meta["params"] == json.loads(json.dumps(asdict(params)))
    assert EngineParams(**meta["params"]) == params
    assert meta["alpha"]["window"] == 11 and meta["alpha"]["rule"] == "gcv"
    assert meta["alpha"]["alpha"] == result.alpha.alpha
    assert_frame_equal(pl.read_parquet(path), result.features)


def test_agent_sequences_shapes() -> None:
    tracks = scene()
    keys, seqs = agent_sequences(tracks)
    feats = compute_features(tracks)
    assert_frame_equal(keys, feats.select("episode_id", "agent_id"))
    n_frames = dict(tracks.group_by("agent_id").len().iter_rows())
    assert len(seqs) == keys.height
    for (_, agent), seq in zip(keys.iter_rows(), seqs, strict=True):
        assert seq.shape == (n_frames[agent], len(SEQUENCE_COLUMNS))
        assert seq.dtype == np.float32
        assert np.isfinite(seq).all()
        assert seq[0, SEQUENCE_COLUMNS.index("degree_rel")] == 0.0


def test_noise_parameters_change_features_deterministically() -> None:
    tracks = scene()
    a = compute_features(tracks, centrality_noise=1e-2, seed=1)
    assert_frame_equal(a, compute_features(tracks, centrality_noise=1e-2, seed=1))
    assert_frame_not_equal(a, compute_features(tracks, centrality_noise=1e-2, seed=2))
    assert_frame_not_equal(a, compute_features(tracks))


def test_bad_alpha_rule_raises() -> None:
    with pytest.raises(ConfigError):
        compute_features(scene(), alpha="sometimes")
