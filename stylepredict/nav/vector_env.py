"""The navigation environment on the vector simulator: highway-v0's MDP, stepped by numba kernels.

:class:`VectorNavEnv` is a ``gymnasium.Env`` with the same spaces, reset, step, observation,
reward and episode ends as :func:`stylepredict.nav.env.make_env`'s highway-env environments, for
the three traffic settings:

- **Start state** (same seed): ``default`` repeats ``HighwayEnv._create_vehicles`` (stock
  ``IDMVehicle`` traffic with ``randomize_behavior``, 30 m/s lanes), ``conservative`` and
  ``aggressive`` repeat ``TrafficEnv._create_vehicles`` with ``ego_driver="rl"``; the draws go
  through :class:`stylepredict.sim.vector.Spawner` on the env's seeded generator.
- **Ego**: highway-env's ``MDPVehicle`` under ``DiscreteMetaAction`` — FASTER/SLOWER move the
  speed index from the *current* speed (``speed_to_index``), LANE_LEFT/RIGHT move the target
  lane if reachable, then the kernels' ``ControlledVehicle`` steering and speed control.
- **Dynamics**: :func:`stylepredict.sim.vector_kernels.advance` for
  ``simulation_frequency // policy_frequency`` steps per decision.
- **Observation**: ``KinematicObservation`` (sorted, relative, normalised, clipped, see_behind
  False): vehicles within ``PERCEPTION_DISTANCE`` of the ego, at most 10 m behind it, sorted by
  |Δx| (stable), the nearest V − 1; velocities along the heading (``Vehicle.velocity``).
- **Reward and ends**: highway-v0's ``_reward`` (collision, right lane, forward speed in
  [20, 30] m/s, normalised, times on-road) and ``terminated`` = crashed,
  ``truncated`` = time ≥ duration.

``env.vehicle`` exposes the ego's ``speed``, ``position``, ``crashed`` and ``lane_index`` as
highway-env's ``env.unwrapped.vehicle`` does, for :mod:`stylepredict.nav.evaluate`.
Identity with highway-env is tested in tests/sim/test_vector_nav.py.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from stylepredict.nav.errors import NavConfigError
from stylepredict.nav.networks import FEATURES_RANGE, OBS_FEATURES
from stylepredict.nav.settings import EnvSettings
from stylepredict.sim import vector_kernels as K

ACTIONS: dict[int, str] = {0: "LANE_LEFT", 1: "IDLE", 2: "LANE_RIGHT", 3: "FASTER", 4: "SLOWER"}
TARGET_SPEEDS = np.linspace(20, 30, 3)  # [m/s] MDPVehicle.DEFAULT_TARGET_SPEEDS
PERCEPTION_DISTANCE = 5.0 * 40.0  # [m] AbstractEnv.PERCEPTION_DISTANCE = 5 × Vehicle.MAX_SPEED
STOCK_SPEED_LIMIT = 30.0  # [m/s] highway-v0's lanes
STOCK_ROAD_LENGTH = 10_000.0  # [m] straight_road_network's default length
EGO_SPAWN_SPEED = 25.0  # [m/s] HighwayEnv._create_vehicles' ego speed
EGO_SPACING = 2.0  # [-] highway-v0's "ego_spacing"
COLLISION_REWARD = -1.0  # highway-v0 "collision_reward"
RIGHT_LANE_REWARD = 0.1  # highway-v0 "right_lane_reward"
HIGH_SPEED_REWARD = 0.4  # highway-v0 "high_speed_reward"
REWARD_SPEED_RANGE = (20.0, 30.0)  # [m/s] highway-v0 "reward_speed_range"


def _lmap(v: Any, x: tuple[float, float], y: tuple[float, float]) -> Any:
    """``highway_env.utils.lmap``."""
    return y[0] + (v - x[0]) * (y[1] - y[0]) / (x[1] - x[0])


class EgoView:
    """The ego's state with the attribute names of a highway-env vehicle (read-only)."""

    def __init__(self, env: VectorNavEnv) -> None:
        self._env = env

    @property
    def speed(self) -> float:
        """Speed [m/s]."""
        return float(self._env.traffic.speed[0])

    @property
    def position(self) -> np.ndarray:
        """Position (x, y) [m]."""
        t = self._env.traffic
        return np.array([t.x[0], t.y[0]])

    @property
    def heading(self) -> float:
        """Heading [rad]."""
        return float(self._env.traffic.heading[0])

    @property
    def crashed(self) -> bool:
        """Whether the ego has crashed."""
        return bool(self._env.traffic.crashed[0])

    @property
    def lane_index(self) -> tuple[str, str, int]:
        """highway-env's lane index of the ego's lane."""
        return ("0", "1", int(self._env.traffic.lane_index[0]))

    @property
    def target_lane_index(self) -> tuple[str, str, int]:
        """highway-env's lane index of the ego's target lane."""
        return ("0", "1", int(self._env.traffic.target_lane[0]))


