"""Step highway-env and the vector simulator side by side; run alone to compare in a subprocess.

``python -m tests.sim.vector_reference`` prints, as JSON, for each case of ``CASES``: the largest
position difference [m] at any integration step, the number of steps, the crashes. The test runs
it with numpy's AVX-512 kernels and OpenBLAS's SIMD kernels switched off (``SAME_ARITHMETIC``),
where numpy's scalar functions are libm's, as the kernels' are.
"""

from __future__ import annotations

import json
import sys
import warnings

import numpy as np

from stylepredict.sim.drivers import make_traffic_env
from stylepredict.sim.recorder import ScenarioConfig
from stylepredict.sim.vector import spawn_traffic
from stylepredict.sim.vector_kernels import act_all, step_all

SAME_ARITHMETIC = {
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "OPENBLAS_CORETYPE": "Prescott",
}

CASES: list[tuple[ScenarioConfig, int]] = [
    (ScenarioConfig(vehicles=20, lanes=4, aggressive_share=0.3, duration=12.0), 0),
    (ScenarioConfig(vehicles=10, lanes=2, aggressive_share=1.0, duration=12.0), 2),
    (ScenarioConfig(vehicles=8, lanes=5, aggressive_share=0.0, duration=12.0), 3),
    # 6x highway-env's spawn density: collisions, impacts and crashed vehicles' braking
    (
        ScenarioConfig(
            vehicles=12, lanes=2, aggressive_share=0.8, duration=12.0, vehicles_density=6.0
        ),
        0,
    ),
]


def compare(config: ScenarioConfig, seed: int) -> dict[str, float]:
    """Step highway-env's stock ``Road`` and the vector kernels; compare after every step.

    Returns:
        ``max_diff_m`` (positions), ``max_speed_diff``, ``max_heading_diff``, ``steps``,
        ``crashed`` (highway-env's count), ``crashed_vector`` and ``same_lanes`` (0/1).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = make_traffic_env(
            config.vehicles,
            config.lanes,
            config.aggressive_share,
            seed,
            config.duration,
            vehicles_density=config.vehicles_density,
            fast_road=False,
        )
    vehicles = env.road.vehicles
    t = spawn_traffic(config, seed)
    dt = 1.0 / config.simulation_frequency
    steps = round(config.duration * config.simulation_frequency)
    max_diff = max_speed = max_heading = 0.0
    same_lanes = True
    for _ in range(steps):
        env.road.act()
        env.road.step(dt)
        act_all(
            t.x, t.y, t.speed, t.heading, t.lane_index, t.target_lane, t.target_speed, t.timer,
            t.crashed, t.steering, t.acceleration, t.kind, t.params, t.lane_y, t.lane_length,
            t.speed_limit,
        )  # fmt: skip
        step_all(
            t.x, t.y, t.speed, t.heading, t.lane_index, t.timer, t.crashed, t.has_impact,
            t.impact, t.steering, t.acceleration, t.kind, t.lane_y, t.lane_length, dt,
        )  # fmt: skip
        ref = np.array([v.position for v in vehicles])
        max_diff = max(max_diff, float(np.abs(ref - np.stack([t.x, t.y], 1)).max()))
        max_speed = max(
            max_speed, float(np.abs(np.array([v.speed for v in vehicles]) - t.speed).max())
        )
        max_heading = max(
            max_heading, float(np.abs(np.array([v.heading for v in vehicles]) - t.heading).max())
        )
        same_lanes &= [v.lane_index[2] for v in vehicles] == t.lane_index.tolist()
        same_lanes &= [v.target_lane_index[2] for v in vehicles] == t.target_lane.tolist()
    env.close()
    return {
        "max_diff_m": max_diff,
        "max_speed_diff": max_speed,
        "max_heading_diff": max_heading,
        "steps": float(steps),
        "crashed": float(sum(bool(v.crashed) for v in vehicles)),
        "crashed_vector": float(t.crashed.sum()),
        "same_lanes": float(same_lanes),
    }


NAV_CASES: list[tuple[str, int, int]] = [  # (traffic, vehicles, seed)
    ("default", 20, 0),  # the ego crashes after 15 decisions
    ("conservative", 20, 2),
    ("aggressive", 20, 3),
]
NAV_DECISIONS = 16  # [s] at highway-v0's 1 Hz policy


def compare_nav(
    traffic: str, vehicles: int, seed: int, decisions: int = NAV_DECISIONS
) -> dict[str, float]:
    """Play the same seeded random actions in highway-env's and the vector navigation env.

    Returns:
        ``max_obs_diff``, ``max_reward_diff``, ``max_ego_diff_m``, ``decisions`` played,
        ``same_ends`` (terminated/truncated equal at every decision, 0/1), ``crashed``.
    """
    from stylepredict.nav.env import EnvSettings, make_env

    settings = EnvSettings(traffic=traffic, vehicles=vehicles)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = make_env(settings)
        ours = make_env(settings, engine="vector")
        obs_ref, _ = ref.reset(seed=seed)
        obs_ours, _ = ours.reset(seed=seed)
        rng = np.random.default_rng(seed)
        max_obs = float(np.abs(obs_ref - obs_ours).max())
        max_reward = max_ego = 0.0
        same_ends = True
        played = 0
        crashed = False
        for _ in range(decisions):
            action = int(rng.integers(5))
            obs_ref, r_ref, term_ref, trunc_ref, _ = ref.step(action)
            obs_ours, r_ours, term_ours, trunc_ours, _ = ours.step(action)
            played += 1
            max_obs = max(max_obs, float(np.abs(obs_ref - obs_ours).max()))
            max_reward = max(max_reward, abs(float(r_ref) - float(r_ours)))
            ego = ref.unwrapped.vehicle
            max_ego = max(max_ego, float(np.abs(ego.position - ours.vehicle.position).max()))
            same_ends &= (bool(term_ref), bool(trunc_ref)) == (term_ours, trunc_ours)
            crashed = bool(ego.crashed)
            if term_ref or trunc_ref:
                break
        ref.close()
    return {
        "max_obs_diff": max_obs,
        "max_reward_diff": max_reward,
        "max_ego_diff_m": max_ego,
        "decisions": float(played),
        "same_ends": float(same_ends),
        "crashed": float(crashed),
    }


def main() -> None:
    """Print the comparisons (traffic, then navigation) as one JSON object."""
    json.dump(
        {
            "traffic": [compare(config, seed) for config, seed in CASES],
            "nav": [compare_nav(*case) for case in NAV_CASES],
        },
        sys.stdout,
    )


if __name__ == "__main__":
    main()
