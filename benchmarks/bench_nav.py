"""Navigation speed: env decisions per second, and Q-network cost, against references run alike.

Measured in the same run, n = 20 other vehicles, 4 lanes, seeded random actions:

1. reference: highway-env's stock ``highway-v0`` (stock ``Road``) at its stock 15 Hz simulation,
   1 Hz policy — what the ``full`` preset runs, but on highway-env's own road;
2. ours, ``full`` env (15 Hz) on ``FastRoad`` — same dynamics, bit-identical;
3. ours, ``quick`` env (5 Hz) on ``FastRoad`` — a third of the integration steps per decision.

Then the Q-networks: one DQN training update (forward + backward, batch 32, online and target
forward) of the GCN extractor net vs the MLP one, on CPU with one thread.

Run: ``.venv/bin/pytest -m benchmark -s -p no:cacheprovider benchmarks/bench_nav.py``
or ``.venv/bin/python benchmarks/bench_nav.py [seconds_per_variant]``.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import pytest

SECONDS = 8.0


def _decisions_per_second(env: object, seconds: float) -> float:
    rng = np.random.default_rng(0)
    env.reset(seed=0)  # type: ignore[attr-defined]
    steps, episode = 0, 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, terminated, truncated, _ = env.step(int(rng.integers(5)))  # type: ignore[attr-defined]
        steps += 1
        if terminated or truncated:
            episode += 1
            env.reset(seed=episode)  # type: ignore[attr-defined]
    return steps / (time.perf_counter() - start)


def _update_seconds(policy: str, repeats: int = 200) -> float:
    import torch

    from stylepredict.nav.policy import PolicySpec, build_q_policy
    from stylepredict.nav.train import DEFAULT_HIDDEN

    torch.manual_seed(0)
    spec = PolicySpec(policy=policy, observed_vehicles=10, hidden=DEFAULT_HIDDEN[policy])
    q = build_q_policy(spec)
    q.set_training_mode(True)
    optimizer = torch.optim.Adam(q.q_net.parameters(), lr=5e-4)
    obs = torch.rand(32, 10, 5) * 2 - 1
    obs[..., 0] = 1.0
    actions = torch.randint(0, 5, (32, 1))
    start = time.perf_counter()
    for _ in range(repeats):
        with torch.no_grad():
            target = q.q_net_target(obs).max(dim=1).values
        current = q.q_net(obs).gather(1, actions).squeeze(1)
        loss = torch.nn.functional.smooth_l1_loss(current, target)
        optimizer.zero_grad()
        loss.backward()  # type: ignore[no-untyped-call]
        optimizer.step()
    return (time.perf_counter() - start) / repeats


def run(seconds: float = SECONDS) -> dict[str, float]:
    """Measure the variants; print and return the figures."""
    import torch
    from highway_env.envs.highway_env import HighwayEnv

    from stylepredict.nav.env import make_env
    from stylepredict.nav.presets import PRESETS
    from stylepredict.nav.settings import EnvSettings

    torch.set_num_threads(1)
    full = EnvSettings(traffic="default", vehicles=20, simulation_frequency=15, duration=40)
    quick = EnvSettings(
        traffic="default",
        vehicles=20,
        simulation_frequency=PRESETS["quick"].simulation_frequency,
        duration=PRESETS["quick"].duration,
    )
    stock = _decisions_per_second(HighwayEnv(config=full.highway_config()), seconds)
    ours_full = _decisions_per_second(make_env(full), seconds)
    ours_quick = _decisions_per_second(make_env(quick), seconds)
    mixed = _decisions_per_second(
        make_env(EnvSettings(**{**full.__dict__, "traffic": "aggressive"})), seconds
    )
    mlp = _update_seconds("mlp")
    gcn = _update_seconds("gcn")
    figures = {
        "stock_15hz_dps": stock,
        "ours_15hz_dps": ours_full,
        "ours_quick_5hz_dps": ours_quick,
        "ours_mixed_15hz_dps": mixed,
        "ratio_full": ours_full / stock,
        "ratio_quick": ours_quick / stock,
        "mlp_update_ms": mlp * 1e3,
        "gcn_update_ms": gcn * 1e3,
        "gcn_over_mlp": gcn / mlp,
    }
    print(
        f"\nnav env n=20 L=4, random actions, {seconds:g} s per variant, decisions/s (1 Hz)\n"
        f"  stock highway-v0, Road, 15 Hz:      {stock:7.1f}\n"
        f"  ours default, FastRoad, 15 Hz:      {ours_full:7.1f}  ({ours_full / stock:.2f}x)\n"
        f"  ours default, FastRoad, 5 Hz quick: {ours_quick:7.1f}  ({ours_quick / stock:.2f}x)\n"
        f"  ours mixed aggressive, 15 Hz:       {mixed:7.1f}  ({mixed / stock:.2f}x)\n"
        f"DQN update, batch 32, 1 thread: MLP {mlp * 1e3:.2f} ms, GCN {gcn * 1e3:.2f} ms "
        f"({gcn / mlp:.2f}x)"
    )
    return figures


@pytest.mark.benchmark
def test_bench_nav() -> None:
    figures = run()
    assert figures["ratio_full"] > 0  # the figures are the result


if __name__ == "__main__":
    run(float(sys.argv[1]) if len(sys.argv) > 1 else SECONDS)
