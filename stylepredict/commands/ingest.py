"""CLI commands of the ingest area: ``ingest`` (logs/datasets → tracks Parquet) and ``inspect``."""

from __future__ import annotations

from pathlib import Path

import typer

from stylepredict.commands._output import JSON_OPTION

INGEST_EXAMPLE = "Example: stylepredict ingest run.mcap drive.bag rosbag2_dir/ -o tracks.parquet"
INSPECT_EXAMPLE = "Example: stylepredict inspect run.mcap --json"


def _ingest(
    inputs: list[Path] = typer.Argument(
        ...,
        help="MCAP files, ROS 1 .bag files, ROS 2 bag folders, dataset CSVs (Argoverse 1, "
        "INTERACTION, highD, NGSIM) or the generic tracks CSV.",
        exists=True,
    ),
    output: Path = typer.Option(..., "-o", "--output", help="The tracks Parquet file to write."),
    topic: str | None = typer.Option(
        None, "--topic", help="Topic(s) to read, comma-separated (default: the one that fits)."
    ),
    mapping: Path | None = typer.Option(
        None,
        "--mapping",
        help="YAML/TOML file naming the fields of an unknown message type.",
        exists=True,
        dir_okay=False,
    ),
    rate: float = typer.Option(10.0, "--rate", help="Grid rate of the tracks [Hz]."),
    max_gap: float = typer.Option(0.5, "--max-gap", help="Longest gap to interpolate across [s]."),
    accept_partial: bool = typer.Option(
        False, "--accept-partial", help="Keep what truncated logs hold instead of failing them."
    ),
    drop_invalid: bool = typer.Option(
        False, "--drop-invalid", help="Drop (and count) bad rows instead of failing the file."
    ),
    verify_crc: bool = typer.Option(
        True,
        "--verify-crc/--no-verify-crc",
        help="Check every MCAP chunk's CRC (default). --no-verify-crc reads only the needed "
        "part of big chunks: faster topic selection, but corruption may go unnoticed.",
    ),
    as_json: bool = JSON_OPTION,
    strict: bool = typer.Option(
        False, "--strict", help="Fail a file on its first physically implausible sample."
    ),
    limit: list[str] = typer.Option(
        [],
        "--limit",
        help="Override a plausibility limit, NAME=VALUE (e.g. speed_max_mps=120); repeatable. "
        "Limits: stylepredict/schemas/README.md.",
    ),
) -> None:
    """Ingest logs and dataset files into one tracks Parquet file (with episode metadata)."""
    from rich.markup import escape
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn
    from rich.table import Table

    from stylepredict.commands._output import print_json, print_lines, print_table, stderr_console
    from stylepredict.errors import ConfigError, IngestError
    from stylepredict.ingest import ingest_files
    from stylepredict.ingest.mapping import load_mapping
    from stylepredict.safeio import check_output
    from stylepredict.tracks import write_tracks
    from stylepredict.tracks.plausibility import parse_limits, using_limits

    if not (rate > 0):
        raise ConfigError(f"--rate must be positive, got {rate}")
    check_output(output, [*inputs, *([mapping] if mapping is not None else [])])
    err = stderr_console()
    loaded = load_mapping(mapping) if mapping is not None else None
    limits = parse_limits(limit, strict=strict)
    with (
        using_limits(limits),
        Progress(
            TextColumn("[bold]ingest[/]"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.description}"),
            console=err,
            transient=True,
        ) as progress,
    ):
        task = progress.add_task("", total=len(inputs))

        def step(path: Path, _outcome: object) -> None:
            progress.update(task, advance=1, description=path.name)

        batch = ingest_files(
            inputs,
            topic=topic,
            mapping=loaded,
            rate=rate,
            max_gap=max_gap,
            accept_partial=accept_partial,
            on_invalid="drop" if drop_invalid else "raise",
            progress=step,
            verify_crc=verify_crc,
        )
    print_lines(batch.warnings, "bold yellow")
    tracks = batch.tracks
    if tracks.height:
        write_tracks(tracks, output, batch.episodes, inputs=inputs)
    summary = Table(title="ingest summary", show_header=False)
    summary.add_row(
        "files", f"{len(inputs) - len(batch.failures)} read, {len(batch.failures)} failed"
    )
    summary.add_row("episodes", str(len(batch.episodes)))
    n_agents = tracks.select("episode_id", "agent_id").unique().height if tracks.height else 0
    n_frames = tracks.select("episode_id", "frame").unique().height if tracks.height else 0
    summary.add_row("agents", str(n_agents))
    summary.add_row("frames", str(n_frames))
    summary.add_row("rows", str(tracks.height))
    summary.add_row("dropped", batch.report.summary())
    summary.add_row("output", escape(str(output)) if tracks.height else "(nothing written)")
    if as_json:
        print_json(
            {
                "output": output if tracks.height else None,
                "files_read": len(inputs) - len(batch.failures),
                "files_failed": len(batch.failures),
                "episodes": batch.episodes,
                "agents": n_agents,
                "frames": n_frames,
                "rows": tracks.height,
                "dropped": batch.report.summary(),
                "warnings": list(batch.warnings),
                "failures": [
                    {"file": path, "error": f"{type(exc).__name__}: {' '.join(str(exc).split())}"}
                    for path, exc in batch.failures
                ],
            }
        )
    else:
        print_table(summary)
    if batch.failures:
        err.print(f"[bold red]{len(batch.failures)} file(s) failed:[/]")
        print_lines(f"  {type(e).__name__}: {' '.join(str(e).split())}" for _p, e in batch.failures)
        # a StylePredictError becomes `error: ...` and exit status 2 in stylepredict.cli.main
        raise IngestError(f"{len(batch.failures)} of {len(inputs)} input(s) failed (listed above)")


