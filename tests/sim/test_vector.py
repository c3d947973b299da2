"""The vector simulator against highway-env 1.12.1: start states, trajectories, episodes, errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from sim.vector_reference import CASES, NAV_CASES, SAME_ARITHMETIC, compare
from stylepredict.sim import vector_kernels as K
from stylepredict.sim.drivers import make_traffic_env, with_params
from stylepredict.sim.recorder import ScenarioConfig, SimulationError, simulate_episode
from stylepredict.sim.vector import (
    VectorSimulationError,
    run_traffic,
    simulate_vector_episode,
    spawn_traffic,
)

REPO = Path(__file__).resolve().parents[2]
POSITION_TOLERANCE_M = 1e-6  # [m] the bar for "identical trajectories"


@pytest.mark.parametrize(
    ("config", "seed"),
    [
        (ScenarioConfig(vehicles=20, lanes=4, aggressive_share=0.3), 0),
        (ScenarioConfig(vehicles=5, lanes=2, aggressive_share=0.0), 7),
        (ScenarioConfig(vehicles=9, lanes=6, aggressive_share=1.0, vehicles_density=2.5), 3),
        (
            ScenarioConfig(
                vehicles=6,
                lanes=3,
                aggressive_share=0.5,
                driver_params={
                    "conservative": with_params("conservative", desired_speed_spread=0.0),
                    "aggressive": with_params("aggressive", comfort_deceleration=11.0),
                },
            ),
            11,
        ),
    ],
)
def test_spawn_is_highway_envs_start_state(config: ScenarioConfig, seed: int) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = make_traffic_env(
            config.vehicles,
            config.lanes,
            config.aggressive_share,
            seed,
            config.duration,
            vehicles_density=config.vehicles_density,
            driver_params=dict(config.driver_params) if config.driver_params else None,
        )
    t = spawn_traffic(config, seed)
    vehicles = env.road.vehicles
    assert t.behaviors == env.behaviors
    assert t.x.tolist() == [float(v.position[0]) for v in vehicles]
    assert t.y.tolist() == [float(v.position[1]) for v in vehicles]
    assert t.speed.tolist() == [float(v.speed) for v in vehicles]
    assert t.heading.tolist() == [float(v.heading) for v in vehicles]
    assert t.target_speed.tolist() == [float(v.target_speed) for v in vehicles]
    assert t.timer.tolist() == [float(v.timer) for v in vehicles]
    assert t.lane_index.tolist() == [v.lane_index[2] for v in vehicles]
    columns = {
        K.P_ACC_MAX: "ACC_MAX",
        K.P_COMFORT_ACC_MAX: "COMFORT_ACC_MAX",
        K.P_COMFORT_ACC_MIN: "COMFORT_ACC_MIN",
        K.P_DISTANCE_WANTED: "DISTANCE_WANTED",
        K.P_TIME_WANTED: "TIME_WANTED",
        K.P_DELTA: "DELTA",
        K.P_POLITENESS: "POLITENESS",
        K.P_MIN_ACC_GAIN: "LANE_CHANGE_MIN_ACC_GAIN",
        K.P_MAX_BRAKING_IMPOSED: "LANE_CHANGE_MAX_BRAKING_IMPOSED",
    }
    for column, attribute in columns.items():
        assert t.params[:, column].tolist() == [float(getattr(v, attribute)) for v in vehicles]
    env.close()


@pytest.fixture(scope="module")
def same_arithmetic() -> dict[str, list[dict[str, float]]]:
    """``tests.sim.vector_reference`` run in a subprocess whose numpy uses libm's scalar
    functions and plain (non-FMA) BLAS dot products: there highway-env and the kernels do the
    same floating-point operations."""
    env = {**os.environ, **SAME_ARITHMETIC, "PYTHONPATH": str(REPO)}
    result = subprocess.run(
        [sys.executable, "-m", "tests.sim.vector_reference"],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    return json.loads(result.stdout)  # type: ignore[no-any-return]


def test_trajectories_identical_with_the_same_arithmetic(
    same_arithmetic: dict[str, list[dict[str, float]]],
) -> None:
    rows = same_arithmetic["traffic"]
    assert len(rows) == len(CASES)
    for (config, seed), row in zip(CASES, rows, strict=True):
        assert row["steps"] * (1.0 / config.simulation_frequency) >= 10.0
        assert row["max_diff_m"] <= POSITION_TOLERANCE_M, (config, seed, row)
        assert row["max_speed_diff"] <= 1e-9 and row["max_heading_diff"] <= 1e-9, row
        assert row["same_lanes"] == 1.0, row
        assert row["crashed"] == row["crashed_vector"], row
    assert any(row["crashed"] > 0 for row in rows)  # the collision code was exercised


def test_navigation_identical_with_the_same_arithmetic(
    same_arithmetic: dict[str, list[dict[str, float]]],
) -> None:
    rows = same_arithmetic["nav"]
    assert len(rows) == len(NAV_CASES)
    for case, row in zip(NAV_CASES, rows, strict=True):
        assert row["max_ego_diff_m"] <= POSITION_TOLERANCE_M, (case, row)
        assert row["max_obs_diff"] <= 1e-6 and row["max_reward_diff"] <= 1e-9, (case, row)
        assert row["same_ends"] == 1.0, (case, row)
    assert max(row["decisions"] for row in rows) >= 10  # >= 10 s at 1 Hz
    assert any(row["crashed"] for row in rows)  # an episode ends in a collision


def test_trajectories_within_tolerance_with_numpys_own_kernels() -> None:
    # In this process numpy may use its SIMD tan/arctan/arcsin/pow and FMA dot products:
    # differences of a few ulp, far below the bar over 12 s.
    config, seed = CASES[0]
    row = compare(config, seed)
    assert row["max_diff_m"] <= POSITION_TOLERANCE_M, row
    assert row["same_lanes"] == 1.0, row


def test_episode_tables_match_highway_env() -> None:
    config = ScenarioConfig(vehicles=10, lanes=3, aggressive_share=0.5, duration=12.0)
    ours = simulate_episode(config, 4, engine="vector")
    theirs = simulate_episode(config, 4, engine="highway-env")
    assert ours.engine == "vector" and theirs.engine == "highway-env"
    assert ours.episode_id == theirs.episode_id and ours.sim_steps == theirs.sim_steps
    assert ours.labels.equals(theirs.labels)
    assert ours.maneuvers.equals(theirs.maneuvers)
    assert ours.maneuvers.height > 0
    exact = ["episode_id", "frame", "t", "agent_id", "agent_type", "lane"]
    assert ours.tracks.select(exact).equals(theirs.tracks.select(exact))
    for column in ("x", "y", "vx", "vy", "heading"):
        diff = np.abs(ours.tracks[column].to_numpy() - theirs.tracks[column].to_numpy())
        assert diff.max() <= POSITION_TOLERANCE_M, column


def test_same_seed_same_tracks_other_seed_other_tracks() -> None:
    config = ScenarioConfig(vehicles=8, lanes=3, aggressive_share=0.4, duration=6.0)
    a = simulate_vector_episode(config, 5)
    b = simulate_vector_episode(config, 5)
    c = simulate_vector_episode(config, 6)
    assert a.tracks.equals(b.tracks) and a.labels.equals(b.labels)
    assert a.maneuvers.equals(b.maneuvers)
    assert not a.tracks.equals(c.tracks)


def test_write_gives_the_same_sidecars_and_tagged_mcap(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    config = ScenarioConfig(vehicles=6, lanes=3, aggressive_share=0.5, duration=4.0)
    ours = simulate_episode(config, 2, engine="vector").write(tmp_path / "vector")
    theirs = simulate_episode(config, 2).write(tmp_path / "highway-env")
    assert pl.read_parquet(ours["labels"]).equals(pl.read_parquet(theirs["labels"]))
    assert pl.read_parquet(ours["maneuvers"]).equals(pl.read_parquet(theirs["maneuvers"]))
    with open(ours["mcap"], "rb") as fh:
        meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}["stylepredict"]
    assert meta["engine"] == "vector" and meta["seed"] == "2"


def test_unknown_engine_and_road_end_are_errors() -> None:
    config = ScenarioConfig(vehicles=3, lanes=2, duration=2.0)
    with pytest.raises(SimulationError, match="engine"):
        simulate_episode(config, 0, engine="sumo")  # type: ignore[arg-type]
    t = spawn_traffic(config, 0)
    t.lane_length = float(t.x.max()) + 1.0  # the leader is past the end of its lane at once
    with pytest.raises(VectorSimulationError, match="end of the"):
        run_traffic(t, 3, 2, 0.05)


def test_free_road_idm_reaches_desired_speed() -> None:
    # Independent of highway-env: one vehicle on an empty road follows the closed-form IDM
    # free-road law dv/dt = a (1 - (v/v0)^δ), integrated here with explicit Euler at 20 Hz.
    config = ScenarioConfig(vehicles=1, lanes=1, aggressive_share=0.0, duration=30.0)
    t = spawn_traffic(config, 1)
    t.y[1] = -10_000.0  # the other vehicle 10 km off the lane: the ego drives on a free road
    v, a, delta, v0 = (
        t.speed[0],
        t.params[0, K.P_COMFORT_ACC_MAX],
        t.params[0, K.P_DELTA],
        t.target_speed[0],
    )
    out_f, _ = run_traffic(t, 301, 2, 0.05)
    expected = [v]
    for _ in range(600):
        v = v + a * (1 - (max(v, 0.0) / v0) ** delta) * 0.05
        expected.append(v)
    assert np.allclose(out_f[:, 0, 4], expected[::2], atol=1e-9)
    assert abs(out_f[-1, 0, 4] - v0) < 0.5


def test_cli_engine_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from mcap.reader import make_reader

    from stylepredict.cli import main

    base = ["simulate", "-n", "4", "-l", "2", "-k", "1", "--seed", "3", "--duration", "3"]
    base += ["--workers", "1", "--no-progress"]
    assert main([*base, "-o", str(tmp_path / "v")]) == 0  # the default engine
    assert main([*base, "-o", str(tmp_path / "h"), "--engine", "highway-env"]) == 0
    stem = "sim-n4-l2-a0p30-s3"
    for sidecar in ("labels", "maneuvers"):
        ours = pl.read_parquet(tmp_path / "v" / f"{stem}.{sidecar}.parquet")
        assert ours.equals(pl.read_parquet(tmp_path / "h" / f"{stem}.{sidecar}.parquet"))
    engines = []
    for folder in ("v", "h"):
        with open(tmp_path / folder / f"{stem}.mcap", "rb") as fh:
            meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}["stylepredict"]
        engines.append(meta.get("engine", "highway-env"))
    assert engines == ["vector", "highway-env"]
    code = main([*base, "-o", str(tmp_path / "x"), "--engine", "sumo"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: ") and "--engine" in err[-1]
