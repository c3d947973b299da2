"""Training and evaluation presets of the navigation area (``quick`` and ``full``).

``quick`` is sized for CI and smoke runs on a busy 2-core machine: a 5 Hz simulation (instead of
highway-env's 15 Hz), 20 s episodes and 8 000 DQN steps — the fewest with which learning showed
clearly here (3 000 and 4 000 steps did not beat the random policy reliably; 8 000 did by ~34 %
on return at n = 10, docs/NAVIGATION.md), a few minutes on a quiet 2-core machine.
``full`` is the paper-sized run: highway-env's stock 15 Hz simulation, 40 s episodes, 20 000 DQN
steps per policy (highway-env's own DQN example uses 2·10⁴) and 100 evaluation episodes per
setting. The DQN hyper-parameters follow highway-env's published DQN example for highway-v0
(lr 5e-4, buffer 15 000, 200 learning starts, batch 32, γ = 0.8, target update every 50 steps,
ε decaying over the first 10 % of training, SB3's default).
Measured durations are in docs/NAVIGATION.md.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from stylepredict.nav.errors import NavConfigError


@dataclass(frozen=True)
class NavPreset:
    """Sizes of one training + evaluation run.

    Attributes:
        name: preset name.
        total_timesteps: DQN environment steps (ego decisions) for training.
        simulation_frequency: simulation steps per second [Hz].
        policy_frequency: ego decisions per second [Hz].
        duration: episode length [s].
        eval_episodes: evaluation episodes per setting.
        learning_rate: Adam learning rate.
        buffer_size: replay buffer size.
        learning_starts: steps of random play before learning.
        batch_size: minibatch size.
        gamma: discount factor.
        train_freq: environment steps between gradient updates.
        gradient_steps: gradient updates per update.
        target_update_interval: steps between target-network copies.
        exploration_fraction: share of training over which ε decays.
        exploration_final_eps: final ε.
    """

    name: str
    total_timesteps: int
    simulation_frequency: int
    policy_frequency: int
    duration: float
    eval_episodes: int
    learning_rate: float = 5e-4
    buffer_size: int = 15_000
    learning_starts: int = 200
    batch_size: int = 32
    gamma: float = 0.8
    train_freq: int = 1
    gradient_steps: int = 1
    target_update_interval: int = 50
    exploration_fraction: float = 0.1
    exploration_final_eps: float = 0.05

    def as_params(self) -> dict[str, Any]:
        """Return the preset as a flat dict (for MLflow params)."""
        return {f"preset.{k}": v for k, v in asdict(self).items()}


PRESETS: dict[str, NavPreset] = {
    "quick": NavPreset(
        name="quick",
        total_timesteps=8_000,
        simulation_frequency=5,
        policy_frequency=1,
        duration=20.0,
        eval_episodes=10,
    ),
    "full": NavPreset(
        name="full",
        total_timesteps=20_000,
        simulation_frequency=15,
        policy_frequency=1,
        duration=40.0,
        eval_episodes=100,
    ),
}


def get_preset(name: str) -> NavPreset:
    """Return the preset called ``name``.

    Raises:
        NavConfigError: no such preset.
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise NavConfigError(f"preset must be one of {tuple(PRESETS)}, got {name!r}") from None
