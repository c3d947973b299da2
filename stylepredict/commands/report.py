"""CLI commands of the report area: ``tables`` (the paper's tables, figures and page) and
``annotate`` (a log plus behaviour topics for Foxglove).

Heavy imports (matplotlib, torch, highway-env, mlflow) happen inside the command bodies.
"""

from __future__ import annotations

from pathlib import Path

import typer


def tables(
    preset: str = typer.Option("quick", "--preset", help="test | quick | full (paper sizes)."),
    out: Path = typer.Option(Path("paper-tables"), "--out", "-o", help="Output folder."),
    seed: int = typer.Option(0, "--seed", help="Seed of simulation, noise and models."),
    tracks: Path | None = typer.Option(
        None, "--tracks", help="A real dataset's tracks (Parquet or CSV)."
    ),
    annotations: Path | None = typer.Option(
        None, "--annotations", help="Its annotation file (Table III)."
    ),
    labels: Path | None = typer.Option(None, "--labels", help="Its labels file (Table IV)."),
    name: str | None = typer.Option(None, "--name", help="The dataset's name in the tables."),
    nav: Path | None = typer.Option(
        None, "--nav", help="A finished `stylepredict nav grid` folder for Table V."
    ),
    radius: float | None = typer.Option(None, "--radius", help="Graph radius r [m]."),
    mlflow: bool = typer.Option(True, "--mlflow/--no-mlflow", help="Log the run to MLflow."),
) -> None:
    """Regenerate the paper's Tables I–V and Figs. 3–5, the paper's numbers beside ours.

    Writes DIR/tables/*.csv|md, DIR/figures/*.png and DIR/report.html, prints every table as
    Markdown and logs the run to MLflow (experiment stylepredict-paper_tables).
    """
    from dataclasses import replace

    from stylepredict.features import EngineParams
    from stylepredict.report.render import TITLES, table_markdown
    from stylepredict.report.run import build_report

    params = EngineParams() if radius is None else replace(EngineParams(), radius=radius)
    run = build_report(
        out,
        preset,
        seed,
        params,
        track=mlflow,
        progress=lambda msg: typer.echo(f"· {msg}", err=True),
        real_tracks=tracks,
        real_annotations=annotations,
        real_labels=labels,
        real_name=name,
        nav_dir=nav,
    )
    for table_name in TITLES:
        typer.echo(
            table_markdown(
                table_name,
                run.tables.tables.get(table_name),
                run.tables.notes.get(table_name, ""),
            )
        )
    seconds = run.tables.seconds
    stages = ", ".join(f"{k} {v:.1f} s" for k, v in seconds.items() if k != "total")
    typer.echo(f"preset {preset}: took {seconds['total']:.1f} s ({stages})")
    typer.echo(f"tables: {run.paths['tables']}  page: {run.paths['page']}")
    if run.mlflow:
        typer.echo(f"mlflow run {run.mlflow['run_id']} at {run.mlflow['tracking_uri']}")


def annotate(
    log: Path = typer.Argument(..., help="The MCAP log to annotate."),
    out: Path = typer.Option(..., "--out", "-o", help="The annotated MCAP to write."),
    radius: float | None = typer.Option(None, "--radius", help="Graph radius r [m]."),
    window: int | None = typer.Option(None, "--window", help="Polynomial window T [frames]."),
    model: Path | None = typer.Option(
        None, "--model", help="A saved model folder (lr/svm/mlp); default: the running-SLE rule."
    ),
    topic: str | None = typer.Option(None, "--topic", help="Topic(s) to read the tracks from."),
    frame_id: str = typer.Option("map", "--frame-id", help="Frame of the positions."),
) -> None:
    """Copy LOG's messages unchanged and add behaviour topics (ROS 2 BehaviorArray and a
    Foxglove SceneUpdate coloured by class) for Foxglove Studio."""
    from dataclasses import replace

    from stylepredict.features import EngineParams
    from stylepredict.report.annotate import annotate_log

    params = EngineParams()
    if radius is not None:
        params = replace(params, radius=radius)
    if window is not None:
        params = replace(params, window=window)
    result = annotate_log(log, out, params=params, model=model, topic=topic, frame_id=frame_id)
    typer.echo(
        f"wrote {result.path}: {result.copied} original messages copied, "
        f"{result.behavior_messages} BehaviorArray + {result.scene_messages} SceneUpdate "
        f"messages for {result.agents} agents ({result.predictor}, {result.seconds:.1f} s)"
    )


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    app.command("tables")(tables)
    app.command("annotate")(annotate)
