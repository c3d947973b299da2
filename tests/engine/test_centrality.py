"""Closeness against networkx and degree against the dense Eq. 1 reference (SPEC §2–§3)."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from polars.testing import assert_frame_equal

import stylepredict
from engine.reference import dense_eq1_degree, networkx_closeness
from engine.strategies import episodes, moving_scene
from stylepredict.engine.centrality import centrality
from stylepredict.errors import ConfigError

PROPERTY = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _keys(df: pl.DataFrame) -> list[tuple[str, int, str]]:
    return list(
        zip(
            df["episode_id"].to_list(), df["frame"].to_list(), df["agent_id"].to_list(), strict=True
        )
    )


@PROPERTY
@given(tracks=episodes(), radius=st.sampled_from([5.0, 12.5, 20.0, 35.0]))
def test_closeness_equals_networkx(tracks: pl.DataFrame, radius: float) -> None:
    out = centrality(tracks, radius=radius)
    assert out.height == tracks.height
    # one row per input row, in input order
    assert _keys(out) == _keys(tracks)
    ref = networkx_closeness(tracks, radius)
    got = out["closeness"].to_numpy()
    want = np.array([ref[k] for k in _keys(out)])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


@PROPERTY
@given(tracks=episodes(), radius=st.sampled_from([5.0, 12.5, 20.0, 35.0]))
def test_degree_equals_dense_eq1_reference(tracks: pl.DataFrame, radius: float) -> None:
    out = centrality(tracks, radius=radius)
    ref = dense_eq1_degree(tracks, radius)
    got = out["degree"].to_list()
    want = [ref[k] for k in _keys(out)]
    assert got == want


@PROPERTY
@given(tracks=episodes(velocities="null"))
def test_degree_never_decreases(tracks: pl.DataFrame) -> None:
    out = centrality(tracks, radius=20.0).sort("episode_id", "agent_id", "frame")
    steps = out.select(pl.col("degree").diff().over("episode_id", "agent_id")).to_series()
    assert (steps.drop_nulls() >= 0).all()
    # a degree counts distinct agents of the same episode: never more than the others present
    n_other = out.group_by("episode_id").agg(pl.col("agent_id").n_unique() - 1)
    limits = dict(n_other.iter_rows())
    assert all(d <= limits[e] for e, d in zip(out["episode_id"], out["degree"], strict=True))


def test_closeness_hand_computed_path() -> None:
    """Three agents on a line 10 m apart, r = 15 m: a path a - b - c, plus an isolated d."""
    tracks = moving_scene(
        {
            "a": (np.array([0.0]), np.array([0.0])),
            "b": (np.array([10.0]), np.array([0.0])),
            "c": (np.array([20.0]), np.array([0.0])),
            "d": (np.array([500.0]), np.array([0.0])),
        }
    )
    out = centrality(tracks, radius=15.0)
    got = dict(zip(out["agent_id"], out["closeness"], strict=True))
    # a: reaches 2 of the 3 others at total distance 10 + 20; WF scale 2/3
    assert got["a"] == pytest.approx((2 / 30) * (2 / 3), abs=1e-12)
    assert got["b"] == pytest.approx((2 / 20) * (2 / 3), abs=1e-12)
    assert got["c"] == pytest.approx(got["a"], abs=1e-12)
    assert got["d"] == 0.0


def test_degree_counts_only_new_slower_neighbours() -> None:
    """A fast car passes two slow ones: it gains one per car met; the slow ones gain nothing."""
    n = 60
    t = np.arange(n) / 10.0
    tracks = moving_scene(
        {
            "fast": (-60.0 + 30.0 * t, np.zeros(n)),
            "slow1": (10.0 * t, np.full(n, 3.5)),
            "slow2": (40.0 + 10.0 * t, np.full(n, 3.5)),
        }
    )
    out = centrality(tracks, radius=20.0).sort("agent_id", "frame")
    fast = out.filter(pl.col("agent_id") == "fast")["degree"].to_numpy()
    assert fast[0] == 0 and fast[-1] == 2
    assert np.all(np.diff(fast) >= 0)
    # slow1 and slow2 are 40 m apart and never meet; each only meets the faster car
    assert out.filter(pl.col("agent_id") != "fast")["degree"].max() == 0


def test_given_velocities_override_positions() -> None:
    """The input's vx, vy decide who is faster, not the positions."""
    tracks = moving_scene(
        {"a": (np.array([0.0, 1.0]), np.zeros(2)), "b": (np.array([5.0, 5.0]), np.zeros(2))}
    ).with_columns(
        pl.when(pl.col("agent_id") == "b").then(9.0).otherwise(0.0).alias("vx"),
        pl.lit(0.0).alias("vy"),
    )
    out = centrality(tracks, radius=20.0)
    deg = dict(zip(out["agent_id"], out["degree"], strict=True))
    assert deg == {"a": 0, "b": 1}


