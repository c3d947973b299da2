"""One simulated episode: step highway-env, record tracks on the 10 Hz grid, derive ground truth.

Recording choices (documented in docs/SIMULATION.md):

- The simulation integrates at ``simulation_frequency`` (default 20 Hz, a multiple of the 10 Hz
  grid of ``stylepredict.tracks.DEFAULT_RATE_HZ``) and records every
  ``simulation_frequency / record_rate``-th step, frame 0 being the state after reset. The grid
  is exact: ``t = frame / record_rate``; nothing is interpolated.
- Velocity is the kinematic bicycle model's velocity of the centre with slip angle
  β = arctan(tan(δ)/2): exactly the velocity that moved the vehicle during its last integration
  step (1/``simulation_frequency`` s), i.e. that step's displacement / dt. highway-env's
  ``vehicle.velocity`` ignores β and points along the heading, which is wrong during a lane
  change (SPEC §9). Frame 0 (nothing has moved yet) has the spawn speed along the heading.
- ``heading`` (yaw ψ) is an extra column next to the tracks schema and goes into the MCAP.
- Two stepping modes give bit-identical recordings: ``"road"`` (default) calls ``road.act();
  road.step(dt)`` and builds no observation or reward; ``"env"`` calls highway-env's stock
  ``env.step`` with a fixed action at ``policy_frequency = record_rate`` (the benchmark's
  reference).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import polars as pl

from stylepredict.sim.drivers import (
    StyleDriver,
    TrafficEnv,
    make_traffic_env,
)
from stylepredict.sim.episode import (
    ENGINES,
    LABELS_SCHEMA,
    Engine,
    ScenarioConfig,
    SimEpisode,
    SimulationError,
    Stepping,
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

# The episode's types are defined in sim/episode.py; callers import them from here with the
# function that builds an episode.
__all__ = [
    "ENGINES",
    "LABELS_SCHEMA",
    "Engine",
    "ScenarioConfig",
    "SimEpisode",
    "SimulationError",
    "Stepping",
    "simulate_episode",
]


def _run(env: TrafficEnv, config: ScenarioConfig, stepping: Stepping) -> tuple[_Recording, int]:
    vehicles = list(env.road.vehicles)
    k = config.steps_per_frame
    dt = 1.0 / config.simulation_frequency
    rec = _Recording(config.n_frames, len(vehicles), dt)
    rec.record(0, vehicles)
    road = env.road
    for frame in range(1, config.n_frames):
        if stepping == "road":
            for _ in range(k):
                road.act()
                road.step(dt)
        else:
            env.step(1)  # DiscreteMetaAction IDLE; the pure-traffic ego ignores it
        rec.record(frame, vehicles)
    return rec, (config.n_frames - 1) * k


def _labels(
    episode_id: str, agent_ids: list[str], env: TrafficEnv, rec: _Recording
) -> pl.DataFrame:
    rows: dict[str, list[Any]] = {name: [] for name in LABELS_SCHEMA}
    for i, (agent_id, v) in enumerate(zip(agent_ids, env.road.vehicles, strict=True)):
        if not isinstance(v, StyleDriver):  # pragma: no cover - pure traffic only
            raise SimulationError(f"vehicle {agent_id} is not a StyleDriver")
        crashed_frames = np.flatnonzero(rec.crashed[:, i])
        rows["episode_id"].append(episode_id)
        rows["agent_id"].append(agent_id)
        rows["behavior"].append(v.BEHAVIOR)
        rows["is_ego"].append(i == 0)
        rows["desired_speed_drawn"].append(float(v.desired_speed_drawn))
        rows["idm_delta"].append(float(v.DELTA))
        for name, value in v.params.as_dict().items():
            rows[name].append(float(value))
        rows["crashed"].append(bool(crashed_frames.size))
        rows["crash_frame"].append(int(crashed_frames[0]) if crashed_frames.size else None)
    return pl.DataFrame(rows, schema=LABELS_SCHEMA)


def simulate_episode(
    config: ScenarioConfig,
    seed: int,
    *,
    stepping: Stepping = "road",
    fast_road: bool = True,
    engine: Engine = "highway-env",
) -> SimEpisode:
    """Simulate one pure-traffic episode and derive its ground truth.

    Args:
        config: the scenario.
        seed: the seed; the same (config, seed) gives the same tracks bit for bit.
        stepping: ``"road"`` (fast, default) or ``"env"`` (highway-env's ``env.step`` loop).
        fast_road: use ``FastRoad`` (default) or highway-env's stock ``Road``; the recordings
            are bit-identical either way.
        engine: ``"highway-env"`` (default) or ``"vector"``
            (:func:`stylepredict.sim.vector.simulate_vector_episode`; ``stepping`` and
            ``fast_road`` do not apply to it).

    Returns:
        The episode (tracks with heading, labels, maneuvers).

    Raises:
        SimulationError: the scenario is invalid.
    """
    config.validate()
    if engine not in ENGINES:
        raise SimulationError(f"engine must be one of {ENGINES}, got {engine!r}")
    if engine == "vector":
        from stylepredict.sim.vector import simulate_vector_episode

        return simulate_vector_episode(config, seed)
    if stepping not in ("road", "env"):
        raise SimulationError(f"stepping must be 'road' or 'env', got {stepping!r}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = make_traffic_env(
            config.vehicles,
            config.lanes,
            config.aggressive_share,
            seed,
            config.duration,
            simulation_frequency=config.simulation_frequency,
            policy_frequency=round(config.record_rate),
            vehicles_density=config.vehicles_density,
            driver_params=dict(config.driver_params) if config.driver_params else None,
            fast_road=fast_road,
        )
        rec, steps = _run(env, config, stepping)
    episode_id = config.episode_id(seed)
    agent_ids = [str(i) for i in range(len(env.road.vehicles))]
    rate = config.record_rate
    mc = config.maneuvers
    changes = lane_changes(rec.lane, rec.target, rec.lateral, rec.heading_error, mc)
    intervals = (
        changes
        + overtakings(rec.x, rec.lane, mc)
        + overspeeding(rec.speed, rate, mc)
        + weaving(changes, rate, mc)
    )
    env.close()
    return SimEpisode(
        episode_id=episode_id,
        seed=int(seed),
        config=config,
        tracks=_tracks(episode_id, agent_ids, rec, rate),
        labels=_labels(episode_id, agent_ids, env, rec),
        maneuvers=maneuvers_table(intervals, episode_id, agent_ids, rate),
        sim_steps=steps,
    )
