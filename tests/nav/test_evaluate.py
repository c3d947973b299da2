"""Evaluation metrics against scripted episodes, traffic settings, Table V layout, CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from polars.testing import assert_frame_equal

from stylepredict.cli import main
from stylepredict.nav.env import EnvSettings, make_env
from stylepredict.nav.errors import NavConfigError
from stylepredict.nav.evaluate import (
    PAPER_TABLE_V,
    EvaluationResult,
    evaluate_policy,
    format_table_v,
    run_episode,
    table_v,
)

LANE_LEFT, IDLE, LANE_RIGHT = 0, 1, 2


def test_scripted_lane_changes_are_counted() -> None:
    # one other vehicle: an empty road, no crash; the ego goes to lane 0, then to lane 3
    env = make_env(EnvSettings(traffic="default", vehicles=1, simulation_frequency=5, duration=14))
    env.reset(seed=11)
    start_lane = int(env.unwrapped.vehicle.lane_index[2])
    script = [LANE_LEFT] * 4 + [LANE_RIGHT] * 5 + [IDLE] * 5
    actions = iter(script)
    steps, _, avg_speed, changes, crashed, distance = run_episode(env, lambda _o: next(actions), 11)
    assert not crashed
    assert steps == len(script)
    assert changes == start_lane + 3  # start → 0 is start_lane changes, 0 → 3 is three more
    # distance is the integral of speed: between min and max speed times duration
    assert 14 * 19.0 < distance < 14 * 31.0
    assert 19.0 < avg_speed < 31.0


def test_idle_ego_keeps_its_lane() -> None:
    env = make_env(EnvSettings(traffic="default", vehicles=1, simulation_frequency=5, duration=6))
    _, _, speed, changes, crashed, distance = run_episode(env, lambda _o: IDLE, 5)
    assert changes == 0 and not crashed
    assert speed == pytest.approx(25.0, abs=0.5)  # MDPVehicle starts at and holds 25 m/s
    assert distance == pytest.approx(6 * 25.0, rel=0.02)


def test_traffic_settings_build_the_right_drivers() -> None:
    from highway_env.vehicle.behavior import IDMVehicle

    from stylepredict.sim.drivers import AggressiveDriver, ConservativeDriver

    def others(traffic: str) -> list:
        env = make_env(EnvSettings(traffic=traffic, vehicles=20, simulation_frequency=5), seed=2)
        ego = env.unwrapped.vehicle
        return [v for v in env.unwrapped.road.vehicles if v is not ego], env

    default, _ = others("default")
    assert {type(v) for v in default} == {IDMVehicle}
    conservative, _ = others("conservative")
    assert {type(v) for v in conservative} == {ConservativeDriver}
    mixed, env = others("aggressive")
    n_aggressive = sum(isinstance(v, AggressiveDriver) for v in mixed)
    assert n_aggressive == 10 and len(mixed) == 20
    assert all(lane.speed_limit is None for lane in env.unwrapped.road.network.lanes_list())
    assert {v.target_speed for v in mixed if isinstance(v, AggressiveDriver)} == {40.0}


def test_random_policy_evaluation_is_seeded() -> None:
    a = evaluate_policy("random", "conservative", 5, episodes=2, preset="quick", track=False)
    b = evaluate_policy("random", "conservative", 5, episodes=2, preset="quick", track=False)
    assert_frame_equal(a.episodes, b.episodes)
    assert a.episodes["seed"].to_list() == [10_000, 10_001]
    summary = a.summary()
    assert summary["avg_speed"] == pytest.approx(float(np.mean(a.episodes["avg_speed"].to_numpy())))
    with pytest.raises(NavConfigError, match="required for the random policy"):
        evaluate_policy("random", track=False)


def _fake(policy: str, vehicles: int, traffic: str, speed: float) -> EvaluationResult:
    frame = pl.DataFrame(
        {
            "episode": [0, 1],
            "seed": [0, 1],
            "steps": [10, 20],
            "return": [1.0, 3.0],
            "avg_speed": [speed - 1, speed + 1],
            "lane_changes": [1, 2],
            "collided": [True, False],
            "distance": [100.0, 300.0],
        }
    )
    return EvaluationResult(policy, traffic, vehicles, "quick", frame)


def test_table_v_puts_the_papers_numbers_beside_ours() -> None:
    results = [
        _fake("gcn", 10, "aggressive", 27.0),
        _fake("mlp", 20, "conservative", 20.0),
        _fake("random", 20, "default", 21.0),
        _fake("mlp", 20, "default", 23.0),
    ]
    frame = table_v(results)
    assert frame.select("policy", "vehicles", "traffic").rows() == [
        ("mlp", 20, "default"),
        ("mlp", 20, "conservative"),
        ("random", 20, "default"),
        ("gcn", 10, "aggressive"),
    ]
    row = frame.row(0, named=True)
    assert row["avg_speed"] == 23.0 and row["lane_changes"] == 1.5
    assert row["collision_rate"] == 0.5 and row["distance"] == 200.0 and row["mean_return"] == 2.0
    assert (row["avg_speed_paper"], row["lane_changes_paper"]) == PAPER_TABLE_V[
        ("mlp", 20, "default")
    ]
    assert frame.row(2, named=True)["avg_speed_paper"] is None
    # returns 1 and 3: resampled means are 1, 2, 3 with probabilities 1/4, 1/2, 1/4, so the
    # 2.5 and 97.5 percentiles are exactly 1 and 3 (the random policy's row too)
    # likewise speeds v - 1 and v + 1 give exactly (v - 1, v + 1), lane changes 1 and 2 (1, 2)
    for r in frame.iter_rows(named=True):
        assert (r["return_ci_low"], r["return_ci_high"]) == (1.0, 3.0)
        assert (r["avg_speed_ci_low"], r["avg_speed_ci_high"]) == (
            r["avg_speed"] - 1,
            r["avg_speed"] + 1,
        )
        assert (r["lane_changes_ci_low"], r["lane_changes_ci_high"]) == (1.0, 2.0)
    # a round trip through Parquet keeps the table
    assert_frame_equal(table_v(frame), frame)
    text = format_table_v(frame)
    assert "23.00 [22.00, 24.00] (22.65)" in text and "27.00 [26.00, 28.00] (28.9)" in text
    assert "1.50 [1.00, 2.00] (" in text
    assert "return [95 % CI]" in text and "2.00 [1.00, 3.00]" in text
    # a table written before the intervals existed: nulls, and the means alone in the text
    ci = [c for c in frame.columns if "_ci_" in c]
    old = table_v(frame.drop(ci))
    assert all(old[c].is_null().all() for c in ci) and old.columns == frame.columns
    assert "2.00 [" not in format_table_v(old) and "  2.00" in format_table_v(old)
    assert "23.00 (22.65)" in format_table_v(old)


def test_cli_evaluate_and_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ev"
    code = main(
        [
            "nav",
            "evaluate",
            "random",
            "--traffic",
            "default",
            "--vehicles",
            "3",
            "--episodes",
            "1",
            "--preset",
            "quick",
            "--no-track",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    assert (out / "episodes.parquet").is_file()
    assert main(["nav", "table", str(out / "table_v.parquet")]) == 0
    assert "RANDOM" in capsys.readouterr().out
    assert (
        main(["nav", "evaluate", "random", "--traffic", "rush", "--vehicles", "3", "--no-track"])
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: traffic must be one of")


def test_default_traffic_is_stock_highway_v0() -> None:
    from highway_env.envs.highway_env import HighwayEnv

    settings = EnvSettings(traffic="default", vehicles=20, simulation_frequency=5, duration=12)
    ours = make_env(settings)
    stock = HighwayEnv(config=settings.highway_config())
    ours.reset(seed=3)
    stock.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(12):
        action = int(rng.integers(5))
        a, b = ours.step(action), stock.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4]
        if a[2] or a[3]:
            break