def test_package_root_api_and_bad_radius() -> None:
    tracks = moving_scene({"a": (np.zeros(3), np.zeros(3)), "b": (np.full(3, 5.0), np.zeros(3))})
    via_root = stylepredict.centrality(tracks, radius=20.0)
    assert via_root.columns == ["episode_id", "frame", "agent_id", "closeness", "degree"]
    assert_frame_equal(via_root, centrality(tracks, radius=20.0))
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="radius"):
            centrality(tracks, radius=bad)


def test_empty_table_gives_empty_result() -> None:
    tracks = moving_scene({"a": (np.zeros(1), np.zeros(1))}).clear()
    out = centrality(tracks, radius=20.0)
    assert out.height == 0
    assert out.columns == ["episode_id", "frame", "agent_id", "closeness", "degree"]


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tracks=episodes(max_agents=12, max_frames=30))
def test_threads_do_not_change_the_result(tracks: pl.DataFrame) -> None:
    import os

    from stylepredict.threads import THREADS_ENV

    before = os.environ.get(THREADS_ENV)
    try:
        os.environ[THREADS_ENV] = "1"
        one = centrality(tracks, radius=20.0)
        os.environ[THREADS_ENV] = "2"
        two = centrality(tracks, radius=20.0)
    finally:
        if before is None:
            os.environ.pop(THREADS_ENV, None)
        else:
            os.environ[THREADS_ENV] = before
    assert_frame_equal(one, two)


def test_bad_thread_setting_is_a_config_error(monkeypatch: pytest.MonkeyPatch) -> None:
    from stylepredict.threads import THREADS_ENV

    monkeypatch.setenv(THREADS_ENV, "many")
    tracks = moving_scene({"a": (np.zeros(2), np.zeros(2)), "b": (np.ones(2), np.zeros(2))})
    with pytest.raises(ConfigError, match=THREADS_ENV):
        centrality(tracks, radius=20.0)


def test_worker_threads_run_the_serial_kernels_and_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    """From the main thread the kernels may use every core; from worker threads (task runners)
    they run serially — concurrent calls give the main thread's result."""
    import threading

    import numba

    from stylepredict.threads import THREADS_ENV, kernel_threads

    monkeypatch.delenv(THREADS_ENV, raising=False)
    assert kernel_threads() == numba.config.NUMBA_NUM_THREADS
    rng = np.random.default_rng(3)
    tracks = moving_scene(
        {str(k): (rng.uniform(0, 60, 20), rng.uniform(0, 20, 20)) for k in range(15)}
    )
    reference = centrality(tracks, radius=20.0)
    seen: dict[int, tuple[int, pl.DataFrame]] = {}

    def work(k: int) -> None:
        seen[k] = (kernel_threads(), centrality(tracks, radius=20.0))

    workers = [threading.Thread(target=work, args=(k,)) for k in range(3)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert sorted(seen) == [0, 1, 2]
    for threads, out in seen.values():
        assert threads == 1
        assert_frame_equal(out, reference)
