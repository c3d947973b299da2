"""CLI commands of the orchestration: ``demo``, ``pipeline``, ``sweep``, ``serve``, ``deploy``.

They run the Prefect flows of the repository's ``flows/`` folder, which is not installed: it is
loaded by path under the name ``stylepredict_flows`` (``load_flows``), so it cannot collide
with another ``flows`` package. With no ``PREFECT_API_URL`` the one-shot commands use Prefect's
temporary local server (``serve`` and ``deploy`` refuse it: it has no scheduler); with no
``MLFLOW_TRACKING_URI`` runs go to SQLite ``mlflow.db`` in the working folder.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import Any

import typer

LONG_TABLES = ("tde_per_maneuver",)  # saved and logged, not printed
EXAMPLES = {
    "demo": "Example: stylepredict demo --episodes 4 --duration 15 --json",
    "pipeline": "Example: stylepredict pipeline sim/*.mcap --data-dir out/ --radius 20",
    "sweep": "Example: stylepredict sweep --epsilon 0 --epsilon 0.01 --radius 10 --radius 20",
    "serve": "Example: stylepredict serve /data/incoming-logs --cron '0 2 * * *'",
    "deploy": "Example: stylepredict deploy /data/incoming-logs --cron '0 2 * * *'",
}


FLOWS_PACKAGE = "stylepredict_flows"
FLOWS_DIR = Path(__file__).resolve().parents[2] / "flows"


def load_flows(module: str) -> ModuleType:
    """``stylepredict_flows.<module>``: the repository's ``flows/`` folder, loaded by path.

    The package is registered with cloudpickle to travel by value, so Dask workers need only
    ``stylepredict`` installed, not the repository.

    Raises:
        ConfigError: the package is run from an install without the repository's ``flows/``.
    """
    from stylepredict.errors import ConfigError

    if FLOWS_PACKAGE not in sys.modules:
        init = FLOWS_DIR / "__init__.py"
        if not init.is_file():
            raise ConfigError(
                f"{FLOWS_DIR}: the Prefect flows are not here; the orchestration commands run "
                "from a source checkout (git clone + pip install -e .)"
            )
        spec = importlib.util.spec_from_file_location(
            FLOWS_PACKAGE, init, submodule_search_locations=[str(FLOWS_DIR)]
        )
        assert spec is not None and spec.loader is not None
        package = importlib.util.module_from_spec(spec)
        sys.modules[FLOWS_PACKAGE] = package
        spec.loader.exec_module(package)
        import cloudpickle

        cloudpickle.register_pickle_by_value(package)
    return importlib.import_module(f"{FLOWS_PACKAGE}.{module}")


def _check_folder(folder: Path) -> Path:
    """The folder where new logs arrive, resolved.

    Raises:
        ConfigError: missing or not a folder.
    """
    from stylepredict.errors import ConfigError

    if not folder.is_dir():
        raise ConfigError(f"{folder}: no such folder (the folder where new logs arrive)")
    return folder.resolve()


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

    if episodes < 2:
        raise ConfigError(
            f"--episodes must be at least 2 (cross-validation by episode), got {episodes}"
        )
    if folds < 2:
        raise ConfigError(f"--folds must be at least 2, got {folds}")
    if not 0.0 < share < 1.0:
        raise ConfigError(f"--aggressive-share must be between 0 and 1 (both classes), got {share}")
    # after the checks above: the scenario's module loads highway-env (about 1.5 s)
    from stylepredict.sim.recorder import ScenarioConfig

    ScenarioConfig(
        vehicles=vehicles, lanes=lanes, aggressive_share=share, duration=duration
    ).validate()


def _prepare(data_dir: Path, serve: bool = False, track: bool = True) -> None:
    """Environment defaults before Prefect/MLflow are imported (see ``flows/settings.py``); child
    processes stopped with the command, Prefect's log lines to a file
    (``stylepredict.process_guard``); runs of killed commands marked KILLED (not with ``track``
    off: ``--no-mlflow`` touches no store)."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    from stylepredict.process_guard import guard, route_prefect_logs

    guard(stop_on_first_signal=serve)
    route_prefect_logs(data_dir)  # named under "where to look" when the flow ends
    load_flows("settings").apply_defaults(data_dir)
    if not track:
        return
    from stylepredict.tracking.reaper import reap, take_lease

    for run_id in reap(data_dir):
        typer.echo(f"MLflow run {run_id} of a killed command marked KILLED", err=True)
    take_lease(data_dir)


