"""CLI command of detection: ``detect TRACKS -o EVENTS.parquet``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import typer

if TYPE_CHECKING:
    import polars as pl

    from stylepredict.detection.scoring import EventScore


def _first_log_time(path: Path, topics: list[str]) -> int:
    """The earliest log time [ns] of the given topics of an MCAP file (the tracks' t = 0)."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        for _schema, _channel, message in make_reader(fh).iter_messages(
            topics=topics or None, log_time_order=True
        ):
            return int(message.log_time)
    return 0


def score_rows(
    tracks: pl.DataFrame,
    events: dict[str, pl.DataFrame],
    confirmed: pl.DataFrame,
    ambiguous: pl.DataFrame,
) -> list[tuple[str, EventScore]]:
    """Every detector's score on every style of the references (``score_events``).

    Args:
        tracks: the tracks the events were detected on.
        events: the events of each detector (on the tracks' clock).
        confirmed: the reference events (on the tracks' clock).
        ambiguous: references that are neither true nor false.

    Returns:
        ``(detector, score)`` per detector and style of the references.
    """
    from stylepredict.detection.scoring import score_events

    return [
        (name, score_events(ev, confirmed, tracks, style, ambiguous=ambiguous))
        for name, ev, style in _cells(events, confirmed)
    ]


def _cells(
    events: dict[str, pl.DataFrame], confirmed: pl.DataFrame
) -> list[tuple[str, pl.DataFrame, str]]:
    """(detector, events, style) for every detector and every style of the references, in
    ``EVENT_STYLES`` order: what the scores and the matches are computed over."""
    from stylepredict.detection.schema import EVENT_STYLES

    present = set(confirmed["style"].to_list())
    return [
        (name, ev, style)
        for name, ev in events.items()
        for style in EVENT_STYLES
        if style in present
    ]


def match_rows(
    tracks: pl.DataFrame,
    events: dict[str, pl.DataFrame],
    confirmed: pl.DataFrame,
    ambiguous: pl.DataFrame,
    origins: dict[str, float],
) -> pl.DataFrame:
    """``match_events`` of every detector and style that ``score_rows`` scores, with a
    ``detector`` column first and the times on the input's clock (``origins``)."""
    import polars as pl

    from stylepredict.detection.schema import shift_by_origin
    from stylepredict.detection.scoring import MATCH_SCHEMA, match_events

    parts = [
        match_events(ev, confirmed, tracks, style, ambiguous=ambiguous).select(
            pl.lit(name).alias("detector"), pl.all()
        )
        for name, ev, style in _cells(events, confirmed)
    ]
    table = (
        pl.concat(parts)
        if parts
        else pl.DataFrame(schema={"detector": pl.String(), **MATCH_SCHEMA})
    )
    return shift_by_origin(table, origins, ("t_ref", "t_detect"), +1.0)


def _outcome_counts(table: pl.DataFrame) -> str:
    """``references: 2 found, 1 none; detections: 2 true, 1 false`` of a matches table."""
    from stylepredict.detection.scoring import (
        AMBIGUOUS,
        FALSE,
        FOUND,
        NONE,
        OUTSIDE,
        TRUE,
    )

    counts = dict(((k, o), n) for k, o, n in table.group_by("kind", "outcome").len().rows())
    parts = []
    for kind, outcomes in (
        ("reference", (FOUND, OUTSIDE, NONE)),
        ("detection", (TRUE, AMBIGUOUS, FALSE)),
    ):
        got = [f"{counts[kind, o]} {o}" for o in outcomes if (kind, o) in counts]
        if got:
            parts.append(f"{kind}s: {', '.join(got)}")
    return "; ".join(parts) or "none"


def _write_table(table: pl.DataFrame, path: Path, inputs: tuple[Path, ...]) -> None:
    """``table`` as Parquet where the path ends in ``.parquet`` or ``.pq``, else as CSV
    (atomically)."""
    from stylepredict.safeio import write_parquet, write_with

    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() in (".parquet", ".pq"):
        write_parquet(table, path, inputs)
    else:
        write_with(path, table.write_csv, inputs)