def _inspect(
    log: Path = typer.Argument(
        ..., help="An MCAP file, .bag file or ROS 2 bag folder.", exists=True
    ),
    as_json: bool = JSON_OPTION,
) -> None:
    """List a log's topics, types, message counts, the adapter that reads each, and any
    topic's problem (a bag connection that cannot be read).

    A truncated MCAP lists the complete records before the cut, then fails (exit status 2)
    naming where it ends.
    """
    from rich.markup import escape
    from rich.table import Table

    from stylepredict.commands._output import print_json, print_table
    from stylepredict.ingest import TruncatedLogError, inspect_report

    found = inspect_report(log)
    topics = found.topics
    truncated = None
    if found.truncated_at is not None:
        truncated = TruncatedLogError(
            f"file is truncated at byte {found.truncated_at}: only the "
            f"{sum(t.message_count for t in topics)} complete message(s) before it are counted",
            recovered_messages=sum(t.message_count for t in topics),
            offset=found.truncated_at,
            file=str(log),
        )
    if as_json:
        print_json(
            {
                "log": log,
                "truncated_at": found.truncated_at,
                "topics": [
                    {
                        "topic": t.topic,
                        "type": t.type,
                        "encoding": t.encoding,
                        "messages": t.message_count,
                        "adapter": t.adapter,
                        "problem": t.problem,
                    }
                    for t in topics
                ],
            }
        )
        if truncated is not None:
            raise truncated
        return
    table = Table(title=escape(str(log)))
    with_problems = any(t.problem for t in topics)  # the column only where a topic has one
    columns = ("topic", "type", "encoding", "messages", "adapter")
    for col in (*columns, "problem") if with_problems else columns:
        table.add_column(col, justify="right" if col == "messages" else "left")
    for t in topics:
        row = [t.topic, t.type, t.encoding, str(t.message_count), t.adapter or "-"]
        row += [t.problem or "-"] if with_problems else []
        table.add_row(*map(escape, row))
    print_table(table)
    if truncated is not None:
        # a StylePredictError becomes `error: ...` and exit status 2 in stylepredict.cli.main
        raise truncated


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    app.command("ingest", epilog=INGEST_EXAMPLE)(_ingest)
    app.command("inspect", epilog=INSPECT_EXAMPLE)(_inspect)
