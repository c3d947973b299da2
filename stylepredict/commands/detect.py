"""CLI command of detection: ``detect TRACKS -o EVENTS.parquet``."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import typer


def _first_log_time(path: Path, topics: list[str]) -> int:
    """The earliest log time [ns] of the given topics of an MCAP file (the tracks' t = 0)."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        for _schema, _channel, message in make_reader(fh).iter_messages(
            topics=topics or None, log_time_order=True
        ):
            return int(message.log_time)
    return 0


def register(app: typer.Typer) -> None:
    """Add the ``detect`` command to the app."""

    @app.command(
        "detect",
        epilog="Example: stylepredict detect tracks.parquet -o events.parquet "
        "--detector kinematic --radius 60",
    )
    def detect_cmd(
        tracks: Path = typer.Argument(
            ...,
            help="Tracks Parquet, the generic CSV, or any log/dataset file `ingest` reads.",
        ),
        output: Path = typer.Option(..., "-o", "--output", help="Output events Parquet."),
        detector: str | None = typer.Option(
            None,
            "--detector",
            help="'kinematic' (map-free), 'lanes' (kinematic on lane boundaries learned from "
            "the traffic), 'learned' (trained on simulated scenes) or 'paper' "
            "(default: stylepredict.detection.DEFAULT_DETECTOR, see docs/DETECTION.md).",
        ),
        radius: float | None = typer.Option(
            None, "--radius", "-r", help="Graph radius r [m] (default 60 kinematic, 20 paper)."
        ),
        style: list[str] | None = typer.Option(
            None, "--style", help="Keep only this style (repeatable)."
        ),
        topic: str | None = typer.Option(None, "--topic", help="Topic of a log file."),
        rate: float = typer.Option(10.0, "--rate", help="Grid rate for CSV/log input [Hz]."),
        drop_invalid: bool = typer.Option(
            False,
            "--drop-invalid",
            help="Drop (and count) bad rows (NaN positions, repeated stamps) instead of failing.",
        ),
        features_out: Path | None = typer.Option(
            None, "--features", help="Also write per-agent event features (Parquet)."
        ),
        markers_out: Path | None = typer.Option(
            None,
            "--markers",
            help="Also write the events as Foxglove SceneUpdate markers (MCAP; open it in "
            "Foxglove Studio beside the log).",
        ),
    ) -> None:
        """Detect lane changes, overtakes, weaving and overspeeding → events Parquet (times on
        the input's own clock)."""
        from stylepredict.commands._output import print_drop_report
        from stylepredict.detection import DEFAULT_DETECTOR, detect, on_input_axis
        from stylepredict.detection.features import event_features
        from stylepredict.errors import ConfigError

        if not tracks.exists():
            raise ConfigError(f"{tracks}: no such file")
        t0_ns = 0
        origins: dict[str, float] = {}
        on_invalid: Literal["raise", "drop"] = "drop" if drop_invalid else "raise"
        if markers_out is not None and tracks.suffix.lower() == ".mcap":
            from stylepredict.ingest.core import ingest_file

            ingested = ingest_file(
                tracks, topic=topic, rate=rate, on_invalid=on_invalid, min_agents=1
            )
            df = ingested.tracks
            print_drop_report(ingested.report)
            topics = [t for ep in ingested.episodes for t in ep.topic.split(",") if t]
            t0_ns = _first_log_time(tracks, topics)
        else:
            from stylepredict.ingest import read_input

            # a tracks table, or a log or dataset (NGSIM feet, highD 25 Hz) converted by ingest
            # an episode of one vehicle is no error here: its own kinematics still show events
            df, report, origins = read_input(
                tracks, topic=topic, rate=rate, on_invalid=on_invalid, min_agents=1
            )
            print_drop_report(report)
        events = detect(
            df, detector=detector or DEFAULT_DETECTOR, radius=radius, styles=tuple(style or ())
        )
        output.parent.mkdir(parents=True, exist_ok=True)
        on_input_axis(events, origins).write_parquet(output)
        if features_out is not None:
            features_out.parent.mkdir(parents=True, exist_ok=True)
            event_features(events, df).write_parquet(features_out)
        if markers_out is not None:
            from stylepredict.detection.markers import write_event_markers

            write_event_markers(events, df, markers_out, t0_ns=t0_ns, origins=origins)
        counts = ", ".join(
            f"{n} {s}" for s, n in events.group_by("style").len().sort("style").rows()
        )
        typer.echo(f"wrote {events.height} events ({counts or 'none'}) to {output}")
