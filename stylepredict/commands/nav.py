"""CLI commands of the nav area: ``stylepredict nav train|evaluate|table|grid|spread``.

Heavy imports (torch, stable-baselines3, highway-env, mlflow) happen inside the command bodies.
"""

from __future__ import annotations

from pathlib import Path

import typer

nav_app = typer.Typer(
    name="nav",
    help="Behaviour-guided navigation: DQN ego (MLP or GCN Q-network) among driver classes.",
    no_args_is_help=True,
    epilog="Example: stylepredict nav train --policy gcn --traffic aggressive --vehicles 20",
)
TRAIN_EXAMPLE = (
    "Example: stylepredict nav train --policy gcn --traffic aggressive --vehicles 20 "
    "--out nav-policy"
)
EVALUATE_EXAMPLE = "Example: stylepredict nav evaluate nav-policy --episodes 10 --out nav-eval"
TABLE_EXAMPLE = "Example: stylepredict nav table nav-eval/table_v.parquet random/table_v.parquet"
GRID_EXAMPLE = "Example: stylepredict nav grid --preset quick --out nav-table-v"
SPREAD_EXAMPLE = (
    "Example: stylepredict nav spread seed0 seed1 seed2 (each folder from `stylepredict nav "
    "grid --seed S --out seedS`)"
)


@nav_app.command("train", epilog=TRAIN_EXAMPLE)
def train(
    policy: str = typer.Option("mlp", help="Q-network: mlp or gcn."),
    traffic: str = typer.Option("default", help="default, conservative or aggressive (mixed)."),
    vehicles: int = typer.Option(20, help="Number of other vehicles n [count] (paper: 10 or 20)."),
    preset: str = typer.Option("quick", help="quick (minutes) or full (paper-sized)."),
    seed: int = typer.Option(0, min=0, help="Seed of env, exploration and weights."),
    out: Path = typer.Option(Path("nav-policy"), help="Folder for policy.json + policy.pt."),
    device: str = typer.Option("cpu", help="torch device: cpu, cuda, auto..."),
    timesteps: int | None = typer.Option(
        None, help="Override the preset's training steps [environment steps]."
    ),
    aggressive_share: float = typer.Option(
        0.5, help="Aggressive share in 'aggressive' traffic, a fraction in [0, 1]."
    ),
    track: bool = typer.Option(True, "--track/--no-track", help="Log the run to MLflow."),
    experiment: str = typer.Option("stylepredict-nav", help="MLflow experiment."),
    threads: int = typer.Option(1, min=1, help="torch threads (small nets: 1 is fastest)."),
    engine: str = typer.Option(
        "vector", help="Simulator: 'vector' (default; numba arrays) or 'highway-env'."
    ),
) -> None:
    """Train a DQN ego policy in one traffic setting and save it (no pickle)."""
    from stylepredict.commands._output import progress_bar
    from stylepredict.nav.train import train_policy

    _check_out_folder(out)  # before training, not after it

    with progress_bar("nav train", None) as update:
        result = train_policy(
            policy,
            traffic,
            vehicles,
            preset,
            seed,
            out_dir=out,
            device=device,
            total_timesteps=timesteps,
            aggressive_share=aggressive_share,
            track=track,
            experiment=experiment,
            torch_threads=threads,
            progress=lambda done, total: update(done, total=total),
            engine=engine,
        )
    returns = result.episode_returns
    last = returns[-20:]
    mean_last = sum(last) / len(last) if last else float("nan")
    typer.echo(
        f"trained {policy} in {traffic} traffic, n={vehicles}: {result.timesteps} steps in "
        f"{result.seconds:.1f} s, {len(returns)} episodes, mean return of last {len(last)} "
        f"= {mean_last:.2f}; saved to {result.path}"
        + (f"; MLflow run {result.run_id}" if result.run_id else "")
    )


