"""The navigation environment: highway-v0, 4 lanes, a DQN ego among three kinds of traffic.

Traffic settings (SPEC §10, the paper's Table V):

- ``default``: highway-env's stock highway-v0 and its stock ``IDMVehicle`` traffic, unchanged
  (lane speed limit 30 m/s; stock desired speeds are below it anyway).
- ``conservative``: every other vehicle a ``ConservativeDriver`` (SPEC §9 parameters).
- ``aggressive``: mixed traffic, a share :data:`DEFAULT_AGGRESSIVE_SHARE` of the other vehicles
  ``AggressiveDriver`` and the rest ``ConservativeDriver``.

The two non-default settings use the simulation area's ``TrafficEnv``
(:mod:`stylepredict.sim.drivers`) with ``ego_driver="rl"``: it owns the driver parameters, the
seeded class draw and the lifted lane speed limit (without which the aggressive 40 m/s would
silently become 30 m/s). The ego is highway-env's ``MDPVehicle`` with the stock target speeds
(20, 25, 30 m/s) in every setting, so the ego's own top speed is 30 m/s, as in the paper's
Table V where no ego exceeds 29.2 m/s.

Actions are ``DiscreteMetaAction`` (LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER); the observation
is ``Kinematics`` with the features and ranges of :mod:`stylepredict.nav.networks`; the reward is
highway-v0's stock reward (speed in [20, 30] m/s, right lane, collision).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from highway_env.envs.highway_env import HighwayEnv

from stylepredict.nav.errors import NavConfigError
from stylepredict.nav.settings import (
    EnvSettings,
)


class StockTrafficEnv(HighwayEnv):
    """highway-v0 unchanged (stock ``IDMVehicle`` traffic, 30 m/s lanes) on ``FastRoad``.

    ``FastRoad`` (:mod:`stylepredict.sim.fast_road`) is bit-identical to highway-env's ``Road``
    (tested by the simulation area) and spends less Python per step; nothing else changes.
    """

    def _create_road(self) -> None:
        from highway_env.road.road import RoadNetwork

        from stylepredict.sim.fast_road import FastRoad

        self.road = FastRoad(
            network=RoadNetwork.straight_road_network(self.config["lanes_count"], speed_limit=30),
            np_random=self.np_random,
            record_history=self.config["show_trajectories"],
            neighbour_vehicles_connected_lanes=self.config["neighbour_vehicles_connected_lanes"],
        )


def make_env(settings: EnvSettings, *, seed: int | None = None, engine: str = "highway-env") -> Any:
    """Build (and optionally seed) one navigation environment.

    Args:
        settings: the environment settings.
        seed: if given, the env is reset once with it so that later resets are reproducible.
        engine: ``"highway-env"`` (default) or ``"vector"``
            (:class:`stylepredict.nav.vector_env.VectorNavEnv`: the same MDP on the vector
            simulator).

    Returns:
        The environment (headless).

    Raises:
        NavConfigError: the settings or the engine are invalid.
    """
    settings.validate()
    if engine not in ("highway-env", "vector"):
        raise NavConfigError(f"engine must be 'highway-env' or 'vector', got {engine!r}")
    if engine == "vector":
        from stylepredict.nav.vector_env import VectorNavEnv

        vector_env = VectorNavEnv(settings)
        if seed is not None:
            vector_env.reset(seed=seed)
            vector_env.action_space.seed(seed)
        return vector_env
    env: HighwayEnv
    if settings.traffic == "default":
        env = StockTrafficEnv(config=settings.highway_config())
    else:
        from stylepredict.sim.drivers import TrafficEnv

        share = settings.aggressive_share if settings.traffic == "aggressive" else 0.0
        config = settings.highway_config()
        config.update({"ego_driver": "rl", "aggressive_share": share, "lane_speed_limit": None})
        env = TrafficEnv(config=config)
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


def ego_lane(env: HighwayEnv) -> int:
    """Return the ego's current lane index (the lane its centre is in)."""
    return int(env.unwrapped.vehicle.lane_index[2])


def ego_state(env: HighwayEnv) -> tuple[float, float, bool]:
    """Return ``(speed [m/s], x [m], crashed)`` of the ego vehicle."""
    vehicle = env.unwrapped.vehicle
    return float(vehicle.speed), float(np.asarray(vehicle.position)[0]), bool(vehicle.crashed)