MIRROR_MIN_PAIRS = 5  # found references stating a side before disagreement suggests mirroring
MIRROR_MAX_AGREEMENT = 0.2  # [-] at most this share agreeing: the sides look swapped


def _mirrored_hint(scores: list[tuple[str, EventScore]]) -> str | None:
    """A note when a detector's sides disagree with the references' almost always: the timing
    is right but left and right are swapped, as in a left-handed frame (image axes, y down)."""
    for name, s in scores:
        if s.n_direction >= MIRROR_MIN_PAIRS and s.direction_agreement <= MIRROR_MAX_AGREEMENT:
            agree = round(s.direction_agreement * s.n_direction)
            return (
                f"note: the {s.style} sides of {name} agree with the references' for only "
                f"{agree} of {s.n_direction}: are the tracks' axes mirrored (y down, as in image "
                "coordinates)? The detectors read x, y as a right-handed frame: left is "
                "counter-clockwise."
            )
    return None


def _json_row(name: str, score: EventScore) -> dict[str, Any]:
    """One score as JSON-ready data: ``detector``, the ``EventScore`` fields, ``score_counts``
    and the Wilson intervals as ``recall_ci`` / ``precision_ci``."""
    from stylepredict.detection.scoring import score_counts, score_intervals

    ci = score_intervals(score)
    return {
        "detector": name,
        **score.as_dict(),
        **score_counts(score),
        "recall_ci": list(ci["recall_ci"]),
        "precision_ci": list(ci["precision_ci"]),
    }