class VectorNavEnv(gym.Env):
    """highway-v0's navigation MDP with the traffic on the vector simulator."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012  (gymnasium.Env attribute)

    def __init__(self, settings: EnvSettings) -> None:
        settings.validate()
        self.settings = settings
        self.observation_space = spaces.Box(
            shape=(settings.observed_vehicles, len(OBS_FEATURES)),
            low=-np.inf,
            high=np.inf,
            dtype=np.float32,
        )
        self.action_space = spaces.Discrete(len(ACTIONS))
        self.vehicle = EgoView(self)
        self.time = 0.0
        self.speed_index = 1
        self.traffic: Any = None

    # --- reset -------------------------------------------------------------------------------
    def _spawn(self, rng: np.random.Generator) -> Any:
        from stylepredict.sim.drivers import DRIVER_CLASSES
        from stylepredict.sim.vector import (
            DELTA_RANGE,
            Spawner,
            idm_params_row,
            straight_lanes,
            traffic_from_spawn,
        )

        s = self.settings
        stock = s.traffic == "default"
        speed_limit = STOCK_SPEED_LIMIT if stock else None
        lanes = straight_lanes(s.lanes, STOCK_ROAD_LENGTH, speed_limit)
        classes = np.array(["conservative"] * s.vehicles, dtype=object)
        if not stock:
            share = s.aggressive_share if s.traffic == "aggressive" else 0.0
            n_aggressive = round(float(share) * s.vehicles)
            if n_aggressive:
                classes[rng.permutation(s.vehicles)[:n_aggressive]] = "aggressive"
        spawner = Spawner(rng, lanes)
        position, heading, speed = spawner.create(EGO_SPAWN_SPEED, EGO_SPACING)
        positions, headings, speeds = [position], [heading], [speed]
        rows = [np.zeros(K.N_PARAMS)]
        targets = [float(speed)]
        behaviors = ["ego"]
        for k in range(s.vehicles):
            position, heading, speed = spawner.create(None, 1 / 1.0)  # vehicles_density 1
            if stock:
                from highway_env.vehicle.behavior import IDMVehicle as Stock

                delta = float(rng.uniform(low=Stock.DELTA_RANGE[0], high=Stock.DELTA_RANGE[1]))
                row = np.zeros(K.N_PARAMS)
                row[K.P_ACC_MAX] = Stock.ACC_MAX
                row[K.P_COMFORT_ACC_MAX] = Stock.COMFORT_ACC_MAX
                row[K.P_COMFORT_ACC_MIN] = Stock.COMFORT_ACC_MIN
                row[K.P_DISTANCE_WANTED] = Stock.DISTANCE_WANTED
                row[K.P_TIME_WANTED] = Stock.TIME_WANTED
                row[K.P_DELTA] = delta
                row[K.P_POLITENESS] = Stock.POLITENESS
                row[K.P_MIN_ACC_GAIN] = Stock.LANE_CHANGE_MIN_ACC_GAIN
                row[K.P_MAX_BRAKING_IMPOSED] = Stock.LANE_CHANGE_MAX_BRAKING_IMPOSED
                target = float(speed)
                behaviors.append("default")
            else:
                behavior = str(classes[k])
                params = DRIVER_CLASSES[behavior].default_params()
                target = params.desired_speed
                if params.desired_speed_spread > 0:
                    spread = params.desired_speed_spread
                    target = float(rng.uniform(target * (1 - spread), target * (1 + spread)))
                row = idm_params_row(params, float(rng.uniform(DELTA_RANGE[0], DELTA_RANGE[1])))
                behaviors.append(behavior)
            positions.append(position)
            headings.append(heading)
            speeds.append(speed)
            rows.append(row)
            targets.append(target)
        self.speed_index = self._speed_to_index(float(speeds[0]))
        targets[0] = float(TARGET_SPEEDS[self.speed_index])
        return traffic_from_spawn(
            positions,
            headings,
            speeds,
            rows,
            targets,
            lanes,
            STOCK_ROAD_LENGTH,
            behaviors,
            [None] * len(positions),
            speed_limit=math.nan if speed_limit is None else float(speed_limit),
            controlled_ego=True,
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset with ``seed`` (gymnasium's seeding, as highway-env's ``reset``)."""
        super().reset(seed=seed)
        self.time = 0.0
        self.traffic = self._spawn(self.np_random)
        obs = self._observe()
        return obs, self._info(None)

    # --- step --------------------------------------------------------------------------------
    @staticmethod
    def _speed_to_index(speed: float) -> int:
        """``MDPVehicle.speed_to_index``."""
        x = (speed - TARGET_SPEEDS[0]) / (TARGET_SPEEDS[-1] - TARGET_SPEEDS[0])
        return int(
            np.int64(np.clip(np.round(x * (TARGET_SPEEDS.size - 1)), 0, TARGET_SPEEDS.size - 1))
        )

    def _decide(self, action: str) -> None:
        """``MDPVehicle.act`` / ``ControlledVehicle.act``: move the ego's targets."""
        t = self.traffic
        if action in ("FASTER", "SLOWER"):
            step = 1 if action == "FASTER" else -1
            index = self._speed_to_index(float(t.speed[0])) + step
            self.speed_index = int(np.clip(index, 0, TARGET_SPEEDS.size - 1))
            t.target_speed[0] = float(TARGET_SPEEDS[self.speed_index])
        elif action in ("LANE_LEFT", "LANE_RIGHT"):
            step = 1 if action == "LANE_RIGHT" else -1
            new = int(np.clip(int(t.target_lane[0]) + step, 0, t.lane_y.shape[0] - 1))
            lateral = t.y[0] - t.lane_y[new]
            longitudinal = t.x[0] - 0.0
            reachable = abs(lateral) <= 2 * K.LANE_WIDTH and (
                0 <= longitudinal < t.lane_length + K.LANE_VEHICLE_LENGTH
            )
            if reachable:
                t.target_lane[0] = new

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One decision: the ego's action, then ``simulation / policy frequency`` steps."""
        from stylepredict.sim.vector import VectorSimulationError

        s = self.settings
        if self.traffic is None:
            raise NavConfigError("call reset() before step()")
        self.time += 1 / s.policy_frequency
        self._decide(ACTIONS[int(action)])
        t = self.traffic
        status = K.advance(
            t.x, t.y, t.speed, t.heading, t.lane_index, t.target_lane, t.target_speed, t.timer,
            t.crashed, t.has_impact, t.impact, t.steering, t.acceleration, t.kind, t.params,
            t.lane_y, t.lane_length, t.speed_limit, 1 / s.simulation_frequency,
            int(s.simulation_frequency // s.policy_frequency),
        )  # fmt: skip
        if status != K.OK:
            raise VectorSimulationError("a vehicle reached the end of the road")
        obs = self._observe()
        reward = self._reward()
        terminated = bool(t.crashed[0])
        truncated = bool(self.time >= s.duration)
        return obs, reward, terminated, truncated, self._info(int(action))

    # --- observation, reward -----------------------------------------------------------------
    def _observe(self) -> np.ndarray:
        t = self.traffic
        v_count = self.settings.observed_vehicles
        vx = t.speed * np.cos(t.heading)
        vy = t.speed * np.sin(t.heading)
        dx = t.x - t.x[0]
        dy = t.y - t.y[0]
        near = np.sqrt(dx * dx + dy * dy) < PERCEPTION_DISTANCE
        near &= dx > -2 * K.VEHICLE_LENGTH  # see_behind=False: at most 2 lengths behind
        near[0] = False
        others = np.flatnonzero(near)
        others = others[np.argsort(np.abs(dx[others]), kind="stable")][: v_count - 1]
        rows = np.zeros((1 + others.size, 5))
        rows[0] = (1.0, t.x[0], t.y[0], vx[0], vy[0])
        rows[1:, 0] = 1.0
        rows[1:, 1] = t.x[others] - t.x[0]
        rows[1:, 2] = t.y[others] - t.y[0]
        rows[1:, 3] = vx[others] - vx[0]
        rows[1:, 4] = vy[others] - vy[0]
        for column, feature in enumerate(OBS_FEATURES):
            if feature in FEATURES_RANGE:
                low, high = FEATURES_RANGE[feature]
                rows[:, column] = np.clip(_lmap(rows[:, column], (low, high), (-1, 1)), -1, 1)
        obs = np.zeros((v_count, len(OBS_FEATURES)))
        obs[: rows.shape[0]] = rows
        return obs.astype(np.float32)

    def _rewards(self) -> dict[str, float]:
        t = self.traffic
        lanes = t.lane_y.shape[0]
        forward_speed = t.speed[0] * np.cos(t.heading[0])
        scaled_speed = _lmap(forward_speed, REWARD_SPEED_RANGE, (0, 1))
        lateral = t.y[0] - t.lane_y[t.lane_index[0]]
        on_road = abs(lateral) <= K.LANE_WIDTH / 2 and (
            -K.LANE_VEHICLE_LENGTH <= t.x[0] < t.lane_length + K.LANE_VEHICLE_LENGTH
        )
        return {
            "collision_reward": float(t.crashed[0]),
            "right_lane_reward": int(t.target_lane[0]) / max(lanes - 1, 1),
            "high_speed_reward": float(np.clip(scaled_speed, 0, 1)),
            "on_road_reward": float(on_road),
        }

    def _reward(self) -> float:
        rewards = self._rewards()
        weights = {
            "collision_reward": COLLISION_REWARD,
            "right_lane_reward": RIGHT_LANE_REWARD,
            "high_speed_reward": HIGH_SPEED_REWARD,
        }
        reward = sum(weights.get(name, 0) * value for name, value in rewards.items())
        reward = _lmap(reward, (COLLISION_REWARD, HIGH_SPEED_REWARD + RIGHT_LANE_REWARD), (0, 1))
        return float(reward * rewards["on_road_reward"])

    def _info(self, action: int | None) -> dict[str, Any]:
        return {
            "speed": float(self.traffic.speed[0]),
            "crashed": bool(self.traffic.crashed[0]),
            "action": action,
            "rewards": self._rewards(),
        }

    def close(self) -> None:
        """Nothing to release."""
