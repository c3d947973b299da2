"""Seeded noise injection (SPEC §6)."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
from polars.testing import assert_frame_equal, assert_frame_not_equal, assert_series_equal

from stylepredict.engine.noise import add_centrality_noise, add_position_noise
from stylepredict.errors import ConfigError

N = 200_000


def _cent() -> pl.DataFrame:
    rng = np.random.default_rng(11)
    return pl.DataFrame(
        {"closeness": rng.uniform(0, 0.1, N), "degree": rng.integers(0, 9, N).astype(np.int32)}
    )


@pytest.mark.parametrize("eps", [1e-4, 1e-2, 1e-1])
def test_centrality_noise_is_seeded_zero_mean_with_the_right_scale(eps: float) -> None:
    cent = _cent()
    a = add_centrality_noise(cent, eps, seed=5)
    b = add_centrality_noise(cent, eps, seed=5)
    c = add_centrality_noise(cent, eps, seed=6)
    assert_frame_equal(a, b)
    assert_frame_not_equal(a, c)
    for col in ("closeness", "degree"):
        diff = a[col].to_numpy() - cent[col].cast(pl.Float64).to_numpy()
        assert abs(diff.mean()) < 5 * eps / np.sqrt(N)
        assert diff.std() == pytest.approx(eps, rel=0.01)
    # the two columns get independent draws
    d_c = a["closeness"].to_numpy() - cent["closeness"].to_numpy()
    d_d = a["degree"].to_numpy() - cent["degree"].to_numpy()
    assert abs(np.corrcoef(d_c, d_d)[0, 1]) < 0.02


def test_position_noise_is_seeded_zero_mean_with_the_right_scale() -> None:
    tracks = pl.DataFrame({"x": np.zeros(N), "y": np.full(N, 3.0), "vx": np.ones(N)})
    a = add_position_noise(tracks, 0.5, seed=1)
    assert_frame_equal(a, add_position_noise(tracks, 0.5, seed=1))
    assert_frame_not_equal(a, add_position_noise(tracks, 0.5, seed=2))
    for col, base in (("x", 0.0), ("y", 3.0)):
        d = a[col].to_numpy() - base
        assert abs(d.mean()) < 5 * 0.5 / np.sqrt(N)
        assert d.std() == pytest.approx(0.5, rel=0.01)
    assert_series_equal(a["vx"], tracks["vx"])  # given velocities untouched


def test_zero_noise_is_identity_and_bad_scales_raise() -> None:
    cent = _cent()
    assert_frame_equal(add_centrality_noise(cent, 0.0), cent)
    for bad in (-1e-3, float("nan"), float("inf")):
        with pytest.raises(ConfigError):
            add_centrality_noise(cent, bad)
        with pytest.raises(ConfigError):
            add_position_noise(pl.DataFrame({"x": [0.0], "y": [0.0]}), bad)


def _tracks_at(times: np.ndarray, n_tracks: int) -> pl.DataFrame:
    """``n_tracks`` tracks of one episode, each sampled at ``times``, at rest at the origin."""
    k = len(times)
    return pl.DataFrame(
        {
            "episode_id": ["e"] * (k * n_tracks),
            "agent_id": np.repeat([f"a{i}" for i in range(n_tracks)], k),
            "t": np.tile(times, n_tracks),
            "x": np.zeros(k * n_tracks),
            "y": np.zeros(k * n_tracks),
        }
    )


@pytest.mark.parametrize("tau", [0.5, 2.0])
def test_correlated_position_noise_has_sigma_and_an_exponential_autocorrelation(
    tau: float,
) -> None:
    # irregular steps (0.1, 0.5, 2 s): the lag-Δ correlation must be exp(−Δ / τ), whatever Δ
    times = np.array([0.0, 0.1, 0.6, 2.6])
    tracks = _tracks_at(times, 20_000)
    a = add_position_noise(tracks, 0.3, seed=3, correlation_s=tau)
    for col in ("x", "y"):
        e = a[col].to_numpy().reshape(-1, len(times))
        assert e.std(axis=0) == pytest.approx(np.full(len(times), 0.3), rel=0.03)
        for i, j in ((0, 1), (1, 2), (2, 3), (0, 2)):
            expected = np.exp(-(times[j] - times[i]) / tau)
            assert np.corrcoef(e[:, i], e[:, j])[0, 1] == pytest.approx(expected, abs=0.02)
        # each track its own process: the last row of one track says nothing of the next's first
        assert abs(np.corrcoef(e[:-1, -1], e[1:, 0])[0, 1]) < 0.03
    ex = a["x"].to_numpy().reshape(-1, len(times))
    ey = a["y"].to_numpy().reshape(-1, len(times))
    assert abs(np.corrcoef(ex[:, 1], ey[:, 1])[0, 1]) < 0.03  # x and y independent


def test_correlated_noise_follows_time_not_row_order_at_a_regular_step() -> None:
    times = np.arange(50) * 0.1
    tracks = _tracks_at(times, 2_000)
    a = add_position_noise(tracks, 0.5, seed=4, correlation_s=1.0)
    e = a["x"].to_numpy().reshape(-1, len(times))
    # a regular 0.1 s step: lag-k correlation exp(−0.1 k / τ) (the filter path)
    for lag in (1, 5, 20):
        r = np.corrcoef(e[:, 10], e[:, 10 + lag])[0, 1]
        assert r == pytest.approx(np.exp(-0.1 * lag), abs=0.03)
    # the rows shuffled: each row keeps its place, and time order (not row order) is correlated
    perm = np.random.default_rng(0).permutation(tracks.height)
    b = add_position_noise(tracks[perm], 0.5, seed=4, correlation_s=1.0)
    back = b.with_columns(pl.Series("_i", perm)).sort("_i")["x"].to_numpy()
    back = back.reshape(-1, len(times))
    assert np.corrcoef(back[:, 10], back[:, 11])[0, 1] == pytest.approx(np.exp(-0.1), abs=0.03)
    assert_frame_equal(add_position_noise(tracks, 0.5, seed=4, correlation_s=1.0), a)  # seeded
    with pytest.raises(ConfigError):
        add_position_noise(tracks, 0.5, correlation_s=-1.0)
    assert_frame_equal(add_position_noise(tracks, 0.0, correlation_s=1.0), tracks)


def test_correlated_noise_refuses_rows_without_a_time_or_a_track() -> None:
    tracks = _tracks_at(np.arange(5) * 0.1, 2)
    for bad in (
        tracks.with_columns(
            pl.when(pl.int_range(pl.len()) == 2).then(None).otherwise(pl.col("t")).alias("t")
        ),
        tracks.with_columns(
            pl.when(pl.int_range(pl.len()) == 2)
            .then(float("nan"))
            .otherwise(pl.col("t"))
            .alias("t")
        ),
        tracks.with_columns(
            pl.when(pl.int_range(pl.len()) == 7)
            .then(None)
            .otherwise(pl.col("agent_id"))
            .alias("agent_id")
        ),
        tracks.drop("t"),
    ):
        with pytest.raises(ConfigError, match="correlated position noise needs"):
            add_position_noise(bad, 0.3, correlation_s=1.0)
    add_position_noise(tracks.drop("t"), 0.3)  # white noise needs no time
