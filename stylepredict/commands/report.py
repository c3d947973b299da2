"""CLI commands of the report area: ``tables`` (the paper's tables, figures and page),
``annotate`` (a log plus behaviour topics for Foxglove) and ``foxglove-layout``.

Heavy imports (matplotlib, torch, highway-env, mlflow) happen inside the command bodies.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import typer

TABLES_EXAMPLE = "Example: stylepredict tables --preset quick -o tables/"
ANNOTATE_EXAMPLE = (
    "Example: stylepredict annotate run.mcap -o run.styles.mcap "
    "(then open run.styles.mcap in Foxglove and import run.styles.layout.json)"
)
LAYOUT_EXAMPLE = "Example: stylepredict foxglove-layout run.styles.mcap > layout.json"
# progress messages of build_report: simulate, engine, speed-matched (where the preset has
# one), I–III, IV, figures
TABLE_STAGES = 6


def tables(
    preset: str = typer.Option(
        "quick", "--preset", help="test (seconds) | quick (minutes) | full (paper sizes, hours)."
    ),
    out: Path = typer.Option(Path("paper-tables"), "--out", "-o", help="Output folder."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of simulation, noise and models."),
    tracks: Path | None = typer.Option(
        None,
        "--tracks",
        help="A real dataset's tracks (Parquet, the generic CSV, or a dataset file `ingest` "
        "reads).",
    ),
    annotations: Path | None = typer.Option(
        None,
        "--annotations",
        help="Its annotation file (Table III).",
    ),
    labels: list[str] | None = typer.Option(
        None,
        "--labels",
        help="Its labels (Table IV): files, folders or globs, repeatable.",
    ),
    name: str | None = typer.Option(None, "--name", help="The dataset's name in the tables."),
    nav: Path | None = typer.Option(
        None,
        "--nav",
        help="A finished `stylepredict nav grid` folder for Table V.",
        exists=True,
        file_okay=False,
    ),
    radius: float | None = typer.Option(None, "--radius", help="Graph radius r [m]."),
    feature_set: str = typer.Option(
        "paper",
        "--feature-set",
        help="What Table IV's StylePredict rows read: paper (SLE/SIE and centrality), events "
        "(detected events per minute and their scores) or paper+events. The rows 'detected "
        "events (LR)' and 'centrality + detected events (LR)' are there either way.",
    ),
    mlflow: bool = typer.Option(True, "--mlflow/--no-mlflow", help="Log the run to MLflow."),
    dask_address: str | None = typer.Option(
        None,
        "--dask-address",
        help="tcp://scheduler:8786: episodes and engine runs on that Dask cluster's workers "
        "(they must see --out).",
    ),
) -> None:
    """Regenerate the paper's Tables I–V and Figs. 3–5, the paper's numbers beside ours.

    Writes DIR/tables/*.csv|md, DIR/figures/*.png (and Fig. 5's data as CSV) and
    DIR/report.html, prints every table as
    Markdown and logs the run to MLflow (experiment stylepredict-paper_tables).
    """
    from stylepredict.models.choices import check_feature_set

    check_feature_set(feature_set)  # before the engine's and the report's imports (numba, scipy)

    import tempfile
    from dataclasses import replace

    from stylepredict.commands._output import print_markdown, progress_bar
    from stylepredict.engine.features import EngineParams
    from stylepredict.report.render import TITLES, table_markdown
    from stylepredict.report.run import build_report

    params = EngineParams() if radius is None else replace(EngineParams(), radius=radius)
    params.validate()  # --radius before any episode is simulated
    with tempfile.TemporaryDirectory(prefix="stylepredict-labels-") as scratch:
        real_labels = None
        if labels:  # several files, folders or globs: merged into one file for the report
            from stylepredict.commands._inputs import read_labels_sources

            real_labels = Path(scratch) / "labels.parquet"
            read_labels_sources(labels).write_parquet(real_labels)
        with progress_bar("tables", TABLE_STAGES) as update:
            stage = 0

            def step(message: str) -> None:
                nonlocal stage
                update(stage, total=max(TABLE_STAGES, stage + 1), description=message)
                stage += 1

            run = build_report(
                out,
                preset,
                seed,
                params,
                track=mlflow,
                progress=step,
                real_tracks=tracks,
                real_annotations=annotations,
                real_labels=real_labels,
                real_name=name,
                nav_dir=nav,
                feature_set=feature_set,
                dask_address=dask_address,
            )
            update(TABLE_STAGES)
    for table_name in TITLES:
        print_markdown(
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
    log: Path = typer.Argument(..., help="The MCAP log to annotate.", exists=True, dir_okay=False),
    out: Path = typer.Option(..., "--out", "-o", help="The annotated MCAP to write."),
    radius: float | None = typer.Option(None, "--radius", help="Graph radius r [m]."),
    window: int | None = typer.Option(None, "--window", help="Polynomial window T [frames]."),
    model: str | None = typer.Option(
        None,
        "--model",
        help="A model: a saved folder (lr/svm/mlp) or an MLflow URI such as "
        "models:/stylepredict-behavior@champion; default: the running-SLE rule.",
    ),
    topic: str | None = typer.Option(None, "--topic", help="Topic(s) to read the tracks from."),
    frame_id: str = typer.Option("map", "--frame-id", help="Frame of the positions."),
    layout: Path | None = typer.Option(
        None,
        "--layout",
        help="Where to write the Foxglove layout (default: OUT with .layout.json).",
    ),
    write_layout: bool = typer.Option(
        True, "--with-layout/--no-layout", help="Write the Foxglove layout beside OUT."
    ),
) -> None:
    """Copy LOG's messages unchanged and add behaviour topics for Foxglove.

    Adds a ROS 2 BehaviorArray (ζ_c, ζ_d, SLE/SIE, class per agent and frame), a SceneUpdate
    coloured by class, a frame following the traffic (/tf), lane lines where the tracks have
    lanes, style-event markers and the detected events (stylepredict detect) as markers at
    their times, and writes a Foxglove layout that shows them.
    """
    from dataclasses import replace

    from stylepredict.engine.features import EngineParams
    from stylepredict.report.annotate import annotate_log

    params = EngineParams()
    if radius is not None:
        params = replace(params, radius=radius)
    if window is not None:
        params = replace(params, window=window)
    if write_layout and layout is None:
        layout = out.with_name(f"{out.stem}.layout.json")
    from stylepredict.commands.score import model_bundle

    with contextlib.ExitStack() as stack:
        model_dir = stack.enter_context(model_bundle(model))[0] if model is not None else None
        result = annotate_log(
            log,
            out,
            params=params,
            model=model_dir,
            topic=topic,
            frame_id=frame_id,
            layout=layout if write_layout else None,
        )
    typer.echo(
        f"wrote {result.path}: {result.copied} original messages copied, "
        f"{result.behavior_messages} BehaviorArray + {result.scene_messages} SceneUpdate "
        f"messages for {result.agents} agents ({result.predictor}, {result.seconds:.1f} s); "
        f"{result.event_markers} style events, {result.detected_events} detected events, "
        f"{result.lane_lines} lane lines"
    )
    if result.layout is not None:
        typer.echo(
            f"Foxglove layout: {result.layout} (Layouts → Import from file; plots show agent "
            f"{result.agent!r}, click a car to change)"
        )


def foxglove_layout(
    annotated: Path | None = typer.Argument(
        None,
        help="An MCAP written by `stylepredict annotate` (its frame and most aggressive agent "
        "are used); default: the defaults below.",
        exists=True,
        dir_okay=False,
    ),
    agent: str | None = typer.Option(None, "--agent", help="The agent the plots show first."),
    frame_id: str | None = typer.Option(
        None, "--frame-id", help="The tracks' fixed frame (default: the file's, else map)."
    ),
    output: Path | None = typer.Option(
        None, "--out", "-o", help="Write the layout here instead of stdout."
    ),
) -> None:
    """Print the Foxglove layout of annotated logs as JSON.

    A 3D panel following the traffic frame, plots of ζ_c, ζ_d and the SLEs of a selected agent
    (click a car), and the style events; import it in Foxglove with Layouts → Import from file.
    """
    from stylepredict.errors import ConfigError
    from stylepredict.report import foxglove as fx

    meta: dict[str, str] = {}
    if annotated is not None:
        meta = _annotate_metadata(annotated)
    spec = fx.layout(
        agent=agent if agent is not None else meta.get("agent", ""),
        frame_id=frame_id or meta.get("frame_id", "map"),
        traffic_frame=meta.get("traffic_frame", fx.TRAFFIC_FRAME),
    )
    text = spec.to_json() + "\n"
    if output is None:
        typer.echo(text, nl=False)
        return
    try:
        output.parent.mkdir(parents=True, exist_ok=True)
        output.write_text(text)
    except OSError as exc:
        raise ConfigError(f"cannot write {output}: {exc}") from None
    typer.echo(f"wrote {output}", err=True)


def _annotate_metadata(path: Path) -> dict[str, str]:
    """The ``stylepredict.annotate`` metadata record of an annotated MCAP.

    Raises:
        AnnotateError: not an MCAP file, or one ``stylepredict annotate`` did not write.
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    from stylepredict.report.annotate import AnnotateError

    try:
        with open(path, "rb") as fh:
            for record in make_reader(fh).iter_metadata():
                if record.name == "stylepredict.annotate":
                    return dict(record.metadata)
    except (McapError, OSError, ValueError) as exc:
        raise AnnotateError(f"{path}: cannot read as MCAP: {' '.join(str(exc).split())}") from None
    raise AnnotateError(f"{path}: no stylepredict.annotate metadata (annotate it first)")


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    app.command("tables", epilog=TABLES_EXAMPLE)(tables)
    app.command("annotate", epilog=ANNOTATE_EXAMPLE)(annotate)
    app.command("foxglove-layout", epilog=LAYOUT_EXAMPLE)(foxglove_layout)