def _score_table(scores: list[tuple[str, EventScore]], references: str, n_ambiguous: int) -> Any:
    """The scores as a rich table (``print_table`` prints it as Markdown into a pipe)."""
    from rich.markup import escape
    from rich.table import Table

    from stylepredict.detection.scoring import direction_cell, score_cells

    def f(v: float) -> str:
        """A figure; NaN (nothing to score) as a dash."""
        return f"{v:.2f}" if math.isfinite(v) else ("inf" if v == math.inf else "–")

    table = Table(
        title=escape(
            f"Detections against {references} (recall within ±1 s, precision within "
            "±1.5 s, Wilson 95 % intervals; chance on the same windows"
            + (
                f"; {n_ambiguous} unconfirmed references neither true nor false"
                if n_ambiguous
                else ""
            )
            + ")"
        )
    )
    for header in (
        "detector",
        "style",
        "refs",
        "detections",
        "recall ±1 s [95 % CI]",
        "precision ±1.5 s [95 % CI]",
        "median |dt| [s]",
        "matched [s]",
        "random frame: recall / median [s]",
        "window centre: recall / median [s]",
        "random precision",
        "direction agrees",
    ):
        table.add_column(escape(header))
    for name, s in scores:
        recall, precision = score_cells(s)
        cells = (
            name,
            s.style,
            str(s.n_reference),
            str(s.n_detected),
            recall,
            precision,
            f(s.median_abs_dt),
            f(s.median_abs_dt_matched),
            f"{f(s.recall_random)} / {f(s.median_abs_dt_random)}",
            f"{f(s.recall_centre)} / {f(s.median_abs_dt_centre)}",
            f(s.precision_random),
            direction_cell(s),
        )
        table.add_row(*(escape(c) for c in cells))
    return table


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
        speed_limit: float | None = typer.Option(
            None,
            "--speed-limit",
            help="Posted speed limit [m/s] for overspeeding (kinematic, lanes, learned; the "
            "paper detector has none, also in --compare's rows; without it, overspeeding is "
            "relative to the neighbours' speed).",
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
        references: Path | None = typer.Option(
            None,
            "--references",
            help="Score the events against these reference events and print recall, "
            "precision and timing beside chance (CSV or Parquet: episode_id, agent_id, t_cross "
            "[s, on the clock of the events file's t]; optional t_start, t_end, style, "
            "confirmed; see docs/DETECTION.md, Scoring).",
        ),
        lane_references: bool = typer.Option(
            False,
            "--lane-references",
            help="Score the events against the lane changes of the input's own lane ids "
            "instead of a --references file (NGSIM Lane_ID, highD laneId, a lane column; "
            "changes less than 1 s apart are one, and ambiguous if they end in the lane they "
            "left).",
        ),
        compare: bool = typer.Option(
            False,
            "--compare",
            help="With --references or --lane-references: also run and score every other "
            "detector (the events file holds the chosen detector's).",
        ),
        scores_out: Path | None = typer.Option(
            None,
            "--scores",
            help="With --references or --lane-references: also write the scores as JSON.",
        ),
        track: bool = typer.Option(
            False,
            "--track/--no-track",
            help="With --references or --lane-references: also log the scores to MLflow "
            "(experiment stylepredict-detect; $MLFLOW_TRACKING_URI, default SQLite in this "
            "folder).",
        ),
        matches_out: Path | None = typer.Option(
            None,
            "--matches",
            help="With --references or --lane-references: also write what the scores count, "
            "one row per detector and reference (the detection it is matched with: found, "
            "outside or none) and per detection (its nearest reference: true, ambiguous or "
            "false); times on the events file's clock (CSV, or Parquet by its suffix).",
        ),
        plot_out: Path | None = typer.Option(
            None,
            "--plot",
            help="With --references or --lane-references: also draw each detector's timing "
            "against the references (PNG: t_detect − t_ref per reference, the ±1 s band, the "
            "random frame's median).",
        ),
    ) -> None:
        """Detect lane changes, overtakes, weaving and overspeeding → events Parquet (times on
        the input's own clock)."""
        from stylepredict.commands._output import print_drop_report, print_warnings
        from stylepredict.detection import DEFAULT_DETECTOR, detect, on_input_axis
        from stylepredict.detection.features import event_features
        from stylepredict.errors import ConfigError

        if not tracks.exists():
            raise ConfigError(f"{tracks}: no such file")
        if references is not None and lane_references:
            raise ConfigError("--references and --lane-references: give one of them")
        scored = references is not None or lane_references
        extras = (scores_out, plot_out, matches_out)
        if not scored and (compare or track or any(x is not None for x in extras)):
            raise ConfigError(
                "--compare, --scores, --matches, --plot and --track need --references or "
                "--lane-references"
            )
        if references is not None and not references.exists():
            raise ConfigError(f"{references}: no such file")
        from stylepredict.safeio import check_outputs

        read_from = (tracks,) if references is None else (tracks, references)
        check_outputs(  # before any work: no output replaces an input or another output
            (
                ("-o", output),
                ("--features", features_out),
                ("--markers", markers_out),
                ("--scores", scores_out),
                ("--plot", plot_out),
                ("--matches", matches_out),
            ),
            read_from,
        )
        chosen = detector or DEFAULT_DETECTOR
        params = None
        if speed_limit is not None:  # checked before the tracks are read
            from stylepredict.detection.api import DetectParams
            from stylepredict.detection.overspeeding import OverspeedingParams

            if not 0 < speed_limit < float("inf"):
                raise ConfigError(f"--speed-limit must be a speed > 0 m/s, got {speed_limit}")
            if chosen == "paper":
                raise ConfigError(
                    "--speed-limit: the paper detector reads overspeeding off its SLE, with no "
                    "limit; choose --detector kinematic, lanes or learned"
                )
            params = DetectParams(overspeeding=OverspeedingParams(speed_limit=speed_limit))
        t0_ns = 0
        origins: dict[str, float] = {}
        on_invalid: Literal["raise", "drop"] = "drop" if drop_invalid else "raise"
        if markers_out is not None and tracks.suffix.lower() == ".mcap":
            from stylepredict.ingest.core import ingest_file

            ingested = ingest_file(
                tracks, topic=topic, rate=rate, on_invalid=on_invalid, min_agents=1
            )
            df = ingested.tracks
            print_warnings(ingested.warnings)
            print_drop_report(ingested.report)
            topics = [t for ep in ingested.episodes for t in ep.topic.split(",") if t]
            t0_ns = _first_log_time(tracks, topics)
        else:
            from stylepredict.ingest import read_input

            # a tracks table, or a log or dataset (NGSIM feet, highD 25 Hz) converted by ingest
            # an episode of one vehicle is no error here: its own kinematics still show events
            df, report, origins, read_warnings = read_input(
                tracks, topic=topic, rate=rate, on_invalid=on_invalid, min_agents=1
            )
            print_warnings(read_warnings)
            print_drop_report(report)
        refs, label = None, ""
        if references is not None:  # read before detecting: a bad file fails fast
            refs = _read_references(references, df, origins, tuple(style or ()))
            label = references.name
        elif lane_references:
            refs = _lane_references(df, tuple(style or ()), tracks)
            label = f"the lane ids of {tracks.name}"
            typer.echo(
                f"{refs[0].height} lane changes in the lane ids, and {refs[1].height} ambiguous "
                "changes (undone within 1 s, or across missing frames)"
            )
        kept = tuple(style or ())
        events = detect(df, detector=chosen, radius=radius, styles=kept, params=params)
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
        if refs is not None:
            from stylepredict.commands._output import dumps, print_table
            from stylepredict.detection import DETECTORS
            from stylepredict.safeio import write_text

            runs = {chosen: events}
            for other in DETECTORS if compare else ():
                if other != chosen:
                    runs[other] = detect(
                        df, detector=other, radius=radius, styles=kept, params=params
                    )
            scores = score_rows(df, runs, *refs)
            print_table(_score_table(scores, label, refs[1].height))
            if (hint := _mirrored_hint(scores)) is not None:
                typer.echo(hint)
            source = str(references) if references is not None else "lane ids"
            if scores_out is not None:
                rows = [_json_row(name, score) for name, score in scores]
                payload = {"tracks": str(tracks), "references": source, "scores": rows}
                write_text(dumps(payload) + "\n", scores_out, inputs=read_from)
            if matches_out is not None:
                table = match_rows(df, runs, *refs, origins)
                _write_table(table, matches_out, read_from)
                over = f"{len(runs)} detectors, " if len(runs) > 1 else ""
                counts = _outcome_counts(table)
                typer.echo(f"wrote the matches ({over}{counts}) to {matches_out}")
            if plot_out is not None:
                _plot_timing(plot_out, df, runs, refs[0], scores, label)
                typer.echo(f"wrote the timing plot to {plot_out}")
            if track:
                run_name = references.stem if references is not None else f"{tracks.stem}-lanes"
                info = _track_scores(
                    tracks,
                    source,
                    run_name,
                    scores,
                    radius,
                    tuple(style or ()),
                    scores_out,
                    plot_out,
                )
                typer.echo(f"tracked as MLflow run {info['run_id']} ({info['tracking_uri']})")