def _print_outcome(out: dict[str, Any]) -> None:
    import polars as pl
    from rich.console import Console
    from rich.markup import escape

    from stylepredict.commands._output import print_markdown
    from stylepredict.tracking import browse_hint, markdown_table, tracking_uri

    console = Console()
    for name, path in out.get("tables", {}).items():
        if name in LONG_TABLES:
            console.print(f"{name.replace('_', ' ')}: {path}", markup=False)
            continue
        console.rule(name.replace("_", " "))
        print_markdown(markdown_table(pl.read_parquet(path)))
    for source, error in out.get("failed", []):
        message = error if error.startswith(source) else f"{source}: {error}"
        console.print(f"[red]failed:[/] {escape(message)}", highlight=False)
    console.rule("where to look")
    run = out.get("mlflow")
    uri = (run or {}).get("tracking_uri") or tracking_uri()
    if "mlflow" in out and run is None:
        console.print("MLflow: off (--no-mlflow), nothing logged", markup=False)
    else:
        run = run or {}
        console.print(
            f"MLflow run {run.get('run_id', '?')} in experiment {run.get('experiment', '?')} "
            f"({uri})",
            markup=False,
        )
    registered = out.get("registered")
    if registered:
        champion = out.get("champion") or {}
        console.print(
            f"  registered {registered['name']} v{registered['version']} "
            f"(alias {registered['alias']}): {champion.get('model')}, weighted accuracy "
            f"{champion.get('weighted_accuracy', float('nan')):.3f}"
            + (
                ""
                if champion.get("beats_majority", True)
                else " — does NOT beat the majority class"
            ),
            markup=False,
        )
    if run is not None:
        console.print(f"  browse: {browse_hint(uri)}", markup=False)
    data = Path(os.environ["STYLEPREDICT_DATA_DIR"])
    console.print(f"  data (tracks, features, tables): {data}", markup=False)
    console.print(f"  Prefect's log: {data / 'logs' / 'prefect.log'}", markup=False)


def _outcome_json(out: dict[str, Any]) -> dict[str, Any]:
    """A flow's outcome as JSON: every table's rows, the failures and where things are."""
    import polars as pl

    from stylepredict.tracking import tracking_uri

    return {
        "tables": {
            name: {"path": path, "rows": pl.read_parquet(path).to_dicts()}
            for name, path in out.get("tables", {}).items()
        },
        "failed": [{"source": s, "error": e} for s, e in out.get("failed", [])],
        "mlflow": {**(out.get("mlflow") or {}), "tracking_uri": tracking_uri()},
        "data_dir": os.environ.get("STYLEPREDICT_DATA_DIR"),
    }


