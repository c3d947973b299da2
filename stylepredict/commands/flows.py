"""CLI commands of the orchestration: ``demo``, ``pipeline``, ``sweep``, ``serve``, ``deploy``.

They run the Prefect flows of the repository's ``flows`` package. With no ``PREFECT_API_URL``
Prefect starts its temporary local server; with no ``MLFLOW_TRACKING_URI`` runs go to SQLite
``mlflow.db`` in the working folder.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import typer

LONG_TABLES = ("tde_per_maneuver",)  # saved and logged, not printed


@contextmanager
def _working(what: str) -> Iterator[None]:
    """A rich spinner with the elapsed time while a flow runs (stderr, so tables stay clean)."""
    from rich.console import Console
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    with Progress(
        SpinnerColumn(),
        TextColumn(what),
        TimeElapsedColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as progress:
        progress.add_task(what, total=None)
        yield


def _check_simulation(
    episodes: int, vehicles: int, lanes: int, duration: float, share: float, folds: int
) -> None:
    """Fail fast, before any server starts, on options that cannot make a labelled batch."""
    from stylepredict.errors import ConfigError
    from stylepredict.sim.recorder import ScenarioConfig

    if episodes < 2:
        raise ConfigError(
            f"--episodes must be at least 2 (cross-validation by episode), got {episodes}"
        )
    if folds < 2:
        raise ConfigError(f"--folds must be at least 2, got {folds}")
    if not 0.0 < share < 1.0:
        raise ConfigError(f"--aggressive-share must be between 0 and 1 (both classes), got {share}")
    ScenarioConfig(
        vehicles=vehicles, lanes=lanes, aggressive_share=share, duration=duration
    ).validate()


def _prepare(data_dir: Path, serve: bool = False) -> None:
    """Environment defaults before Prefect/MLflow are imported (see ``flows.settings``); child
    processes stopped with the command, Prefect's log lines to a file
    (``stylepredict.process_guard``)."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    from flows import settings
    from stylepredict.process_guard import guard, route_prefect_logs

    guard(stop_on_first_signal=serve)
    log = route_prefect_logs(data_dir)
    typer.echo(f"prefect log: {log}", err=True)
    settings.apply_defaults(data_dir)
    from flows.reaper import reap, take_lease

    for run_id in reap(data_dir):
        typer.echo(f"MLflow run {run_id} of a killed command marked KILLED", err=True)
    take_lease(data_dir)


def _print_outcome(out: dict[str, Any]) -> None:
    import polars as pl
    from rich.console import Console

    from flows.tracking import markdown_table, tracking_uri

    console = Console()
    for name, path in out.get("tables", {}).items():
        if name in LONG_TABLES:
            console.print(f"{name.replace('_', ' ')}: {path}")
            continue
        console.rule(name.replace("_", " "))
        console.print(markdown_table(pl.read_parquet(path)), markup=False)
    for source, error in out.get("failed", []):
        message = error if error.startswith(source) else f"{source}: {error}"
        console.print(f"[red]failed:[/] {message}", highlight=False)
    run = out.get("mlflow") or {}
    uri = tracking_uri()
    console.rule("where to look")
    console.print(
        f"MLflow run {run.get('run_id', '?')} in experiment stylepredict-pipeline ({uri})"
    )
    if uri.startswith("sqlite:"):
        console.print(f"  browse: mlflow ui --backend-store-uri {uri}", markup=False)
    console.print(f"  data (tracks, features, tables): {Path(os.environ['STYLEPREDICT_DATA_DIR'])}")