@nav_app.command("evaluate", epilog=EVALUATE_EXAMPLE)
def evaluate(
    policy: str = typer.Argument(..., help="A saved policy folder, or 'random'."),
    traffic: str | None = typer.Option(None, help="Traffic setting (default: trained one)."),
    vehicles: int | None = typer.Option(
        None, help="Other vehicles n [count] (default: the trained one)."
    ),
    episodes: int | None = typer.Option(None, help="Episodes [count] (default: the preset's)."),
    preset: str | None = typer.Option(None, help="quick or full (default: trained one)."),
    seed: int = typer.Option(10_000, min=0, help="Episode k is reset with seed + k."),
    aggressive_share: float = typer.Option(
        0.5, help="Aggressive share in 'aggressive' traffic, a fraction in [0, 1]."
    ),
    out: Path | None = typer.Option(None, help="Write episodes.parquet and table_v.parquet."),
    device: str = typer.Option("cpu", help="torch device."),
    track: bool = typer.Option(True, "--track/--no-track", help="Log the run to MLflow."),
    experiment: str = typer.Option("stylepredict-nav", help="MLflow experiment."),
    engine: str | None = typer.Option(
        None, help="Simulator: 'vector' or 'highway-env' (default: the policy's, else vector)."
    ),
) -> None:
    """Evaluate a policy over seeded episodes and print its Table V row."""
    from stylepredict.errors import ConfigError
    from stylepredict.nav.evaluate import evaluate_policy, format_table_v, table_v

    if policy != "random" and not Path(policy).exists():
        raise ConfigError(f"{policy}: no such policy folder (train one with `nav train`)")
    if out is not None:
        _check_out_folder(out)

    result = evaluate_policy(
        policy,
        traffic,
        vehicles,
        episodes=episodes,
        preset=preset,
        seed=seed,
        aggressive_share=aggressive_share,
        device=device,
        track=track,
        experiment=experiment,
        out_dir=out,
        engine=engine,
    )
    frame = table_v([result])
    if out is not None:
        frame.write_parquet(out / "table_v.parquet")
    typer.echo(format_table_v(frame))


@nav_app.command("table", epilog=TABLE_EXAMPLE)
def table(
    files: list[Path] = typer.Argument(
        ..., help="table_v.parquet files written by evaluate.", exists=True, dir_okay=False
    ),
) -> None:
    """Combine evaluation results into the paper's Table V (ours beside the paper's)."""
    import polars as pl

    from stylepredict.nav.errors import NavConfigError
    from stylepredict.nav.evaluate import format_table_v, table_v

    frames = []
    for path in files:
        try:
            frames.append(pl.read_parquet(path))
        except (OSError, pl.exceptions.PolarsError) as exc:
            raise NavConfigError(f"{path}: cannot read table_v parquet: {exc}") from None
    typer.echo(format_table_v(table_v(pl.concat(frames, how="diagonal_relaxed"))))


@nav_app.command("spread", epilog=SPREAD_EXAMPLE)
def spread(
    folders: list[Path] = typer.Argument(
        ...,
        help="Finished `nav grid --out` folders, one per training seed.",
        exists=True,
        file_okay=False,
    ),
) -> None:
    """Table V across training seeds: each run's cells, their range, the episode intervals."""
    from stylepredict.nav.seeds import gcn_against_mlp, read_runs, spread_table

    runs = read_runs(folders)
    typer.echo(spread_table(runs))
    pairs, better, safer = gcn_against_mlp(runs)
    typer.echo(
        f"\nGCN against MLP over {pairs} (n, traffic, run) pairs: higher return in {better}, "
        f"fewer collisions in {safer}."
    )


@nav_app.command("grid", epilog=GRID_EXAMPLE)
def grid(
    out: Path = typer.Option(Path("nav-table-v"), help="Folder for policies and results."),
    preset: str = typer.Option("quick", help="quick or full."),
    policies: str = typer.Option("mlp,gcn", help="Comma-separated Q-network kinds."),
    vehicles: str = typer.Option("20,10", help="Comma-separated values of n [count]."),
    traffic: str = typer.Option("default,conservative,aggressive", help="Traffic settings."),
    seed: int = typer.Option(0, min=0, help="Training seed."),
    episodes: int | None = typer.Option(
        None, help="Evaluation episodes [count] (default: the preset's)."
    ),
    device: str = typer.Option("cpu", help="torch device."),
    track: bool = typer.Option(True, "--track/--no-track", help="Log the runs to MLflow."),
    engine: str = typer.Option(
        "vector", help="Simulator: 'vector' (default; numba arrays) or 'highway-env'."
    ),
) -> None:
    """Train and evaluate the whole Table V grid (resumes: finished settings are kept)."""
    from stylepredict.nav.errors import NavConfigError
    from stylepredict.nav.evaluate import format_table_v
    from stylepredict.nav.grid import run_table_v

    _check_out_folder(out)
    try:
        ns = [int(v) for v in vehicles.split(",") if v.strip()]
    except ValueError:
        raise NavConfigError(
            f"--vehicles must be comma-separated integers, got {vehicles!r}"
        ) from None
    frame = run_table_v(
        out,
        preset=preset,
        policies=[p.strip() for p in policies.split(",") if p.strip()],
        vehicles=ns,
        traffic=[t.strip() for t in traffic.split(",") if t.strip()],
        seed=seed,
        episodes=episodes,
        device=device,
        track=track,
        progress=lambda message: typer.echo(f"... {message}", err=True),
        engine=engine,
    )
    typer.echo(format_table_v(frame))


def _check_out_folder(out: Path) -> None:
    """Refuse an ``--out`` that is a file (the results are a folder of files).

    Raises:
        ConfigError: ``out`` exists and is not a folder.
    """
    from stylepredict.errors import ConfigError

    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: a file is there; the results are written to a folder")


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    app.add_typer(nav_app, name="nav")
