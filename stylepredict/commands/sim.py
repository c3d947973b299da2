"""CLI commands of the sim area: ``simulate``, ``simulate-sweep`` and ``simulate-calibrate``.

highway-env is imported inside the command bodies so that ``stylepredict --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, cast

import typer

SIMULATE_EXAMPLE = (
    "Example: stylepredict simulate --vehicles 20 --lanes 4 --episodes 10 "
    "--aggressive-share 0.3 -o sim/"
)
SWEEP_EXAMPLE = "Example: stylepredict simulate-sweep -o grid/ --vehicles 5,20 --lanes 2,4 -k 2"
CALIBRATE_EXAMPLE = (
    "Example: stylepredict simulate-calibrate --target aggressive --iterations 10 --no-track"
)
if TYPE_CHECKING:
    from stylepredict.sim.recorder import Engine


def _int_list(text: str, option: str) -> list[int]:
    from stylepredict.sim.recorder import SimulationError

    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise SimulationError(f"{option} must be comma-separated integers, got {text!r}") from exc
    if not values:
        raise SimulationError(f"{option} needs at least one value")
    return values


def _engine(name: str) -> Engine:
    from stylepredict.sim.recorder import ENGINES, SimulationError

    if name not in ENGINES:
        raise SimulationError(f"--engine must be one of {', '.join(ENGINES)}, got {name!r}")
    return cast("Engine", name)


def _summary(index: object, out: Path) -> str:
    import polars as pl

    assert isinstance(index, pl.DataFrame)
    steps = int(index["sim_steps"].sum())
    agents = int(index["n_agents"].sum())
    return (
        f"wrote {index.height} episode(s) to {out} ({agents} agents, "
        f"{int(index['n_maneuvers'].sum())} maneuvers, {int(index['n_crashed'].sum())} crashed, "
        f"{steps} simulation steps); index: {out / 'episodes.parquet'}"
    )


ENGINE_HELP = (
    "Simulator: 'vector' (default; numba arrays with highway-env's semantics) or 'highway-env'."
)


def simulate(
    vehicles: int = typer.Option(20, "--vehicles", "-n", help="Other vehicles N [count]."),
    lanes: int = typer.Option(4, "--lanes", "-l", help="Lanes (L) [count]."),
    episodes: int = typer.Option(1, "--episodes", "-k", help="Episodes (seeds seed..seed+K-1)."),
    aggressive_share: float = typer.Option(
        0.3, help="Share of aggressive drivers, a fraction in [0, 1]."
    ),
    seed: int = typer.Option(0, min=0, help="Seed of the first episode."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder."),
    duration: float = typer.Option(40.0, help="Episode length [s]."),
    sim_frequency: int = typer.Option(20, help="Integration rate [Hz], a multiple of 10."),
    workers: int | None = typer.Option(None, help="Worker processes (default: one per core)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
    speed_matched: bool = typer.Option(
        False,
        "--speed-matched",
        help="Control: both classes draw the desired speed from one range (26-39 m/s) and "
        "differ only in gaps, accelerations and lane-change parameters.",
    ),
    engine: str = typer.Option("vector", "--engine", help=ENGINE_HELP),
) -> None:
    """Simulate K pure-traffic episodes; write <id>.mcap plus labels/maneuvers sidecars."""
    from stylepredict.sim.batch import scenario_jobs, simulate_batch
    from stylepredict.sim.drivers import speed_matched_params
    from stylepredict.sim.recorder import ScenarioConfig

    config = ScenarioConfig(
        vehicles=vehicles,
        lanes=lanes,
        aggressive_share=aggressive_share,
        duration=duration,
        simulation_frequency=sim_frequency,
        driver_params=speed_matched_params() if speed_matched else None,
        name="sim-speed-matched" if speed_matched else "sim",
    )
    index = simulate_batch(
        scenario_jobs(config, episodes, seed),
        out,
        workers=workers,
        progress=progress,
        engine=_engine(engine),
    )
    typer.echo(_summary(index, out))


def simulate_sweep(
    out: Path = typer.Option(..., "--out", "-o", help="Output folder."),
    vehicles: str = typer.Option("5,13,20,25", help="Density axis N [vehicles] (comma-separated)."),
    lanes: str = typer.Option("2,4,6,8", help="Lanes axis L [count] (comma-separated)."),
    episodes: int = typer.Option(5, "--episodes", "-k", help="Episodes per (N, L) cell."),
    aggressive_share: float = typer.Option(
        0.3, help="Share of aggressive drivers, a fraction in [0, 1]."
    ),
    seed: int = typer.Option(0, min=0, help="Seed of each cell's first episode."),
    duration: float = typer.Option(40.0, help="Episode length [s]."),
    workers: int | None = typer.Option(None, help="Worker processes (default: one per core)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
    engine: str = typer.Option("vector", "--engine", help=ENGINE_HELP),
    dask_address: str | None = typer.Option(
        None,
        "--dask-address",
        help="tcp://scheduler:8786: simulate on that Dask cluster's workers (they must see --out).",
    ),
) -> None:
    """Simulate the paper's Table II grid (N x L cells, K episodes each) into one folder."""
    from stylepredict.sim.batch import grid_jobs, simulate_batch
    from stylepredict.sim.recorder import ScenarioConfig

    base = ScenarioConfig(aggressive_share=aggressive_share, duration=duration)
    jobs = grid_jobs(
        base,
        episodes,
        seed,
        vehicles=_int_list(vehicles, "--vehicles"),
        lanes=_int_list(lanes, "--lanes"),
    )
    index = simulate_batch(
        jobs,
        out,
        workers=workers,
        progress=progress,
        engine=_engine(engine),
        dask_address=dask_address,
    )
    typer.echo(_summary(index, out))