def register(app: typer.Typer) -> None:
    """Add the orchestration commands to the app."""

    @app.command("demo")
    def demo_cmd(
        data_dir: Path = typer.Option(
            Path("stylepredict-demo"), "--data-dir", help="Where outputs go."
        ),
        episodes: int = typer.Option(6, "--episodes", help="Simulated episodes."),
        vehicles: int = typer.Option(12, "--vehicles", help="Vehicles per episode."),
        lanes: int = typer.Option(4, "--lanes", help="Lanes."),
        duration: float = typer.Option(30.0, "--duration", help="Episode length [s]."),
        aggressive_share: float = typer.Option(
            0.3, "--aggressive-share", help="Share of aggressive drivers."
        ),
        seed: int = typer.Option(0, "--seed", help="Seed of the simulation and the models."),
        folds: int = typer.Option(3, "--folds", help="Cross-validation folds."),
    ) -> None:
        """Main job, embedded defaults: simulate → MCAP → flows → classifiers → tables + MLflow.

        Simulates labelled traffic with highway-env, writes it as MCAP, replays it through the
        Prefect flows (temporary local server), trains and compares the classifiers, prints the
        tables and where MLflow (SQLite in the working folder) put them.
        """
        _check_simulation(episodes, vehicles, lanes, duration, aggressive_share, folds)
        _prepare(data_dir)
        from flows.pipeline import pipeline_flow

        with _working("pipeline: simulate → ingest → features → train/compare → TDE → MLflow"):
            out = pipeline_flow(
                root=str(data_dir.resolve()),
                simulate_episodes=episodes,
                vehicles=vehicles,
                lanes=lanes,
                duration=duration,
                aggressive_share=aggressive_share,
                seed=seed,
                folds=folds,
            )
        _print_outcome(out)

    @app.command("pipeline")
    def pipeline_cmd(
        logs: list[Path] = typer.Argument(
            ..., help="Logs or dataset files to run the pipeline on."
        ),
        data_dir: Path = typer.Option(
            Path("stylepredict-data"), "--data-dir", help="Where outputs go."
        ),
        radius: float = typer.Option(20.0, "--radius", "-r", help="Graph radius r [m]."),
        window: int = typer.Option(15, "--window", "-T", help="Polynomial window [frames]."),
        dask_address: str | None = typer.Option(
            None, "--dask-address", help="tcp://scheduler:8786"
        ),
        dask_local: bool = typer.Option(
            False, "--dask-local", help="Fan out on a local Dask cluster."
        ),
    ) -> None:
        """Ingest logs and compute features through the flows (tracked in MLflow)."""
        from stylepredict.features import EngineParams

        EngineParams(radius=radius, window=window).validate()
        _prepare(data_dir)
        from flows.pipeline import pipeline_flow, task_runner

        flow = pipeline_flow.with_options(task_runner=task_runner(dask_address, dask_local))
        with _working("pipeline: ingest → features → MLflow"):
            out = flow(
                root=str(data_dir.resolve()),
                logs=[str(p) for p in logs],
                params={"radius": radius, "window": window},
            )
        _print_outcome(out)
        if out.get("failed"):
            raise typer.Exit(2)

    @app.command("sweep")
    def sweep_cmd(
        data_dir: Path = typer.Option(
            Path("stylepredict-sweep"), "--data-dir", help="Where outputs go."
        ),
        epsilon: list[float] = typer.Option(
            [0.0, 1e-4, 1e-3, 1e-2, 1e-1],
            "--epsilon",
            "-e",
            help="Noise ε on centrality (repeatable).",
        ),
        radius: list[float] = typer.Option(
            [20.0], "--radius", "-r", help="Graph radius [m] (repeatable)."
        ),
        window: list[int] = typer.Option(
            [15], "--window", "-T", help="Window [frames] (repeatable)."
        ),
        episodes: int = typer.Option(4, "--episodes", help="Simulated episodes."),
        vehicles: int = typer.Option(12, "--vehicles", help="Vehicles per episode."),
        duration: float = typer.Option(30.0, "--duration", help="Episode length [s]."),
        seed: int = typer.Option(0, "--seed", help="Seed."),
    ) -> None:
        """Robustness sweep: TDE against simulator ground truth over noise ε × radius × window."""
        from stylepredict.features import EngineParams

        for e in epsilon:
            for r in radius:
                for w in window:
                    EngineParams(radius=r, window=w, centrality_noise=e).validate()
        _check_simulation(episodes, vehicles, 4, duration, 0.3, 2)
        _prepare(data_dir)
        from flows.pipeline import robustness_sweep_flow

        with _working("robustness sweep: features × (ε, r, T) → TDE → MLflow"):
            out = robustness_sweep_flow(
                root=str(data_dir.resolve()),
                epsilons=epsilon,
                radii=radius,
                windows=window,
                simulate_episodes=episodes,
                vehicles=vehicles,
                duration=duration,
                seed=seed,
            )
        _print_outcome(out)

    @app.command("serve")
    def serve_cmd(
        folder: Path = typer.Argument(..., help="Folder where new logs arrive."),
        data_dir: Path = typer.Option(
            Path("stylepredict-data"), "--data-dir", help="Where outputs go."
        ),
        cron: str = typer.Option("0 2 * * *", "--cron", help="Schedule (cron, UTC)."),
    ) -> None:
        """Serve the nightly schedule (ingest new logs once, features, scores) until Ctrl-C."""
        _prepare(data_dir, serve=True)
        from flows.deployments import serve

        serve(str(folder.resolve()), str(data_dir.resolve()), cron)

    @app.command("deploy")
    def deploy_cmd(
        folder: Path = typer.Argument(..., help="Folder where new logs arrive."),
        data_dir: Path = typer.Option(
            Path("stylepredict-data"), "--data-dir", help="Where outputs go."
        ),
        cron: str = typer.Option("0 2 * * *", "--cron", help="Schedule (cron, UTC)."),
    ) -> None:
        """Register the nightly deployment with the Prefect API in $PREFECT_API_URL."""
        _prepare(data_dir)
        from flows.deployments import register

        deployment_id = register(str(folder.resolve()), str(data_dir.resolve()), cron)
        typer.echo(
            f"registered deployment nightly/nightly-logs ({deployment_id}) with cron {cron!r}"
        )
