"""Evaluate navigation policies and lay the results out as the paper's Table V.

Per episode (seeded ``seed + k`` for episode k, so every policy meets the same scenes) the ego's
metrics are measured after every policy step (``env.step``):

- ``avg_speed`` [m/s]: mean of the ego's speed over the episode's steps;
- ``lane_changes``: number of steps after which the ego's lane index differs from the one before
  (the lane its centre is in, so a change counts once it is made, not when it is asked for; an
  aborted request does not count);
- ``collided``: the episode ended by a crash of the ego;
- ``distance`` [m]: the ego's longitudinal displacement (the road is straight along x);
- ``return``: sum of highway-v0's stock reward.

A setting's row in Table V is the mean over its episodes (lane changes per episode, collision
rate); its mean speed, lane changes and return each carry a 95 % percentile bootstrap interval
over the episodes (``avg_speed_ci_low`` / ``_high``, ``lane_changes_ci_low`` / ``_high``,
``return_ci_low`` / ``_high``; ``evaluation.stats.mean_ci``, 1000 resamples, seed 0), for the
trained policies and for the random policy, their chance reference: whether the paper's
number lies inside ours, and whether MLP and GCN differ, can be read off the table. The paper's own
numbers (SPEC §11) sit beside ours in :func:`table_v`.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stylepredict.evaluation.stats import mean_ci
from stylepredict.nav.env import ego_lane, ego_state, make_env
from stylepredict.nav.errors import NavConfigError
from stylepredict.nav.policy import N_ACTIONS, NavPolicy, load_policy
from stylepredict.nav.presets import NavPreset, get_preset
from stylepredict.nav.settings import DEFAULT_AGGRESSIVE_SHARE, TRAFFIC_SETTINGS
from stylepredict.tracking import start_run

NAV_EXPERIMENT = "stylepredict-nav"  # MLflow experiment of navigation runs

#: The paper's Table V: (policy, n, traffic) -> (average speed [m/s], lane changes).
PAPER_TABLE_V: dict[tuple[str, int, str], tuple[float, float]] = {
    ("mlp", 20, "default"): (22.65, 4.1),
    ("mlp", 20, "conservative"): (19.7, 2.9),
    ("mlp", 20, "aggressive"): (28.8, 2.6),
    ("gcn", 20, "default"): (22.26, 0.82),
    ("gcn", 20, "conservative"): (18.9, 2.33),
    ("gcn", 20, "aggressive"): (29.0, 1.4),
    ("mlp", 10, "default"): (23.75, 6.25),
    ("mlp", 10, "conservative"): (21.4, 3.5),
    ("mlp", 10, "aggressive"): (29.16, 2.06),
    ("gcn", 10, "default"): (23.6, 0.35),
    ("gcn", 10, "conservative"): (20.6, 1.6),
    ("gcn", 10, "aggressive"): (28.9, 1.3),
}

EPISODE_SCHEMA: dict[str, Any] = {
    "episode": pl.Int32,
    "seed": pl.Int64,
    "steps": pl.Int32,
    "return": pl.Float64,
    "avg_speed": pl.Float64,
    "lane_changes": pl.Int32,
    "collided": pl.Boolean,
    "distance": pl.Float64,
}

TABLE_V_SCHEMA: dict[str, Any] = {
    "policy": pl.Utf8,
    "vehicles": pl.Int32,
    "traffic": pl.Utf8,
    "episodes": pl.Int32,
    "avg_speed": pl.Float64,
    "avg_speed_ci_low": pl.Float64,
    "avg_speed_ci_high": pl.Float64,
    "avg_speed_paper": pl.Float64,
    "lane_changes": pl.Float64,
    "lane_changes_ci_low": pl.Float64,
    "lane_changes_ci_high": pl.Float64,
    "lane_changes_paper": pl.Float64,
    "collision_rate": pl.Float64,
    "distance": pl.Float64,
    "mean_return": pl.Float64,
    "return_ci_low": pl.Float64,
    "return_ci_high": pl.Float64,
}


@dataclass
class EvaluationResult:
    """Outcome of :func:`evaluate_policy` in one setting.

    Attributes:
        policy: ``mlp``, ``gcn`` or ``random``.
        traffic: the traffic setting evaluated in.
        vehicles: number of other vehicles n.
        preset: the preset name (frequencies, duration).
        episodes: one row per episode (:data:`EPISODE_SCHEMA`).
        run_id: MLflow run id (None when not tracked).
    """

    policy: str
    traffic: str
    vehicles: int
    preset: str
    episodes: pl.DataFrame
    run_id: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, float]:
        """Return the setting's means: speed, lane changes, collision rate, distance, return,
        and the 95 % bootstrap intervals of the mean speed, lane changes and return over the
        episodes."""
        frame = self.episodes
        low, high = mean_ci(frame["return"].to_numpy())
        speed_low, speed_high = mean_ci(frame["avg_speed"].to_numpy())
        lc_low, lc_high = mean_ci(frame["lane_changes"].cast(pl.Float64).to_numpy())
        return {
            "episodes": float(frame.height),
            "avg_speed": float(frame["avg_speed"].mean()),  # type: ignore[arg-type]
            "avg_speed_ci_low": speed_low,
            "avg_speed_ci_high": speed_high,
            "lane_changes": float(frame["lane_changes"].mean()),  # type: ignore[arg-type]
            "lane_changes_ci_low": lc_low,
            "lane_changes_ci_high": lc_high,
            "collision_rate": float(frame["collided"].cast(pl.Float64).mean()),  # type: ignore[arg-type]
            "distance": float(frame["distance"].mean()),  # type: ignore[arg-type]
            "mean_return": float(frame["return"].mean()),  # type: ignore[arg-type]
            "return_ci_low": low,
            "return_ci_high": high,
        }


def run_episode(env: Any, act: Any, seed: int) -> tuple[int, float, float, int, bool, float]:
    """Play one episode with ``act(observation) -> action`` from ``env.reset(seed=seed)``.

    Args:
        env: a navigation env (:func:`stylepredict.nav.env.make_env`).
        act: callable mapping one observation to an action index.
        seed: the reset seed.

    Returns:
        ``(steps, return, avg_speed, lane_changes, collided, distance)``.
    """
    obs, _ = env.reset(seed=seed)
    _, x_start, _ = ego_state(env)
    lane = ego_lane(env)
    speeds: list[float] = []
    total, lane_changes, steps = 0.0, 0, 0
    done = False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(int(act(obs)))
        total += float(reward)
        steps += 1
        speed, _, _ = ego_state(env)
        speeds.append(speed)
        new_lane = ego_lane(env)
        if new_lane != lane:
            lane_changes += 1
            lane = new_lane
        done = bool(terminated or truncated)
    _, x_end, crashed = ego_state(env)
    return steps, total, float(np.mean(speeds)), lane_changes, crashed, x_end - x_start


def evaluate_policy(
    policy: NavPolicy | str | Path,
    traffic: str | None = None,
    vehicles: int | None = None,
    *,
    episodes: int | None = None,
    preset: str | NavPreset | None = None,
    seed: int = 10_000,
    aggressive_share: float = DEFAULT_AGGRESSIVE_SHARE,
    device: str = "cpu",
    track: bool = True,
    experiment: str = NAV_EXPERIMENT,
    out_dir: str | Path | None = None,
    engine: str | None = None,
) -> EvaluationResult:
    """Evaluate a policy (or the uniformly random policy) over seeded episodes of one setting.

    Args:
        policy: a :class:`NavPolicy`, a saved policy folder, or ``"random"``.
        traffic: traffic setting (default: the one the policy was trained in).
        vehicles: number of other vehicles n (default: the policy's training n).
        episodes: episodes to play (default: the preset's ``eval_episodes``).
        preset: preset giving simulation frequency and duration (default: the policy's).
        seed: episode k is reset with ``seed + k``; the random policy's actions use ``seed``.
        aggressive_share: share of aggressive drivers in the ``aggressive`` setting.
        device: torch device for a policy loaded from a folder.
        track: log params, the summary metrics and the episode table to MLflow.
        experiment: MLflow experiment name.
        out_dir: if given, ``episodes.parquet`` is written there.
        engine: ``"vector"`` or ``"highway-env"`` (:func:`stylepredict.nav.env.make_env`);
            default: the engine the policy was trained on, ``"vector"`` for the random policy
            and for policies saved without one.

    Returns:
        The :class:`EvaluationResult`.

    Raises:
        NavConfigError: an option is missing or out of range.
        PolicyFileError: a policy folder cannot be loaded.
        TrackingError: MLflow cannot be reached (with ``track``).
    """
    from stylepredict.nav.train import env_settings_for, resolve_device

    if isinstance(policy, str) and policy == "random":
        nav_policy: NavPolicy | None = None
        name = "random"
        trained: dict[str, Any] = {}
        observed = None
    else:
        nav_policy = (
            policy if isinstance(policy, NavPolicy) else load_policy(policy, resolve_device(device))
        )
        name = nav_policy.spec.policy
        trained = nav_policy.spec.train
        observed = nav_policy.spec.observed_vehicles
    traffic = traffic if traffic is not None else trained.get("traffic")
    vehicles = vehicles if vehicles is not None else trained.get("vehicles")
    if traffic is None or vehicles is None:
        raise NavConfigError("traffic and vehicles are required for the random policy")
    if traffic not in TRAFFIC_SETTINGS:
        raise NavConfigError(f"traffic must be one of {TRAFFIC_SETTINGS}, got {traffic!r}")
    chosen = preset if preset is not None else trained.get("preset", "quick")
    chosen_preset = get_preset(chosen) if isinstance(chosen, str) else chosen
    if episodes is not None:
        if episodes < 1:
            raise NavConfigError(f"episodes must be >= 1, got {episodes}")
        chosen_preset = replace(chosen_preset, eval_episodes=int(episodes))
    settings = env_settings_for(
        chosen_preset,
        traffic,
        int(vehicles),
        aggressive_share=aggressive_share,
        **({"observed_vehicles": observed} if observed is not None else {}),
    )

    chosen_engine = engine if engine is not None else str(trained.get("engine", "vector"))
    env = make_env(settings, engine=chosen_engine)
    rng = np.random.default_rng(seed)
    act = nav_policy.act if nav_policy is not None else (lambda _obs: int(rng.integers(N_ACTIONS)))
    rows = []
    for k in range(chosen_preset.eval_episodes):
        steps, ret, speed, changes, crashed, distance = run_episode(env, act, seed + k)
        rows.append((k, seed + k, steps, ret, speed, changes, crashed, distance))
    env.close()
    frame = pl.DataFrame(rows, schema=EPISODE_SCHEMA, orient="row")
    result = EvaluationResult(name, traffic, int(vehicles), chosen_preset.name, frame)
    if out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        frame.write_parquet(Path(out_dir) / "episodes.parquet")

    run_name = f"eval-{name}-{traffic}-n{vehicles}-{chosen_preset.name}"
    with start_run(experiment, run_name, enabled=track) as logger:
        if logger is not None:
            result.run_id = logger.run_id
            logger.tags({"stylepredict.area": "nav", "stylepredict.stage": "evaluate"})
            logger.params(
                {
                    "policy": name,
                    "traffic": traffic,
                    "vehicles": vehicles,
                    "seed": seed,
                    "aggressive_share": aggressive_share,
                    "trained_on": str(trained) if trained else "none",
                    "engine": chosen_engine,
                    **_evaluation_params(chosen_preset, trained),
                }
            )
            logger.metrics({f"eval/{k}": v for k, v in result.summary().items()})
            with tempfile.TemporaryDirectory() as tmp:
                frame.write_parquet(Path(tmp) / "episodes.parquet")
                logger.folder(tmp, "evaluation")
    return result


def _evaluation_params(preset: Any, trained: dict[str, Any]) -> dict[str, Any]:
    """The preset's params of an evaluation run, its training steps those the policy was
    trained with (``--timesteps`` overrides the preset's; the random policy has none)."""
    params = dict(preset.as_params())
    params["preset.total_timesteps"] = trained.get("total_timesteps", "none")
    return dict(params)


def table_v(results: Iterable[EvaluationResult] | pl.DataFrame) -> pl.DataFrame:
    """Lay evaluation results out as the paper's Table V, the paper's numbers beside ours.

    Args:
        results: :class:`EvaluationResult` objects, or a frame that already has
            :data:`TABLE_V_SCHEMA`'s measured columns (``policy``, ``vehicles``, ``traffic``,
            ``episodes``, ``avg_speed``, ``lane_changes``, ``collision_rate``, ``distance``,
            ``mean_return``, and the intervals ``avg_speed_ci_low`` / ``_high``,
            ``lane_changes_ci_low`` / ``_high``, ``return_ci_low`` / ``_high`` — null when
            absent, as in tables written before they existed), e.g. read back from a Parquet
            file.

    Returns:
        One row per (policy, vehicles, traffic), sorted as the paper (n = 20 first, MLP before
        GCN, default / conservative / aggressive), with :data:`TABLE_V_SCHEMA`'s columns;
        ``*_paper`` columns are null where the paper has no number (e.g. the random policy).
    """
    if isinstance(results, pl.DataFrame):
        measured = [dict(row) for row in results.iter_rows(named=True)]
    else:
        measured = []
        for result in results:
            summary = result.summary()
            measured.append(
                {
                    "policy": result.policy,
                    "vehicles": result.vehicles,
                    "traffic": result.traffic,
                    **summary,
                    "episodes": int(summary["episodes"]),
                }
            )
    rows = []
    for row in measured:
        paper = PAPER_TABLE_V.get((str(row["policy"]), int(row["vehicles"]), str(row["traffic"])))
        rows.append(
            {
                **{k: row.get(k) for k in TABLE_V_SCHEMA},
                "avg_speed_paper": paper[0] if paper else None,
                "lane_changes_paper": paper[1] if paper else None,
            }
        )
    frame = pl.DataFrame(rows, schema=TABLE_V_SCHEMA)
    policy_order = {"mlp": 0, "gcn": 1}
    traffic_order = {name: i for i, name in enumerate(TRAFFIC_SETTINGS)}
    return (
        frame.with_columns(
            pl.col("policy").replace_strict(policy_order, default=9).alias("_p"),
            pl.col("traffic").replace_strict(traffic_order, default=9).alias("_t"),
        )
        .sort(["vehicles", "_p", "policy", "_t"], descending=[True, False, False, False])
        .drop("_p", "_t")
    )


def _cell(row: dict[str, Any], key: str, digits: int) -> str:
    """``ours [95 % CI] (paper)``, e.g. ``23.00 [22.10, 23.90] (22.65)``; without an interval
    (tables written before it existed) ``ours (paper)``."""
    ours, paper = row.get(key), row.get(f"{key}_paper")
    low, high = row.get(f"{key}_ci_low"), row.get(f"{key}_ci_high")
    mine = "—" if ours is None else f"{ours:.{digits}f}"
    if ours is not None and low is not None and high is not None:
        mine += f" [{low:.{digits}f}, {high:.{digits}f}]"
    theirs = "—" if paper is None else f"{paper:g}"
    return f"{mine} ({theirs})"


def _return_cell(row: dict[str, Any]) -> str:
    """Mean return with its 95 % interval, ``12.09 [10.51, 13.70]`` (no interval: the mean)."""
    mean, low, high = row.get("mean_return"), row.get("return_ci_low"), row.get("return_ci_high")
    if mean is None:
        return "—"
    if low is None or high is None:
        return f"{mean:.2f}"
    return f"{mean:.2f} [{low:.2f}, {high:.2f}]"


def format_table_v(frame: pl.DataFrame, traffic: Sequence[str] = TRAFFIC_SETTINGS) -> str:
    """Render :func:`table_v` output as text in the paper's layout.

    Rows are (n, policy); for each traffic setting two columns, average speed [m/s] and lane
    changes per episode, each "ours [95 % interval] (paper)" ("ours (paper)" for a table
    written before the intervals existed). Collision rate follows as one more column group,
    then the mean return per episode of each setting with its 95 % bootstrap interval over the
    episodes (the paper reports none).

    Args:
        frame: output of :func:`table_v`.
        traffic: the traffic columns to show, in order.

    Returns:
        A multi-line string.
    """
    header = ["n", "policy"]
    for name in traffic:
        header += [f"{name} speed", f"{name} LC"]
    header += ["collision rate (" + "/".join(t[:4] for t in traffic) + ")"]
    header += [f"{name} return [95 % CI]" for name in traffic]
    lines = [header]
    keys = frame.select("vehicles", "policy").unique(maintain_order=True).iter_rows()
    for vehicles, policy in keys:
        cells = [str(vehicles), str(policy).upper()]
        rates, returns = [], []
        for name in traffic:
            hit = frame.filter(
                (pl.col("vehicles") == vehicles)
                & (pl.col("policy") == policy)
                & (pl.col("traffic") == name)
            )
            if hit.height:
                row = hit.row(0, named=True)
                cells.append(_cell(row, "avg_speed", 2))
                cells.append(_cell(row, "lane_changes", 2))
                rates.append(f"{row['collision_rate']:.2f}")
                returns.append(_return_cell(row))
            else:
                cells += ["—", "—"]
                rates.append("—")
                returns.append("—")
        cells.append("/".join(rates))
        cells += returns
        lines.append(cells)
    widths = [max(len(line[i]) for line in lines) for i in range(len(header))]
    text = [
        "  ".join(c.ljust(w) for c, w in zip(line, widths, strict=True)).rstrip() for line in lines
    ]
    text.insert(1, "  ".join("-" * w for w in widths))
    title = (
        "Table V — ego average speed [m/s] and lane changes per episode, ours [95 % bootstrap "
        "interval over episodes] (paper); mean return [95 % interval]"
    )
    return "\n".join([title, *text])
