"""The navigation env on the vector simulator against highway-env's (same MDP, same episodes)."""

from __future__ import annotations

import numpy as np
import pytest

from sim.vector_reference import NAV_CASES, compare_nav
from stylepredict.nav.env import EnvSettings, ego_lane, ego_state, make_env
from stylepredict.nav.errors import NavConfigError
from stylepredict.nav.evaluate import run_episode

POSITION_TOLERANCE_M = 1e-6  # [m]
# Statistics of a fixed policy over the same seeds (tolerances of the equivalence check).
MEAN_SPEED_TOLERANCE = 0.05  # [m/s] mean over episodes of the ego's average speed
DISTANCE_TOLERANCE = 0.01  # relative difference of the mean distance driven
RETURN_TOLERANCE = 0.01  # relative difference of the mean return
COLLISION_RATE_TOLERANCE = 0.05  # absolute difference of the collision rate
LANE_CHANGES_TOLERANCE = 0.1  # absolute difference of the mean lane changes per episode


@pytest.mark.parametrize("case", NAV_CASES)
def test_same_episode_within_tolerance(case: tuple[str, int, int]) -> None:
    row = compare_nav(*case)
    assert row["max_ego_diff_m"] <= POSITION_TOLERANCE_M, row
    assert row["max_obs_diff"] <= 1e-6 and row["max_reward_diff"] <= 1e-9, row
    assert row["same_ends"] == 1.0, row


def test_spaces_helpers_and_errors() -> None:
    settings = EnvSettings(traffic="aggressive", vehicles=8, observed_vehicles=6)
    ours = make_env(settings, seed=3, engine="vector")
    ref = make_env(settings, seed=3)
    assert ours.observation_space == ref.observation_space
    assert ours.action_space == ref.action_space
    assert ego_lane(ours) == ego_lane(ref)
    assert ego_state(ours) == ego_state(ref)
    obs, info = ours.reset(seed=5)
    assert obs.dtype == np.float32 and obs.shape == (6, 5)
    assert info["crashed"] is False
    with pytest.raises(NavConfigError, match="engine"):
        make_env(settings, engine="carla")
    ref.close()


def _statistics(engine: str, traffic: str, seeds: range) -> dict[str, float]:
    """A fixed stock-traffic policy (keep right, go faster unless the lane ahead is close)."""
    env = make_env(EnvSettings(traffic=traffic, vehicles=20), engine=engine)

    def act(obs: np.ndarray) -> int:
        ahead = (obs[1:, 0] > 0) & (np.abs(obs[1:, 2]) < 0.1) & (obs[1:, 1] > 0)
        if ahead.any() and obs[1:, 1][ahead].min() < 0.25:  # someone within 25 m ahead
            return 0  # LANE_LEFT
        return 3 if obs[0, 3] < 0.7 else 2  # FASTER below 28 m/s, else LANE_RIGHT

    rows = [run_episode(env, act, seed) for seed in seeds]
    env.close()
    steps, returns, speeds, changes, collided, distance = (
        np.array(c, float) for c in zip(*rows, strict=True)
    )
    return {
        "return": float(returns.mean()),
        "speed": float(speeds.mean()),
        "lane_changes": float(changes.mean()),
        "collision_rate": float(collided.mean()),
        "distance": float(distance.mean()),
        "steps": float(steps.mean()),
    }


def _assert_equivalent(traffic: str, seeds: range) -> None:
    ours = _statistics("vector", traffic, seeds)
    theirs = _statistics("highway-env", traffic, seeds)
    assert theirs["lane_changes"] > 0  # the policy changes lanes: the check is not vacuous
    assert abs(ours["speed"] - theirs["speed"]) <= MEAN_SPEED_TOLERANCE, (ours, theirs)
    assert abs(ours["distance"] - theirs["distance"]) <= DISTANCE_TOLERANCE * theirs["distance"]
    assert abs(ours["return"] - theirs["return"]) <= RETURN_TOLERANCE * abs(theirs["return"])
    assert abs(ours["collision_rate"] - theirs["collision_rate"]) <= COLLISION_RATE_TOLERANCE
    assert abs(ours["lane_changes"] - theirs["lane_changes"]) <= LANE_CHANGES_TOLERANCE


def test_policy_statistics_equivalent_small() -> None:
    _assert_equivalent("default", range(4))


@pytest.mark.slow
@pytest.mark.timeout(3600)  # 100 stock highway-v0 episodes
def test_policy_statistics_equivalent_100_episodes() -> None:
    _assert_equivalent("default", range(100))


def test_stable_baselines3_accepts_the_env() -> None:
    import warnings

    from stable_baselines3 import DQN
    from stable_baselines3.common.env_checker import check_env

    env = make_env(EnvSettings(traffic="aggressive", vehicles=10), engine="vector")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the (V, F) observation shape, as highway-env's
        check_env(env, warn=True)
    model = DQN("MlpPolicy", env, learning_starts=20, buffer_size=500, seed=0, verbose=0)
    model.learn(60)
    assert model.num_timesteps == 60
