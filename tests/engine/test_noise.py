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
