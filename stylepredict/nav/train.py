"""Train a behaviour-guided ego policy with stable-baselines3's DQN (MLP or GCN Q-network).

The algorithm is SB3's ``DQN``; only the features extractor is ours
(:mod:`stylepredict.nav.networks`). A training run logs to MLflow (when ``track`` is on): the
preset and setting as params, the reward curve (``train/episode_return`` and
``train/episode_length`` at each finished episode, stepped by environment steps), the training
time, and the final policy folder (``policy.json`` + ``policy.pt``, see
:mod:`stylepredict.nav.policy`) as the ``policy`` artifact.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from stylepredict.nav.errors import NavConfigError
from stylepredict.nav.policy import NavPolicy, PolicySpec
from stylepredict.nav.presets import NavPreset, get_preset
from stylepredict.nav.settings import (
    DEFAULT_AGGRESSIVE_SHARE,
    DEFAULT_OBSERVED_VEHICLES,
    EnvSettings,
)
from stylepredict.tracking import RunLogger, start_run

NAV_EXPERIMENT = "stylepredict-nav"  # MLflow experiment of navigation runs

DEFAULT_HIDDEN = {"mlp": 128, "gcn": 64}


@dataclass
class TrainResult:
    """Outcome of :func:`train_policy`.

    Attributes:
        policy: the trained policy.
        path: folder the policy was saved to.
        episode_returns: return of every finished training episode, in order.
        episode_lengths: length (steps) of every finished training episode.
        seconds: wall time of ``learn``.
        timesteps: environment steps trained.
        run_id: MLflow run id (None when not tracked).
    """

    policy: NavPolicy
    path: Path
    episode_returns: list[float] = field(default_factory=list)
    episode_lengths: list[int] = field(default_factory=list)
    seconds: float = 0.0
    timesteps: int = 0
    run_id: str | None = None


def env_settings_for(
    preset: NavPreset,
    traffic: str,
    vehicles: int,
    *,
    observed_vehicles: int = DEFAULT_OBSERVED_VEHICLES,
    aggressive_share: float = DEFAULT_AGGRESSIVE_SHARE,
) -> EnvSettings:
    """Return the validated :class:`EnvSettings` of a preset and a traffic setting.

    Raises:
        NavConfigError: a value is out of range.
    """
    return EnvSettings(
        traffic=traffic,
        vehicles=vehicles,
        simulation_frequency=preset.simulation_frequency,
        policy_frequency=preset.policy_frequency,
        duration=preset.duration,
        observed_vehicles=observed_vehicles,
        aggressive_share=aggressive_share,
    ).validate()


def resolve_device(device: str) -> Any:
    """Return the ``torch.device`` for ``device`` (``auto``: CUDA when available, else CPU).

    Raises:
        NavConfigError: the name is not a torch device, or names CUDA where none is available.
    """
    import torch

    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        chosen = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise NavConfigError(f"bad device {device!r}: {exc}") from None
    if chosen.type == "cuda" and not torch.cuda.is_available():
        raise NavConfigError(f"device {device!r} requested but CUDA is not available here")
    return chosen


def _make_callback(
    logger: RunLogger | None,
    result: TrainResult,
    log_every: int,
    progress: Callable[[int, int], None] | None = None,
    total: int = 0,
) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    class _EpisodeCurve(BaseCallback):
        """Collect Monitor's per-episode return/length and stream them to MLflow."""

        def __init__(self) -> None:
            super().__init__()
            self._pending: list[tuple[int, float, int]] = []

        def _flush(self) -> None:
            if logger is not None:
                for step, ret, length in self._pending:
                    logger.metrics(
                        {"train/episode_return": ret, "train/episode_length": float(length)},
                        step=step,
                    )
            self._pending.clear()

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                episode = info.get("episode")
                if episode is not None:
                    ret, length = float(episode["r"]), int(episode["l"])
                    result.episode_returns.append(ret)
                    result.episode_lengths.append(length)
                    self._pending.append((self.num_timesteps, ret, length))
            if len(self._pending) >= log_every:
                self._flush()
            if progress is not None:
                progress(int(self.num_timesteps), total)
            return True

        def _on_training_end(self) -> None:
            self._flush()

    return _EpisodeCurve()


