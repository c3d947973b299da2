"""``sim.vector.traffic_from_spawn``: the start state both vector engines build from spawn draws."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stylepredict.sim import vector_kernels as K
from stylepredict.sim.drivers import DRIVER_CLASSES
from stylepredict.sim.vector import (
    VectorTraffic,
    idm_params_row,
    straight_lanes,
    traffic_from_spawn,
)

LANE_WIDTH = 4.0  # [m] highway-env's StraightLane.DEFAULT_WIDTH
ROAD = 1_000.0  # [m]


def _traffic(controlled_ego: bool, speed_limit: float = math.nan) -> VectorTraffic:
    lanes = straight_lanes(3, ROAD, None)
    params = DRIVER_CLASSES["aggressive"].default_params()
    # vehicle 0 on lane 0's centre, 1 just off lane 2's centre, 2 nearer lane 1 than lane 2
    positions = [
        np.array([10.0, 0.0]),
        np.array([30.0, 2 * LANE_WIDTH + 0.3]),
        np.array([50.0, 5.5]),
    ]
    return traffic_from_spawn(
        positions,
        [0.0, 0.0, 0.0],
        [25.0, 24.0, 23.5],
        [idm_params_row(params, 4.0)] * 3,
        [30.0, 31.0, 29.0],
        lanes,
        ROAD,
        ["ego", "aggressive", "conservative"],
        [None, params, None],
        speed_limit=speed_limit,
        controlled_ego=controlled_ego,
    )


def test_lanes_timers_and_rest_state_by_hand() -> None:
    t = _traffic(controlled_ego=False)
    assert t.n == 3
    np.testing.assert_array_equal(t.lane_y, [0.0, LANE_WIDTH, 2 * LANE_WIDTH])
    np.testing.assert_array_equal(t.lane_index, [0, 2, 1])
    np.testing.assert_array_equal(t.target_lane, t.lane_index)
    assert t.target_lane is not t.lane_index  # the controllers move targets independently
    timers = [((10.0 + 0.0) * math.pi) % 1.0, ((30.0 + 8.3) * math.pi) % 1.0]
    timers.append(((50.0 + 5.5) * math.pi) % 1.0)
    np.testing.assert_allclose(t.timer, timers, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(t.x, [10.0, 30.0, 50.0])
    np.testing.assert_array_equal(t.target_speed, [30.0, 31.0, 29.0])
    np.testing.assert_array_equal(t.desired_speed, t.target_speed)
    assert not t.crashed.any() and not t.has_impact.any()
    assert t.impact.shape == (3, 2) and not t.impact.any()
    assert not t.steering.any() and not t.acceleration.any()
    np.testing.assert_array_equal(t.kind, [K.KIND_IDM] * 3)
    assert t.params.shape == (3, K.N_PARAMS)
    assert t.lane_length == ROAD and math.isnan(t.speed_limit)
    assert t.behaviors == ["ego", "aggressive", "conservative"]
    assert t.driver_params[0] is None and t.driver_params[1] is not None


def test_controlled_ego_and_speed_limit() -> None:
    t = _traffic(controlled_ego=True, speed_limit=30.0)
    np.testing.assert_array_equal(t.kind, [K.KIND_CONTROLLED, K.KIND_IDM, K.KIND_IDM])
    assert t.speed_limit == pytest.approx(30.0)
