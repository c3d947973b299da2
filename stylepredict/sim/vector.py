"""The vector simulator: the paper's traffic on arrays, stepped by numba kernels.

``simulate_vector_episode(config, seed)`` returns the same ``SimEpisode`` (tracks, labels,
maneuvers) as ``stylepredict.sim.recorder.simulate_episode`` for the same scenario and seed:

- **Start state.** :func:`spawn_traffic` repeats ``TrafficEnv._create_vehicles`` call for call on
  the generator ``gymnasium.utils.seeding.np_random(seed)`` that ``env.reset(seed=seed)``
  installs (class permutation, ``Vehicle.create_random``'s lane and speed draws and spacing,
  ``apply_params``' v0 and δ draws, ``IDMVehicle``'s lane-change timer), with highway-env's own
  lane objects for the positions, so the start state is highway-env's bit for bit.
- **Dynamics.** :mod:`stylepredict.sim.vector_kernels` (IDM, MOBIL, the lane-change and speed
  controllers, the bicycle model, the closest-lane rule and the collision check, in road order).
- **Recording.** The kernel records the recorder's per-frame arrays (slip velocity, lateral
  offset, heading error, lane, target lane, crash flag); the tracks, labels and ground truth are
  then built by the recorder's and ``maneuvers``' own functions.

The road is highway-env's straight road along +x (``RoadNetwork.straight_road_network``);
a vehicle reaching the end of its lane raises :class:`VectorSimulationError` (the traffic env
sizes the road so that this cannot happen within the episode).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import polars as pl

from stylepredict.sim import vector_kernels as K
from stylepredict.sim.drivers import (
    DRIVER_CLASSES,
    ROAD_LENGTH_DEFAULT,
    ROAD_LENGTH_MARGIN,
    VEHICLE_ACC_LIMIT,
    VEHICLE_LENGTH,
    DriverParams,
)
from stylepredict.sim.episode import (
    LABELS_SCHEMA,
    ScenarioConfig,
    SimEpisode,
    SimulationError,
    _Recording,
    _tracks,
)
from stylepredict.sim.maneuvers import (
    lane_changes,
    maneuvers_table,
    overspeeding,
    overtakings,
    weaving,
)

EGO_SPAWN_SPEED = 25.0  # [m/s] HighwayEnv._create_vehicles' ego speed
EGO_SPACING = 2.0  # [-] highway-v0's default "ego_spacing"
INITIAL_SPEED_RANGE = (23.0, 25.0)  # [m/s] Vehicle.DEFAULT_INITIAL_SPEEDS (lanes without limit)
DELTA_RANGE = (3.5, 4.5)  # [-] IDMVehicle.DELTA_RANGE
MAX_SPEED = 40.0  # [m/s] highway-env's Vehicle.MAX_SPEED (sizes the road, as make_traffic_env)


class VectorSimulationError(SimulationError):
    """The vector simulator cannot run a scenario (e.g. a vehicle ran past the road's end)."""


@dataclass
class VectorTraffic:
    """The state of every vehicle, in ``road.vehicles`` order (index 0 is the ego).

    Float arrays are float64, index arrays int64; ``params`` is (n, ``K.N_PARAMS``) in
    highway-env's units (columns ``K.P_*``).
    """

    x: np.ndarray
    y: np.ndarray
    speed: np.ndarray
    heading: np.ndarray
    lane_index: np.ndarray
    target_lane: np.ndarray
    target_speed: np.ndarray
    timer: np.ndarray
    crashed: np.ndarray
    has_impact: np.ndarray
    impact: np.ndarray
    steering: np.ndarray
    acceleration: np.ndarray
    kind: np.ndarray
    params: np.ndarray
    lane_y: np.ndarray
    lane_length: float
    speed_limit: float
    behaviors: list[str]
    desired_speed: np.ndarray
    driver_params: list[DriverParams | None]

    @property
    def n(self) -> int:
        """Number of vehicles."""
        return int(self.x.shape[0])


def idm_params_row(params: DriverParams, delta: float) -> np.ndarray:
    """One row of the parameter matrix, as ``StyleDriver.apply_params`` sets the attributes."""
    row = np.zeros(K.N_PARAMS)
    row[K.P_ACC_MAX] = float(max(VEHICLE_ACC_LIMIT, params.comfort_deceleration))
    row[K.P_COMFORT_ACC_MAX] = float(params.max_acceleration)
    row[K.P_COMFORT_ACC_MIN] = float(-params.comfort_deceleration)
    row[K.P_DISTANCE_WANTED] = float(params.min_distance + VEHICLE_LENGTH)
    row[K.P_TIME_WANTED] = float(params.time_gap)
    row[K.P_DELTA] = float(delta)
    row[K.P_POLITENESS] = float(params.politeness)
    row[K.P_MIN_ACC_GAIN] = float(params.min_acc_gain)
    row[K.P_MAX_BRAKING_IMPOSED] = float(params.safe_deceleration)
    return row


def straight_lanes(lanes: int, length: float, speed_limit: float | None) -> list[Any]:
    """highway-env's own lane objects of ``straight_road_network`` (used for spawn positions)."""
    from highway_env.road.road import RoadNetwork

    network = RoadNetwork.straight_road_network(lanes, speed_limit=speed_limit, length=length)
    return list(network.graph["0"]["1"])


class Spawner:
    """``Vehicle.create_random`` on highway-env's lanes with the env's generator."""

    def __init__(self, rng: np.random.Generator, lanes: list[Any]) -> None:
        self.rng = rng
        self.lanes = lanes
        self.positions: list[np.ndarray] = []  # the vehicles spawned so far

    def create(self, speed: float | None, spacing: float) -> tuple[np.ndarray, float, float]:
        """Draw one vehicle as ``Vehicle.create_random(road, speed=speed, spacing=spacing)``.

        Args:
            speed: the initial speed [m/s], or None to draw it (lane limit or 23–25 m/s).
            spacing: highway-env's spacing ratio to the vehicle ahead.

        Returns:
            ``(position, heading, speed)`` of the new vehicle, behind all spawned so far.
        """
        rng = self.rng
        rng.choice(["0"])  # _from: the network's single start node
        rng.choice(["1"])  # _to
        lane = self.lanes[int(rng.choice(len(self.lanes)))]
        if speed is None:
            if lane.speed_limit is not None:
                speed = rng.uniform(0.7 * lane.speed_limit, 0.8 * lane.speed_limit)
            else:
                speed = rng.uniform(INITIAL_SPEED_RANGE[0], INITIAL_SPEED_RANGE[1])
        default_spacing = 12 + 1.0 * speed
        offset = spacing * default_spacing * np.exp(-5 / 40 * len(self.lanes))
        x0 = (
            np.max([lane.local_coordinates(p)[0] for p in self.positions])
            if self.positions
            else 3 * offset
        )
        x0 += offset * rng.uniform(0.9, 1.1)
        position = np.array(lane.position(x0, 0), dtype=np.float64)
        self.positions.append(position)
        return position, float(lane.heading_at(x0)), speed


def traffic_from_spawn(
    positions: list[np.ndarray],
    headings: list[float],
    speeds: list[float],
    params: list[np.ndarray],
    target_speeds: list[float],
    lanes: list[Any],
    road_length: float,
    behaviors: list[str],
    driver_params: Sequence[DriverParams | None],
    speed_limit: float = math.nan,
    controlled_ego: bool = False,
) -> VectorTraffic:
    """The start state from the spawned vehicles (``Spawner.create`` draws, in road order).

    Each vehicle starts on its closest lane, aiming at it, with highway-env's lane-change timer
    ``(x + y)·π mod LANE_CHANGE_DELAY``, at rest otherwise (no steering, acceleration or crash).

    Args:
        positions: (x, y) [m] per vehicle.
        headings: yaw [rad] per vehicle.
        speeds: initial speed [m/s] per vehicle.
        params: parameter-matrix row per vehicle (``idm_params_row``).
        target_speeds: desired speed [m/s] per vehicle (also ``desired_speed``).
        lanes: highway-env's lane objects (``straight_lanes``).
        road_length: lane length [m].
        behaviors: class name per vehicle.
        driver_params: the driver parameters per vehicle (None where not a style driver).
        speed_limit: the lanes' speed limit [m/s] (NaN: none).
        controlled_ego: vehicle 0 follows the agent's actions (``K.KIND_CONTROLLED``).

    Returns:
        The traffic.
    """
    pos = np.array(positions, dtype=np.float64)
    lane_y = np.array([float(lane.start[1]) for lane in lanes])
    heading_arr = np.array(headings, dtype=np.float64)
    lane_index = np.array(
        [
            K.closest_lane(p[0], p[1], h, lane_y, road_length)
            for p, h in zip(pos, heading_arr, strict=True)
        ],
        dtype=np.int64,
    )
    n = pos.shape[0]
    kind = np.full(n, K.KIND_IDM, dtype=np.int64)
    if controlled_ego:
        kind[0] = K.KIND_CONTROLLED
    timers = np.array([(np.sum(p) * np.pi) % K.LANE_CHANGE_DELAY for p in pos], dtype=np.float64)
    return VectorTraffic(
        x=pos[:, 0].copy(),
        y=pos[:, 1].copy(),
        speed=np.array(speeds, dtype=np.float64),
        heading=heading_arr,
        lane_index=lane_index,
        target_lane=lane_index.copy(),
        target_speed=np.array(target_speeds, dtype=np.float64),
        timer=timers,
        crashed=np.zeros(n, dtype=np.bool_),
        has_impact=np.zeros(n, dtype=np.bool_),
        impact=np.zeros((n, 2)),
        steering=np.zeros(n),
        acceleration=np.zeros(n),
        kind=kind,
        params=np.array(params),
        lane_y=lane_y,
        lane_length=road_length,
        speed_limit=speed_limit,
        behaviors=behaviors,
        desired_speed=np.array(target_speeds, dtype=np.float64),
        driver_params=list(driver_params),
    )


def spawn_traffic(config: ScenarioConfig, seed: int) -> VectorTraffic:
    """The start state of ``make_traffic_env(...).reset(seed=seed)`` with a pure-traffic ego.

    Args:
        config: the scenario (vehicles, lanes, share, density, parameter overrides).
        seed: the env's reset seed.

    Returns:
        Every vehicle's state, parameters and class, in ``road.vehicles`` order.

    Raises:
        SimulationError: the scenario is invalid.
    """
    from gymnasium.utils import seeding

    config.validate()
    rng, _ = seeding.np_random(int(seed))
    road_length = max(ROAD_LENGTH_DEFAULT, MAX_SPEED * config.duration + ROAD_LENGTH_MARGIN)
    lanes = straight_lanes(config.lanes, float(road_length), None)
    n = config.vehicles + 1
    n_aggressive = round(float(config.aggressive_share) * n)
    classes = np.array(["conservative"] * n, dtype=object)
    if n_aggressive:
        classes[rng.permutation(n)[:n_aggressive]] = "aggressive"
    overrides = dict(config.driver_params or {})
    spawner = Spawner(rng, lanes)
    positions, headings, speeds = [], [], []
    rows, v0s, used = [], [], []
    for k in range(n):
        if k == 0:
            position, heading, speed = spawner.create(EGO_SPAWN_SPEED, EGO_SPACING)
        else:
            position, heading, speed = spawner.create(None, 1 / float(config.vehicles_density))
        behavior = str(classes[k])
        params = overrides.get(behavior, DRIVER_CLASSES[behavior].default_params())
        params.validate()
        v0 = params.desired_speed
        spread = params.desired_speed_spread
        if spread > 0:
            v0 = float(rng.uniform(v0 * (1 - spread), v0 * (1 + spread)))
        delta = float(rng.uniform(DELTA_RANGE[0], DELTA_RANGE[1]))
        positions.append(position)
        headings.append(heading)
        speeds.append(speed)
        rows.append(idm_params_row(params, delta))
        v0s.append(v0)
        used.append(params)
    return traffic_from_spawn(
        positions,
        headings,
        speeds,
        rows,
        v0s,
        lanes,
        float(road_length),
        [str(c) for c in classes],
        used,
    )


def run_traffic(
    traffic: VectorTraffic, n_frames: int, steps_per_frame: int, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Step the traffic in place and record ``n_frames`` frames (frame 0 = the current state).

    Args:
        traffic: the state, changed in place.
        n_frames: frames to record, frame 0 included.
        steps_per_frame: integration steps between two frames.
        dt: integration step [s].

    Returns:
        ``(out_f, out_i)`` as filled by ``vector_kernels.record_frame``.

    Raises:
        VectorSimulationError: a vehicle reached the end of the road.
    """
    out_f = np.zeros((n_frames, traffic.n, 8))
    out_i = np.zeros((n_frames, traffic.n, 3), dtype=np.int64)
    t = traffic
    status = K.run_episode(
        t.x,
        t.y,
        t.speed,
        t.heading,
        t.lane_index,
        t.target_lane,
        t.target_speed,
        t.timer,
        t.crashed,
        t.has_impact,
        t.impact,
        t.steering,
        t.acceleration,
        t.kind,
        t.params,
        t.lane_y,
        t.lane_length,
        t.speed_limit,
        float(dt),
        int(n_frames),
        int(steps_per_frame),
        out_f,
        out_i,
    )
    if status == K.PAST_ROAD_END:
        raise VectorSimulationError(
            f"a vehicle reached the end of the {t.lane_length:g} m road; lengthen the road"
        )
    return out_f, out_i


def _recording(out_f: np.ndarray, out_i: np.ndarray, dt: float) -> _Recording:
    n_frames, n, _ = out_f.shape
    rec = _Recording(n_frames, n, dt)
    for name, column in (
        ("x", 0),
        ("y", 1),
        ("vx", 2),
        ("vy", 3),
        ("speed", 4),
        ("heading", 5),
        ("lateral", 6),
        ("heading_error", 7),
    ):
        setattr(rec, name, np.ascontiguousarray(out_f[:, :, column]))
    rec.lane = out_i[:, :, 0].astype(np.int16)
    rec.target = out_i[:, :, 1].astype(np.int16)
    rec.crashed = out_i[:, :, 2].astype(bool)
    return rec


def _labels(
    episode_id: str, agent_ids: list[str], traffic: VectorTraffic, rec: _Recording
) -> pl.DataFrame:
    rows: dict[str, list[Any]] = {name: [] for name in LABELS_SCHEMA}
    for i, agent_id in enumerate(agent_ids):
        params = traffic.driver_params[i]
        if params is None:  # pragma: no cover - pure traffic only
            raise VectorSimulationError(f"vehicle {agent_id} is not a style driver")
        crashed_frames = np.flatnonzero(rec.crashed[:, i])
        rows["episode_id"].append(episode_id)
        rows["agent_id"].append(agent_id)
        rows["behavior"].append(traffic.behaviors[i])
        rows["is_ego"].append(i == 0)
        rows["desired_speed_drawn"].append(float(traffic.desired_speed[i]))
        rows["idm_delta"].append(float(traffic.params[i, K.P_DELTA]))
        for name, value in params.as_dict().items():
            rows[name].append(float(value))
        rows["crashed"].append(bool(crashed_frames.size))
        rows["crash_frame"].append(int(crashed_frames[0]) if crashed_frames.size else None)
    return pl.DataFrame(rows, schema=LABELS_SCHEMA)


def simulate_vector_episode(config: ScenarioConfig, seed: int) -> SimEpisode:
    """Simulate one pure-traffic episode with the vector simulator.

    Args:
        config: the scenario.
        seed: the seed; the same (config, seed) gives the same tracks bit for bit.

    Returns:
        The episode, with the recorder's tables and ground truth.

    Raises:
        SimulationError: the scenario is invalid.
        VectorSimulationError: a vehicle reached the end of the road.
    """
    traffic = spawn_traffic(config, seed)
    dt = 1.0 / config.simulation_frequency
    out_f, out_i = run_traffic(traffic, config.n_frames, config.steps_per_frame, dt)
    rec = _recording(out_f, out_i, dt)
    episode_id = config.episode_id(seed)
    agent_ids = [str(i) for i in range(traffic.n)]
    rate = config.record_rate
    mc = config.maneuvers
    changes = lane_changes(rec.lane, rec.target, rec.lateral, rec.heading_error, mc)
    intervals = (
        changes
        + overtakings(rec.x, rec.lane, mc)
        + overspeeding(rec.speed, rate, mc)
        + weaving(changes, rate, mc)
    )
    return SimEpisode(
        episode_id=episode_id,
        seed=int(seed),
        config=config,
        tracks=_tracks(episode_id, agent_ids, rec, rate),
        labels=_labels(episode_id, agent_ids, traffic, rec),
        maneuvers=maneuvers_table(intervals, episode_id, agent_ids, rate),
        sim_steps=(config.n_frames - 1) * config.steps_per_frame,
        engine="vector",
    )
