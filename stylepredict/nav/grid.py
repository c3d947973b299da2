"""The whole Table V grid: train and evaluate every (policy, n, traffic) setting.

Each setting trains its own policy in its own traffic (as the paper does) and is evaluated there
over the preset's episodes, the same seeded scenes for every policy; the uniformly random
policy is evaluated on the same scenes of each (n, traffic) as the table's chance reference
(``random-n<vehicles>-<traffic>/episodes.parquet``). Results are written under
``out_dir/<policy>-n<vehicles>-<traffic>/`` (``policy.json``, ``policy.pt``, ``episodes.parquet``)
and the combined table to ``out_dir/table_v.parquet``; a finished setting whose files exist is
loaded instead of retrained, so an interrupted grid resumes where it stopped. The settings that
shape every cell (preset, seeds, episodes, training steps, simulator) are written to
``out_dir/grid.json``; a grid started with other settings is refused, not resumed (before
2026-12-25 it was resumed, and a ``--preset full --seed 7`` run printed the rows of an earlier
``quick`` seed-0 run under the new preset's name).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import polars as pl

from stylepredict.nav.errors import NavConfigError
from stylepredict.nav.evaluate import EPISODE_SCHEMA, EvaluationResult, evaluate_policy, table_v
from stylepredict.nav.policy import POLICY_KINDS, SPEC_FILE, WEIGHTS_FILE, load_policy
from stylepredict.nav.presets import get_preset
from stylepredict.nav.settings import TRAFFIC_SETTINGS
from stylepredict.nav.train import train_policy

GRID_FILE = "grid.json"
ENGINES = ("vector", "highway-env")  # nav.env.make_env's


def grid_settings(
    preset: str,
    seed: int,
    eval_seed: int,
    episodes: int | None,
    total_timesteps: int | None,
    engine: str,
) -> dict[str, Any]:
    """The settings that shape every cell of a grid, checked and resolved (a default and its
    spelled-out value are one setting: ``episodes=None`` is the preset's ``eval_episodes``).

    Raises:
        NavConfigError: an unknown preset or engine, or a count below 1.
    """
    chosen = get_preset(preset)
    if engine not in ENGINES:
        raise NavConfigError(f"engine must be one of {ENGINES}, got {engine!r}")
    for name, value in (("episodes", episodes), ("total_timesteps", total_timesteps)):
        if value is not None and value < 1:
            raise NavConfigError(f"{name} must be >= 1, got {value}")
    return {
        "preset": preset,
        "seed": seed,
        "eval_seed": eval_seed,
        "episodes": int(episodes if episodes is not None else chosen.eval_episodes),
        "total_timesteps": int(
            total_timesteps if total_timesteps is not None else chosen.total_timesteps
        ),
        "engine": engine,
    }


def check_grid_settings(root: Path, settings: dict[str, Any], *, record: bool = True) -> None:
    """Refuse to resume a grid folder made with other settings; record them in a new one.

    Args:
        root: the grid's folder.
        settings: ``grid_settings``.
        record: write them to a folder that has none (False: only check, as ``tables`` does
            before its hours of Tables I–IV).

    Raises:
        NavConfigError: ``root`` is a file, holds a grid made with other settings, or setting
            folders of a grid whose settings were not recorded (made before they were).
    """
    if root.exists() and not root.is_dir():
        raise NavConfigError(f"{root}: a file is there; the grid is written to a folder")
    path = root / GRID_FILE
    if path.is_file():
        try:
            made = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise NavConfigError(f"{path}: cannot read the grid's settings: {exc}") from None
        differ = {k: (made.get(k), v) for k, v in settings.items() if made.get(k) != v}
        if differ:
            said = ", ".join(f"{k} {old!r} there, {new!r} now" for k, (old, new) in differ.items())
            raise NavConfigError(
                f"{root} holds a grid made with other settings ({said}): choose another "
                "folder for the grid, or remove this one to start again"
            )
        return
    if root.is_dir() and any((d / WEIGHTS_FILE).is_file() for d in root.iterdir() if d.is_dir()):
        raise NavConfigError(
            f"{root} holds trained settings but no {GRID_FILE} (a grid made before its settings "
            "were recorded): choose another folder for the grid, or remove this one to start "
            "again"
        )
    if record:
        root.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{GRID_FILE}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(settings, indent=1, sort_keys=True) + "\n")
        os.replace(tmp, path)  # a grid started beside this one never reads half a file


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
    unknown = [k for k in policies if k not in POLICY_KINDS]
    unknown += [t for t in traffic if t not in TRAFFIC_SETTINGS]
    if unknown:  # checked before any setting is trained
        raise NavConfigError(
            f"unknown Q-network kind or traffic setting {unknown[0]!r} (kinds: "
            f"{', '.join(POLICY_KINDS)}; traffic: {', '.join(TRAFFIC_SETTINGS)})"
        )
    check_grid_settings(
        root, grid_settings(preset, seed, eval_seed, episodes, total_timesteps, engine)
    )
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
        for setting in traffic:  # the chance reference: the uniformly random policy
            folder = root / f"random-n{n}-{setting}"
            episodes_file = folder / "episodes.parquet"
            if progress is not None:
                progress(f"random n={n} {setting}")
            if episodes_file.is_file():
                frame = pl.read_parquet(episodes_file, schema=EPISODE_SCHEMA)
                results.append(EvaluationResult("random", setting, n, preset, frame))
                continue
            results.append(
                evaluate_policy(
                    "random",
                    traffic=setting,
                    vehicles=n,
                    episodes=episodes,
                    preset=preset,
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