def _track_scores(
    tracks: Path,
    references: str,
    run_name: str,
    scores: list[tuple[str, EventScore]],
    radius: float | None,
    styles: tuple[str, ...],
    scores_out: Path | None,
    plot_out: Path | None,
) -> dict[str, str]:
    """Log the scores as one MLflow run of ``stylepredict-detect``: every figure of every
    (detector, style) as a metric ``<detector>.<style>.<figure>``, the rows as a table, and
    the JSON and the plot where they were written."""
    import polars as pl

    from stylepredict.tracking import log_run

    rows = [_json_row(name, score) for name, score in scores]
    metrics: dict[str, Any] = {}
    for row in rows:
        prefix = f"{row['detector']}.{row['style']}"
        for key, value in row.items():
            if isinstance(value, int | float) and not isinstance(value, bool):
                metrics[f"{prefix}.{key}"] = value
        for key in ("recall_ci", "precision_ci"):
            low, high = row[key]
            metrics[f"{prefix}.{key}_low"], metrics[f"{prefix}.{key}_high"] = low, high
    flat = [
        {k: (v if not isinstance(v, list) else f"[{v[0]}, {v[1]}]") for k, v in row.items()}
        for row in rows
    ]
    files = {
        folder: path
        for folder, path in (("scores", scores_out), ("plots", plot_out))
        if path is not None
    }
    return log_run(
        "detect",
        f"detect-{run_name}",
        {
            "tracks": str(tracks),
            "references": references,
            "detectors": ",".join(dict.fromkeys(name for name, _ in scores)),
            "styles": ",".join(styles) or "all",
            "radius": radius if radius is not None else "default",
        },
        metrics,
        tables={"scores": pl.DataFrame(flat, infer_schema_length=None)},
        files=files,
    )