def register(app: typer.Typer) -> None:
    """Add the orchestration commands to the app."""
    from stylepredict.commands._output import JSON_OPTION

    @app.command("demo", epilog=EXAMPLES["demo"])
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
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of the simulation and the models."),
        folds: int = typer.Option(3, "--folds", help="Cross-validation folds."),
        feature_set: str = typer.Option(
            "paper",
            "--feature-set",
            help="What the classifiers read: paper (SLE/SIE and centrality), events (detected "
            "events per minute and their scores) or paper+events; the trained models keep it.",
        ),
        as_json: bool = JSON_OPTION,
    ) -> None:
        """Main job, embedded defaults: simulate → MCAP → flows → classifiers → tables + MLflow.

        Simulates labelled traffic with highway-env, writes it as MCAP, replays it through the
        Prefect flows (temporary local server), trains and compares the classifiers, prints the
        tables and where MLflow (SQLite in the working folder) put them.
        """
        from stylepredict.models.choices import check_feature_set

        check_feature_set(feature_set)
        _check_simulation(episodes, vehicles, lanes, duration, aggressive_share, folds)
        _prepare(data_dir)
        pipeline_flow = load_flows("pipeline").pipeline_flow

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
                feature_set=feature_set,
            )
        if as_json:
            from stylepredict.commands._output import print_json

            print_json(_outcome_json(out))
            return
        _print_outcome(out)

    @app.command("pipeline", epilog=EXAMPLES["pipeline"])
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
        from stylepredict.engine.features import EngineParams

        EngineParams(radius=radius, window=window).validate()
        if dask_address:
            from stylepredict.sim.cluster import open_executor

            # the address and the scheduler, before Prefect's Dask runner makes a Client of
            # them: 'foo' was a 100-line traceback after 18 s, an unreachable one after 60 s
            with open_executor(dask_address):
                pass
        _prepare(data_dir)
        pipeline_flow = load_flows("pipeline").pipeline_flow
        task_runner = load_flows("runners").task_runner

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

    @app.command("sweep", epilog=EXAMPLES["sweep"])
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
        seed: int = typer.Option(0, "--seed", min=0, help="Seed."),
        use_mlflow: bool = typer.Option(
            True,
            "--mlflow/--no-mlflow",
            help="Log the sweep (one child run per grid point) to MLflow "
            "(MLFLOW_TRACKING_URI, default ./mlflow.db).",
        ),
    ) -> None:
        """Robustness sweep: TDE against simulator ground truth over noise ε × radius × window."""
        from stylepredict.engine.features import EngineParams

        for e in epsilon:
            for r in radius:
                for w in window:
                    EngineParams(radius=r, window=w, centrality_noise=e).validate()
        _check_simulation(episodes, vehicles, 4, duration, 0.3, 2)
        _prepare(data_dir, track=use_mlflow)
        robustness_sweep_flow = load_flows("sweep").robustness_sweep_flow
        what = "features × (ε, r, T) → TDE" + (" → MLflow" if use_mlflow else "")

        with _working(f"robustness sweep: {what}"):
            out = robustness_sweep_flow(
                root=str(data_dir.resolve()),
                epsilons=epsilon,
                radii=radius,
                windows=window,
                simulate_episodes=episodes,
                vehicles=vehicles,
                duration=duration,
                seed=seed,
                track=use_mlflow,
            )
        _print_outcome(out)

    @app.command("serve", epilog=EXAMPLES["serve"])
    def serve_cmd(
        folder: Path = typer.Argument(..., help="Folder where new logs arrive."),
        data_dir: Path = typer.Option(
            Path("stylepredict-data"), "--data-dir", help="Where outputs go."
        ),
        cron: str = typer.Option("0 2 * * *", "--cron", help="Schedule (cron, UTC)."),
        model: str = typer.Option(
            "models:/stylepredict-behavior@champion",
            "--model",
            help="The model that scores (MLflow URI or saved folder).",
        ),
    ) -> None:
        """Serve the nightly schedule (score new logs once) from this process until Ctrl-C.

        Needs a Prefect server (infra/start-local.sh, then export PREFECT_API_URL).
        """
        logs = _check_folder(folder)
        _prepare(data_dir, serve=True)
        url = load_flows("server").require_server("serve")
        deployments = load_flows("deployments")
        typer.echo(
            f"serving nightly/{deployments.SERVE_NAME} on {url}: {logs} every {cron!r} (Ctrl-C)"
        )
        deployments.serve(str(logs), str(data_dir.resolve()), cron, model)

    @app.command("deploy", epilog=EXAMPLES["deploy"])
    def deploy_cmd(
        folder: Path = typer.Argument(..., help="Folder where new logs arrive."),
        data_dir: Path = typer.Option(
            Path("stylepredict-data"), "--data-dir", help="Where outputs go."
        ),
        cron: str = typer.Option("0 2 * * *", "--cron", help="Schedule (cron, UTC)."),
        model: str = typer.Option(
            "models:/stylepredict-behavior@champion",
            "--model",
            help="The model that scores (MLflow URI or saved folder).",
        ),
        work_pool: str = typer.Option(
            "stylepredict", "--work-pool", help="Process work pool whose worker runs it."
        ),
    ) -> None:
        """Register the nightly deployment on a work pool of the server in $PREFECT_API_URL."""
        logs = _check_folder(folder)
        _prepare(data_dir)
        url = load_flows("server").require_server("deploy")
        deployments = load_flows("deployments")
        deployment_id = deployments.register(
            str(logs), str(data_dir.resolve()), cron, model, work_pool
        )
        typer.echo(
            f"registered nightly/{deployments.POOL_NAME} ({deployment_id}) on {url}, work pool "
            f"{work_pool!r}, cron {cron!r}; a worker runs it: prefect worker start --pool "
            f"{work_pool}"
        )