def simulate_calibrate(
    target: str = typer.Option("aggressive", help="Target class: aggressive or conservative."),
    iterations: int = typer.Option(30, help="Proposals after the random start [count]."),
    episodes: int = typer.Option(2, help="Episodes per evaluation [count]."),
    tolerance: float = typer.Option(
        0.25, help="Loss (dimensionless) that counts as matching the class."
    ),
    seed: int = typer.Option(0, min=0, help="Seed of the start, the proposals and the episodes."),
    vehicles: int = typer.Option(10, "--vehicles", "-n", help="Vehicles besides the ego [count]."),
    lanes: int = typer.Option(3, "--lanes", "-l", help="Lanes [count]."),
    duration: float = typer.Option(20.0, help="Episode length [s]."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Write the iterations (Parquet)."),
    track: bool = typer.Option(
        True, "--track/--no-track", help="Log the iterations to MLflow (stylepredict-calibration)."
    ),
) -> None:
    """The paper's §VI-A loop: random driver parameters until SLE/SIE match the target class."""
    from stylepredict.sim.calibration import calibrate
    from stylepredict.sim.recorder import ScenarioConfig

    share = 0.4 if target == "aggressive" else 0.6
    config = ScenarioConfig(
        vehicles=vehicles, lanes=lanes, duration=duration, aggressive_share=share
    )
    result = calibrate(
        target,
        config,
        episodes=episodes,
        iterations=iterations,
        tolerance=tolerance,
        seed=seed,
    )
    table = result.iterations
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        table.write_parquet(out)
    for row in table.iter_rows(named=True):
        typer.echo(
            f"iteration {row['iteration']:3d}  loss {row['loss']:.3f}  best {row['best_loss']:.3f}"
            f"  {'accepted' if row['accepted'] else 'rejected'}"
        )
    state = "converged" if result.converged else "not converged"
    params = ", ".join(f"{k}={v:.3g}" for k, v in result.best_params.as_dict().items())
    typer.echo(f"{state} to {target}: loss {result.best_loss:.3f}; best parameters: {params}")
    if track:
        from stylepredict.tracking import log_run

        run = log_run(
            "calibration",
            f"calibrate-{target}-seed{seed}",
            {
                "target": target,
                "iterations": iterations,
                "episodes": episodes,
                "tolerance": tolerance,
                "seed": seed,
                "scenario": config.as_dict(),
                "best_params": result.best_params.as_dict(),
            },
            {"best_loss": result.best_loss, "converged": float(result.converged)},
            tables={"iterations": table},
            series={"loss": table["loss"].to_list(), "best_loss": table["best_loss"].to_list()},
        )
        typer.echo(f"tracked as MLflow run {run['run_id']} ({run['tracking_uri']})")


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    app.command("simulate", epilog=SIMULATE_EXAMPLE)(simulate)
    app.command("simulate-sweep", epilog=SWEEP_EXAMPLE)(simulate_sweep)
    app.command("simulate-calibrate", epilog=CALIBRATE_EXAMPLE)(simulate_calibrate)