def _plot_timing(
    path: Path,
    tracks: pl.DataFrame,
    runs: dict[str, pl.DataFrame],
    confirmed: pl.DataFrame,
    scores: list[tuple[str, EventScore]],
    references: str,
) -> None:
    """The timing figure of every scored (detector, style) (``figure_detection_timing``)."""
    from stylepredict.detection.scoring import nearest_offsets
    from stylepredict.report.figures import figure_detection_timing

    offsets: dict[str, dict[str, Any]] = {}
    random_median: dict[str, float] = {}
    for name, score in scores:
        style = score.style
        offsets.setdefault(style, {})[name] = nearest_offsets(runs[name], confirmed, tracks, style)
        random_median[style] = score.median_abs_dt_random
    figure_detection_timing(offsets, random_median, path, title=f"Detections against {references}")


def _lane_references(
    tracks: pl.DataFrame, styles: tuple[str, ...], path: Path
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """The lane changes of the tracks' own lane ids (``lane_column_references``), if the
    styles detected include lane changes."""
    from stylepredict.detection.reference import lane_column_references
    from stylepredict.detection.schema import LANE_CHANGE
    from stylepredict.errors import ConfigError

    if styles and LANE_CHANGE not in styles:
        raise ConfigError("--lane-references scores lane changes: add --style lane_change")
    try:
        confirmed, ambiguous = lane_column_references(tracks)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
    if confirmed.height == 0:
        raise ConfigError(
            f"{path}: no lane changes in the lane ids to score against ({ambiguous.height} "
            "ambiguous changes: undone within 1 s, or across missing frames)"
        )
    return confirmed, ambiguous


def _read_references(
    path: Path, tracks: pl.DataFrame, origins: dict[str, float], styles: tuple[str, ...]
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """The confirmed and ambiguous references of ``path`` on the tracks' clock, of the styles
    detected (``styles``; empty: all), every one of them on a track of ``tracks``."""
    import polars as pl

    from stylepredict.detection.reference import (
        read_references,
        references_off_their_tracks,
        references_on_tracks_axis,
        unmatched_references,
    )
    from stylepredict.errors import ConfigError

    episodes = tracks["episode_id"].unique().to_list()
    default = episodes[0] if len(episodes) == 1 else None
    confirmed, ambiguous = (
        references_on_tracks_axis(r, origins)
        for r in read_references(path, default_episode=default, with_rows=True)
    )
    every = pl.concat([confirmed, ambiguous])  # each check reads the tracks once
    for off, what in (
        (unmatched_references(every, tracks), "names an agent the tracks do not hold"),
        (
            references_off_their_tracks(every, tracks),
            "lies more than 2 s outside its agent's track: are its times on the clock of "
            "the events file's t (docs/DETECTION.md, Scoring)?",
        ),
    ):
        if off.height:
            first = off.sort("row").row(0, named=True)
            more = f" ({off.height - 1} more)" if off.height > 1 else ""
            raise ConfigError(
                f"{path}: row {first['row']}: the reference of episode "
                f"{first['episode_id']!r}, agent {first['agent_id']!r} {what}{more}"
            )
    if styles:
        confirmed, ambiguous = (
            r.filter(pl.col("style").is_in(styles)) for r in (confirmed, ambiguous)
        )
    if confirmed.height == 0:
        kept = f" of the styles detected ({', '.join(styles)})" if styles else ""
        raise ConfigError(f"{path}: no confirmed reference events{kept} to score against")
    return confirmed.drop("row"), ambiguous.drop("row")
