"""The whole Table V grid: train and evaluate every (policy, n, traffic) setting.

Each setting trains its own policy in its own traffic (as the paper does) and is evaluated there
over the preset's episodes, the same seeded scenes for every policy. Results are written under
``out_dir/<policy>-n<vehicles>-<traffic>/`` (``policy.json``, ``policy.pt``, ``episodes.parquet``)
and the combined table to ``out_dir/table_v.parquet``; a finished setting whose files exist is
loaded instead of retrained, so an interrupted grid resumes where it stopped.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import polars as pl

from stylepredict.nav.evaluate import EPISODE_SCHEMA, EvaluationResult, evaluate_policy, table_v
from stylepredict.nav.policy import POLICY_KINDS, SPEC_FILE, WEIGHTS_FILE, load_policy
from stylepredict.nav.settings import TRAFFIC_SETTINGS
from stylepredict.nav.train import train_policy


def run_table_v(
    out_dir: str | Path,
    *,
    preset: str = "quick",
    policies: Sequence[str] = POLICY_KINDS,
    vehicles: Sequence[int] = (20, 10),
    traffic: Sequence[str] = TRAFFIC_SETTINGS,
    seed: int = 0,
    eval_seed: int = 10_000,
    episodes: int | None = None,
    total_timesteps: int | None = None,
    device: str = "cpu",
    track: bool = True,
    torch_threads: int | None = 1,
    progress: Callable[[str], None] | None = None,
    engine: str = "vector",
) -> pl.DataFrame:
    """Train and evaluate every setting of the grid; return :func:`table_v` of the results.

    Args:
        out_dir: folder for the per-setting policies and episode tables.
        preset: ``quick`` or ``full``.
        policies: Q-network kinds.
        vehicles: values of n.
        traffic: traffic settings.
        seed: training seed (the same for every setting).
        eval_seed: first evaluation seed.
        episodes: evaluation episodes (default: the preset's).
        total_timesteps: override the preset's training steps.
        device: torch device.
        track: log every training and evaluation run to MLflow.
        torch_threads: ``torch.set_num_threads`` for training.
        progress: called with a one-line message before each setting.
        engine: simulator of training and evaluation, ``"vector"`` (default) or
            ``"highway-env"`` (:func:`stylepredict.nav.env.make_env`).

    Returns:
        The Table V frame (also written to ``out_dir/table_v.parquet``).

    Raises:
        NavConfigError: an option is out of range.
        TrackingError: MLflow cannot be reached (with ``track``).
    """
    root = Path(out_dir)
    results: list[EvaluationResult] = []
    for n in vehicles:
        for kind in policies:
            for setting in traffic:
                folder = root / f"{kind}-n{n}-{setting}"
                episodes_file = folder / "episodes.parquet"
                if progress is not None:
                    progress(f"{kind} n={n} {setting}")
                if episodes_file.is_file() and (folder / WEIGHTS_FILE).is_file():
                    frame = pl.read_parquet(episodes_file, schema=EPISODE_SCHEMA)
                    results.append(EvaluationResult(kind, setting, n, preset, frame))
                    continue
                if (folder / SPEC_FILE).is_file() and (folder / WEIGHTS_FILE).is_file():
                    policy = load_policy(folder, device)
                else:
                    policy = train_policy(
                        kind,
                        setting,
                        n,
                        preset,
                        seed,
                        out_dir=folder,
                        device=device,
                        total_timesteps=total_timesteps,
                        track=track,
                        torch_threads=torch_threads,
                        engine=engine,
                    ).policy
                results.append(
                    evaluate_policy(
                        policy,
                        episodes=episodes,
                        seed=eval_seed,
                        track=track,
                        out_dir=folder,
                        engine=engine,
                    )
                )
    table = table_v(results)
    root.mkdir(parents=True, exist_ok=True)
    table.write_parquet(root / "table_v.parquet")
    return table
