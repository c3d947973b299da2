"""FastRoad gives exactly what highway-env's stock Road gives (neighbours, whole episodes)."""

from __future__ import annotations

import numpy as np
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from hypothesis import given, settings
from hypothesis import strategies as st
from polars.testing import assert_frame_equal

from stylepredict.sim.fast_road import FastNetwork, FastRoad
from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

LANE_WIDTH = 4.0


def _roads(
    xs: list[float], lanes: list[int], offsets: list[float], n_lanes: int, angle: float = 0.0
):
    net = RoadNetwork.straight_road_network(n_lanes, speed_limit=None, angle=angle)
    fast_net = RoadNetwork.straight_road_network(
        n_lanes, speed_limit=None, angle=angle, net=FastNetwork()
    )
    stock = Road(network=net)
    fast = FastRoad(network=fast_net)
    rot = np.array([[np.cos(angle), np.sin(angle)], [-np.sin(angle), np.cos(angle)]])
    for road in (stock, fast):
        for x, lane, off in zip(xs, lanes, offsets, strict=True):
            pos = rot @ np.array([x, lane * LANE_WIDTH + off])
            road.vehicles.append(IDMVehicle(road, pos, 0.0, 20))
    return stock, fast


# Positions on a coarse grid so that exact ties (several vehicles at the same s) happen often.
@settings(max_examples=60, deadline=None)
@given(
    data=st.data(),
    n=st.integers(min_value=1, max_value=12),
    n_lanes=st.integers(min_value=1, max_value=4),
    angle=st.sampled_from([0.0, 0.0, 0.3]),  # 0.3 rad: not axis-aligned, the generic path
)
def test_neighbours_match_stock_road_with_ties(
    data: st.DataObject, n: int, n_lanes: int, angle: float
) -> None:
    xs = data.draw(st.lists(st.sampled_from([0.0, 5.0, 5.0, 10.0, 12.5]), min_size=n, max_size=n))
    lanes = data.draw(st.lists(st.integers(0, n_lanes - 1), min_size=n, max_size=n))
    offsets = data.draw(
        st.lists(st.sampled_from([0.0, 1.5, -2.9, 2.99, 2.0]), min_size=n, max_size=n)
    )
    stock, fast = _roads(xs, lanes, offsets, n_lanes, angle)
    headings = data.draw(st.lists(st.sampled_from([0.0, 0.1, -3.0]), min_size=n, max_size=n))
    for i in range(n):
        pos, heading = stock.vehicles[i].position, headings[i]
        assert fast.network.get_closest_lane_index(pos, heading) == (
            stock.network.get_closest_lane_index(pos, heading)
        )
        assert stock.vehicles[i].lane_index == fast.vehicles[i].lane_index
        for lane_id in range(n_lanes):
            idx = ("0", "1", lane_id)
            f_s, r_s = stock.neighbour_vehicles(stock.vehicles[i], idx)
            f_f, r_f = fast.neighbour_vehicles(fast.vehicles[i], idx)
            pos = {id(v): k for k, v in enumerate(stock.vehicles)}
            pos_f = {id(v): k for k, v in enumerate(fast.vehicles)}
            assert (f_s is None) == (f_f is None) and (r_s is None) == (r_f is None)
            if f_s is not None:
                assert pos[id(f_s)] == pos_f[id(f_f)]
            if r_s is not None:
                assert pos[id(r_s)] == pos_f[id(r_f)]


def test_episode_identical_with_stock_road_and_stock_env_loop() -> None:
    config = ScenarioConfig(vehicles=8, lanes=3, aggressive_share=0.5, duration=8.0)
    fast = simulate_episode(config, seed=5)
    stock = simulate_episode(config, seed=5, fast_road=False)
    env_loop = simulate_episode(config, seed=5, stepping="env", fast_road=False)
    assert_frame_equal(fast.tracks, stock.tracks)
    assert_frame_equal(fast.tracks, env_loop.tracks)
    assert_frame_equal(fast.maneuvers, env_loop.maneuvers)
    assert_frame_equal(fast.labels, env_loop.labels)


def test_identical_through_crashes() -> None:
    # Spawned 6x denser than highway-env's default: vehicles collide, so the collision
    # pre-filter and the crash dynamics are exercised.
    config = ScenarioConfig(
        vehicles=12, lanes=2, aggressive_share=0.8, duration=6.0, vehicles_density=6.0
    )
    fast = simulate_episode(config, seed=0)
    stock = simulate_episode(config, seed=0, stepping="env", fast_road=False)
    assert fast.labels["crashed"].sum() > 0
    assert_frame_equal(fast.tracks, stock.tracks)
    assert_frame_equal(fast.labels, stock.labels)