def train_policy(
    policy: str = "mlp",
    traffic: str = "default",
    vehicles: int = 20,
    preset: str | NavPreset = "quick",
    seed: int = 0,
    *,
    out_dir: str | Path | None = None,
    device: str = "cpu",
    total_timesteps: int | None = None,
    observed_vehicles: int = DEFAULT_OBSERVED_VEHICLES,
    aggressive_share: float = DEFAULT_AGGRESSIVE_SHARE,
    hidden: int | None = None,
    net_arch: tuple[int, ...] = (64,),
    radius: float = 20.0,
    gcn_layers: int = 2,
    track: bool = True,
    experiment: str = NAV_EXPERIMENT,
    torch_threads: int | None = None,
    log_every: int = 10,
    progress: Callable[[int, int], None] | None = None,
    engine: str = "vector",
) -> TrainResult:
    """Train a DQN ego policy in one traffic setting and save it.

    Args:
        policy: Q-network architecture, ``mlp`` or ``gcn``.
        traffic: ``default``, ``conservative`` or ``aggressive`` (mixed).
        vehicles: number of other vehicles n (the paper: 10 or 20).
        preset: ``quick`` or ``full`` (or a :class:`NavPreset`).
        seed: seed of the environment, exploration and network initialisation.
        out_dir: folder for ``policy.json``/``policy.pt`` (default: a new temporary folder).
        device: torch device (``cpu``, ``cuda``, ``auto``...).
        total_timesteps: override the preset's training steps.
        observed_vehicles: V, rows of the observation (ego included).
        aggressive_share: share of aggressive drivers in the ``aggressive`` setting.
        hidden: extractor width (default 128 for the MLP, 64 per vehicle for the GCN).
        net_arch: hidden layers of the Q head above the extractor.
        radius: GCN graph radius [m].
        gcn_layers: number of graph convolutions.
        track: log params, the reward curve and the policy to MLflow.
        experiment: MLflow experiment name.
        torch_threads: if given, ``torch.set_num_threads`` (process-wide) before training.
        log_every: episodes buffered between MLflow metric writes.
        progress: called as ``progress(timesteps_done, total_timesteps)`` after every
            environment step (for a progress bar).
        engine: ``"vector"`` (default, :class:`stylepredict.nav.vector_env.VectorNavEnv`) or
            ``"highway-env"``: the simulator the policy is trained on
            (:func:`stylepredict.nav.env.make_env`).

    Returns:
        The :class:`TrainResult`.

    Raises:
        NavConfigError: an option is out of range.
        TrackingError: MLflow cannot be reached (with ``track``).
    """
    import torch
    from stable_baselines3 import DQN

    from stylepredict.nav.env import make_env

    chosen = get_preset(preset) if isinstance(preset, str) else preset
    if total_timesteps is not None:
        if total_timesteps < 1:
            raise NavConfigError(f"total_timesteps must be >= 1, got {total_timesteps}")
        chosen = replace(chosen, total_timesteps=int(total_timesteps))
    settings = env_settings_for(
        chosen,
        traffic,
        vehicles,
        observed_vehicles=observed_vehicles,
        aggressive_share=aggressive_share,
    )
    spec = PolicySpec(
        policy=policy,
        observed_vehicles=observed_vehicles,
        hidden=hidden if hidden is not None else DEFAULT_HIDDEN.get(policy, 64),
        net_arch=tuple(net_arch),
        radius=radius,
        gcn_layers=gcn_layers,
        train={
            "traffic": traffic,
            "vehicles": vehicles,
            "preset": chosen.name,
            "seed": seed,
            "total_timesteps": chosen.total_timesteps,
            "aggressive_share": aggressive_share,
            "simulation_frequency": chosen.simulation_frequency,
            "policy_frequency": chosen.policy_frequency,
            "duration": chosen.duration,
            "engine": engine,
        },
    ).validate()
    torch_device = resolve_device(device)
    if torch_threads is not None:
        torch.set_num_threads(int(torch_threads))
    folder = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix="nav-policy-"))

    run_name = f"train-{policy}-{traffic}-n{vehicles}-{chosen.name}-s{seed}"
    with start_run(experiment, run_name, enabled=track) as logger:
        result = TrainResult(policy=None, path=folder)  # type: ignore[arg-type]
        if logger is not None:
            result.run_id = logger.run_id
            logger.tags({"stylepredict.area": "nav", "stylepredict.stage": "train"})
            logger.params(
                {
                    "policy": policy,
                    "traffic": traffic,
                    "vehicles": vehicles,
                    "seed": seed,
                    "device": str(torch_device),
                    "observed_vehicles": observed_vehicles,
                    "aggressive_share": aggressive_share,
                    "hidden": spec.hidden,
                    "net_arch": list(spec.net_arch),
                    "radius": radius,
                    "gcn_layers": gcn_layers,
                    "engine": engine,
                    **chosen.as_params(),
                }
            )
        env = make_env(settings, engine=engine)
        model = DQN(
            "MlpPolicy",
            env,
            learning_rate=chosen.learning_rate,
            buffer_size=chosen.buffer_size,
            learning_starts=chosen.learning_starts,
            batch_size=chosen.batch_size,
            gamma=chosen.gamma,
            train_freq=chosen.train_freq,
            gradient_steps=chosen.gradient_steps,
            target_update_interval=chosen.target_update_interval,
            exploration_fraction=chosen.exploration_fraction,
            exploration_final_eps=chosen.exploration_final_eps,
            policy_kwargs=spec.policy_kwargs(),
            seed=seed,
            device=torch_device,
            verbose=0,
        )
        start = time.perf_counter()
        model.learn(
            total_timesteps=chosen.total_timesteps,
            callback=_make_callback(
                logger, result, log_every, progress, int(chosen.total_timesteps)
            ),
        )
        result.seconds = time.perf_counter() - start
        result.timesteps = int(model.num_timesteps)
        env.close()
        model.policy.set_training_mode(False)
        result.policy = NavPolicy(spec, model.policy)
        result.policy.save(folder)
        if logger is not None:
            logger.metrics(
                {
                    "train/seconds": result.seconds,
                    "train/steps_per_second": result.timesteps / max(result.seconds, 1e-9),
                    "train/episodes": float(len(result.episode_returns)),
                }
            )
            logger.folder(folder, "policy")
    return result
