"""Driver classes and the traffic env: parameters as in the paper's table, mapping, pitfalls."""

from __future__ import annotations

import numpy as np
import pytest

from stylepredict.sim.drivers import (
    AGGRESSIVE_MIN_ACC_GAIN_ZERO,
    DRIVER_CLASSES,
    AggressiveDriver,
    ConservativeDriver,
    DriverParams,
    DriversError,
    make_traffic_env,
    with_params,
)

# The paper's appendix table, typed in independently of the code (SPEC §9).
PAPER = {
    "conservative": dict(T=1.5, s0=5.0, a=3.0, b=6.0, p=0.5, gain=0.2, bsafe=3.0, v0=25.0),
    "aggressive": dict(T=1.2, s0=2.5, a=6.0, b=9.0, p=0.0, gain=0.0, bsafe=9.0, v0=40.0),
}


@pytest.mark.parametrize("name", ["conservative", "aggressive"])
def test_class_constants_match_the_paper(name: str) -> None:
    cls = DRIVER_CLASSES[name]
    row = PAPER[name]
    assert name == cls.BEHAVIOR
    assert row["T"] == cls.TIME_WANTED
    assert row["s0"] + 5.0 == cls.DISTANCE_WANTED  # centre-to-centre gaps, car length 5 m
    assert row["a"] == cls.COMFORT_ACC_MAX
    assert -row["b"] == cls.COMFORT_ACC_MIN
    assert row["p"] == cls.POLITENESS
    expected_gain = row["gain"] if row["gain"] > 0 else AGGRESSIVE_MIN_ACC_GAIN_ZERO
    assert expected_gain == cls.LANE_CHANGE_MIN_ACC_GAIN
    assert row["bsafe"] == cls.LANE_CHANGE_MAX_BRAKING_IMPOSED
    assert row["v0"] == cls.DESIRED_SPEED
    assert row["b"] <= cls.ACC_MAX  # ACC_MAX clips braking too


def test_env_instances_carry_their_class_parameters() -> None:
    env = make_traffic_env(vehicles=12, lanes=3, aggressive_share=0.5, seed=3, duration=5)
    vehicles = env.road.vehicles
    assert len(vehicles) == 13 and len(env.behaviors) == 13
    n_aggr = sum(b == "aggressive" for b in env.behaviors)
    assert n_aggr == round(0.5 * 13)
    for v, b in zip(vehicles, env.behaviors, strict=True):
        assert isinstance(v, DRIVER_CLASSES[b])
        if b == "conservative":
            assert 22.5 <= v.target_speed <= 27.5
        else:
            assert v.target_speed == 40.0
        assert 3.5 <= v.DELTA <= 4.5
        assert v.lane.speed_limit is None  # 40 m/s is not capped at 30
    # Distinct deltas: each vehicle draws its own exponent.
    assert len({v.DELTA for v in vehicles}) == len(vehicles)


def test_aggressive_reaches_forty_on_an_empty_road() -> None:
    env = make_traffic_env(vehicles=1, lanes=2, aggressive_share=1.0, seed=0, duration=30)
    dt = 1 / 20
    for _ in range(20 * 30):
        env.road.act()
        env.road.step(dt)
    speeds = [v.speed for v in env.road.vehicles]
    assert max(speeds) > 38.0  # would saturate at 30 with highway-v0's lane limit


def test_share_extremes_and_seed_determinism() -> None:
    env0 = make_traffic_env(vehicles=6, lanes=2, aggressive_share=0.0, seed=7)
    assert set(env0.behaviors) == {"conservative"}
    env1 = make_traffic_env(vehicles=6, lanes=2, aggressive_share=1.0, seed=7)
    assert set(env1.behaviors) == {"aggressive"}
    a = make_traffic_env(vehicles=6, lanes=2, aggressive_share=0.5, seed=11)
    b = make_traffic_env(vehicles=6, lanes=2, aggressive_share=0.5, seed=11)
    pa = np.array([v.position for v in a.road.vehicles])
    pb = np.array([v.position for v in b.road.vehicles])
    assert np.array_equal(pa, pb)
    assert [v.DELTA for v in a.road.vehicles] == [v.DELTA for v in b.road.vehicles]


def test_rl_ego_follows_actions() -> None:
    env = make_traffic_env(vehicles=5, lanes=4, aggressive_share=0.5, seed=2, ego="rl")
    assert env.behaviors[0] == "ego"
    assert not isinstance(env.vehicle, (AggressiveDriver, ConservativeDriver))
    obs, *_ = env.step(1)  # IDLE
    assert obs.shape[0] > 0


def test_param_override_and_validation() -> None:
    p = with_params("aggressive", time_gap=0.8)
    env = make_traffic_env(
        vehicles=4, lanes=2, aggressive_share=1.0, seed=1, driver_params={"aggressive": p}
    )
    assert all(v.TIME_WANTED == 0.8 for v in env.road.vehicles)
    assert ConservativeDriver.TIME_WANTED == 1.5  # the class constant is untouched
    with pytest.raises(DriversError, match="politeness"):
        DriverParams(1, 1, 1, 1, 2.0, 0, 0, 20).validate()
    with pytest.raises(DriversError, match="aggressive_share"):
        make_traffic_env(vehicles=4, lanes=2, aggressive_share=1.5, seed=1)
    with pytest.raises(DriversError, match="unknown driver parameter"):
        with_params("aggressive", speed=3.0)
