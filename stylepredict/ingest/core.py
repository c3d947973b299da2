"""The ingest front door: a log or dataset file → the tracks table with episode metadata.

``ingest_file`` opens a log (MCAP, ROS 1 bag, ROS 2 bag) or a dataset CSV, picks the topic and
adapter, decodes the selected topics only, moves observations from moving frames into the fixed
frame, and hands the asynchronous observations to ``stylepredict.tracks.resample``; of the
checks of ``validate_tracks`` its output needs only ``check_agent_counts``. ``ingest_files``
does that for many files, collecting failures instead of stopping. Every failure is an
``IngestError`` subclass naming file, topic, message index and field.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import polars as pl

from stylepredict.errors import IngestError, TracksError
from stylepredict.ingest.decode import (
    ID_FIELDS,
    _decode_all,
    _FastTopic,
    message_stamps,
    observations_frame,
    repeated_id_text,
)
from stylepredict.ingest.errors import (
    CorruptLogError,
    InvalidTracksError,
    NoTopicError,
    RepeatedIdError,
    TruncatedLogError,
    UnknownFormatError,
)
from stylepredict.ingest.results import BatchResult, IngestResult
from stylepredict.ingest.selection import _adapter_name, _select
from stylepredict.ingest.sources import LogInspection, TopicInfo, has_log_magic, open_log
from stylepredict.tracks import (
    DEFAULT_MAX_GAP_S,
    DEFAULT_RATE_HZ,
    DropReport,
    EpisodeMeta,
    OnInvalid,
    check_agent_counts,
    content_hash,
    empty_tracks,
    resample,
)

METADATA_NAME = "stylepredict"  # MCAP metadata record written by write_tracks_mcap
LOG_SUFFIXES = (".mcap", ".bag", ".db3")
DATASET_SUFFIXES = (".csv", ".txt")


def _finish(
    raw: pl.DataFrame,
    episode_id: str,
    *,
    file: str,
    rate: float,
    max_gap: float,
    on_invalid: OnInvalid,
    report: DropReport,
    min_agents: int = 2,
) -> pl.DataFrame:
    """``stamp_ns`` → ``t`` from the episode's first stamp; resample; validate."""
    if raw.height == 0:
        raise InvalidTracksError("no observations in the selected topic(s)", file=file)
    t0 = int(raw["stamp_ns"].min())  # type: ignore[arg-type]
    raw = raw.with_columns(
        ((pl.col("stamp_ns") - t0).cast(pl.Float64) / 1e9).alias("t"),
        pl.lit(episode_id).alias("episode_id"),
    ).drop("stamp_ns")
    try:
        tracks, rep = resample(
            raw,
            rate=rate,
            max_gap=max_gap,
            source=file,
            on_invalid=on_invalid,
            t0={episode_id: 0.0},
        )
        report.merge(rep)
        # resample's output is on its grid, sorted and without duplicates by construction
        # (tests/ingest/test_fast_paths.py: it passes validate_tracks unchanged); what is left
        # to check is the number of agents
        tracks = check_agent_counts(
            tracks, min_agents, source=file, on_invalid=on_invalid, report=report
        )
    except TracksError as exc:
        raise InvalidTracksError(str(exc), file=None) from exc
    return tracks


#: A topic's first or last message stamped further than this many median message intervals
#: (and further than the interpolation gap) from its neighbour is an absurd stamp, dropped.
EDGE_STAMP_GAP_INTERVALS = 20
#: The raw table's ``message`` column holds ``topic number << MESSAGE_TOPIC_SHIFT | index``.
MESSAGE_TOPIC_SHIFT = 40


def _check_stamps(
    raw: pl.DataFrame,
    *,
    file: str,
    topic: str,
    max_gap: float,
    on_invalid: OnInvalid,
    report: DropReport,
    topics: Sequence[str] = (),
) -> tuple[pl.DataFrame, str | None]:
    """Stamps that a damaged or swapped header leaves behind, before the plausibility check
    (whose drops could hide a swap).

    - An agent listed twice in one message (rows of one ``message``, when the table has that
      column: the batch decoder's rows; the per-message path refuses them as it decodes).
    - An agent's stamp earlier than its previous one in the order the log delivered them:
      raised (``on_invalid="raise"``) or counted.
    - The first or last message stamped far from its neighbour (``EDGE_STAMP_GAP_INTERVALS``
      median intervals and more than ``max_gap``): a flipped bit in its seconds; dropped and
      named in a warning (in the middle of a log such a stamp goes backwards somewhere).

    Returns:
        The observations left, and the warning (or None).

    Raises:
        RepeatedIdError: an agent id twice in one message.
        InvalidTracksError: a stamp going backwards, with ``on_invalid="raise"``.
    """
    from stylepredict.tracks._codes import first_appearance_codes  # (numba: loaded lazily)

    # each agent's rows in the log's order (a stable sort of its codes), and their steps
    agents = first_appearance_codes(raw["agent_id"])
    by_agent = np.argsort(agents.codes, kind="stable")
    same_agent = np.diff(agents.codes[by_agent]) == 0
    if "message" in raw.columns:
        # the rows of one message are adjacent in the log's order, so also in each agent's
        message = raw["message"].to_numpy()
        again = np.flatnonzero(same_agent & (np.diff(message[by_agent]) == 0))
        if again.size:
            _repeated_id(raw, message, by_agent, again, file, topic, topics)
    stamp = raw["stamp_ns"].to_physical().to_numpy()[by_agent]  # (compared: unsigned works)
    back = np.flatnonzero((stamp[1:] < stamp[:-1]) & same_agent)
    if back.size:
        rows = by_agent[back + 1]  # the rows stamped before their agent's previous row
        first = int(rows.min())
        k = int(back[np.argmin(rows)])
        dt = int(stamp[k + 1]) - int(stamp[k])
        if on_invalid == "raise":
            raise InvalidTracksError(
                f"time goes backwards in the log's order: agent {raw['agent_id'][first]!r} at "
                f"observation {first} is stamped {-dt / 1e9:.6g} s before "
                "its previous observation (a damaged or swapped header stamp?)",
                file=file,
                topic=topic,
            )
        report.add("stamps out of order (re-sorted)", int(back.size))
    stamps = raw["stamp_ns"].unique().sort().to_numpy()
    if len(stamps) < 3:
        return raw, None
    gaps = np.diff(stamps)
    limit = max(max_gap * 1e9, EDGE_STAMP_GAP_INTERVALS * float(np.median(gaps)))
    absurd = [int(stamps[0])] if gaps[0] > limit else []
    absurd += [int(stamps[-1])] if gaps[-1] > limit else []
    if not absurd:
        return raw, None
    drop = raw["stamp_ns"].is_in(absurd)
    n = int(drop.sum())
    named = ", ".join(
        f"{(a - int(stamps[1 if a == stamps[0] else -2])) / 1e9:+.6g} s" for a in absurd
    )
    text = (
        f"WARNING file {file}, topic {topic}: dropped {n} observation(s) of the "
        f"{'first' if absurd[0] == stamps[0] else 'last'} message(s) whose stamp lies "
        f"{named} from its neighbour's (more than {limit / 1e9:.3g} s: a damaged stamp)"
    )
    report.add("absurd stamps", n, text)
    return raw.filter(~drop), text


def _repeated_id(
    raw: pl.DataFrame,
    message: np.ndarray,
    by_agent: np.ndarray,
    again: np.ndarray,
    file: str,
    topic: str,
    topics: Sequence[str],
) -> None:
    """Raise RepeatedIdError for the earliest row that repeats an agent of its message."""
    rows = by_agent[again + 1]
    row = int(rows.min())
    first_row = int(by_agent[again[np.argmin(rows)]])
    key = int(message[row])
    start = int(np.flatnonzero(message == key)[0])  # the message's first row (rows are whole)
    index = key & ((1 << MESSAGE_TOPIC_SHIFT) - 1)
    number = key >> MESSAGE_TOPIC_SHIFT
    fld, text = repeated_id_text(
        raw["agent_id"][row], first_row - start, row - start, ID_FIELDS["tracked_agent_array"]
    )
    raise RepeatedIdError(
        text,
        file=file,
        topic=topics[number] if number < len(topics) else topic,
        message_index=index,
        field=fld,
    )


def ingest_log(
    path: Path,
    *,
    topic: str | Sequence[str] | None = None,
    mapping: Any | None = None,
    rate: float = DEFAULT_RATE_HZ,
    max_gap: float = DEFAULT_MAX_GAP_S,
    accept_partial: bool = False,
    on_invalid: OnInvalid = "raise",
    verify_crc: bool = True,
    min_agents: int = 2,
) -> IngestResult:
    """Ingest one log (MCAP, ROS 1 bag, ROS 2 bag); see ``ingest_file``."""
    file = str(path)
    report = DropReport()
    log = open_log(path, verify_crcs=verify_crc)
    try:
        try:
            sel = _select(log, topic, mapping, file)
        except NoTopicError:
            if log.truncated_at is None:
                raise
            raise TruncatedLogError(
                f"file is truncated at byte {log.truncated_at}, before any complete message "
                "(or schema) of a topic an adapter reads; nothing to recover",
                offset=log.truncated_at,
                file=file,
            ) from None
        obs, tree, msg_episode_ids, n_msgs, pose_warnings = _decode_all(log, sel, file)
        warnings = [*log.warnings, *sel.warnings, *pose_warnings]
        if log.truncated_at is not None:
            recovered = sum(len(o) for o in obs.values())
            n_obj = sum(
                o.n_messages if isinstance(o, _FastTopic) else len(o.log_time_ns)
                for o in obs.values()
            )
            text = (
                f"file is truncated at byte {log.truncated_at}: recovered {n_obj} complete "
                f"message(s) ({recovered} observations) of topic(s) "
                f"{', '.join(t for t, _f, _n in sel.objects)}"
            )
            if not accept_partial:
                raise TruncatedLogError(
                    text + "; pass --accept-partial (accept_partial=True) to keep them",
                    recovered_messages=n_obj,
                    offset=log.truncated_at,
                    file=file,
                )
            warnings = [w for w in warnings if "truncated" not in w]
            warnings.append(f"WARNING {file}: {text} (accepted as partial)")
        meta = log.metadata.get(METADATA_NAME, {})
        episode_id = meta.get("episode_id") or (
            next(iter(msg_episode_ids)) if len(msg_episode_ids) == 1 else ""
        )
        episode_id = episode_id or (path.name if path.is_dir() else path.stem)
        topic_names = [t for t, _f, _n in sel.objects]
        from stylepredict.ingest.stamp_clock import check_stamp_clock

        for t, o in obs.items():
            clock_warning = check_stamp_clock(
                *(o.message_stamps() if isinstance(o, _FastTopic) else message_stamps(o)),
                file=file,
                topic=t,
                field=_stamp_field(t, sel),
                on_invalid=on_invalid,
            )
            warnings += [clock_warning] if clock_warning else []
        pieces = [
            _numbered(
                o.frame()
                if isinstance(o, _FastTopic)
                else observations_frame(o, tree, file, t, report),
                topic_names.index(t),
            )
            for t, o in obs.items()
            if len(o)
        ]
        if not pieces:
            raise InvalidTracksError(
                f"the selected topic(s) hold no observations ({n_msgs} message(s) read)",
                file=file,
                topic=",".join(obs),
            )
        raw = pl.concat(pieces)
        raw, stamp_warning = _check_stamps(
            raw,
            file=file,
            topic=",".join(t for t, _f, _n in sel.objects),
            max_gap=max_gap,
            on_invalid=on_invalid,
            report=report,
            topics=topic_names,
        )
        raw = raw.drop("message")
        warnings += [stamp_warning] if stamp_warning else []
        from stylepredict.tracks.plausibility import check_observations

        checked = check_observations(
            raw, file=file, topic=",".join(t for t, _f, _n in sel.objects), time_col="stamp_ns"
        )
        raw = checked.frame
        report.add("implausible samples", checked.dropped, checked.warning or None)
        warnings += [checked.warning] if checked.warning else []
        first_stamp_ns = int(raw["stamp_ns"].min())  # type: ignore[arg-type]
        tracks = _finish(
            raw,
            episode_id,
            file=file,
            rate=rate,
            max_gap=max_gap,
            on_invalid=on_invalid,
            report=report,
            min_agents=min_agents,
        )
        fingerprint = log.fingerprint()
        read_stats = log.read_stats()
    finally:
        log.close()
    topics = ",".join(t for t, _f, _n in sel.objects)
    ep = EpisodeMeta(
        episode_id=episode_id,
        rate_hz=rate,
        source_file=file,
        topic=topics,
        content_hash=fingerprint or content_hash(path),
        extra={
            "adapter": ",".join(sorted({n for _t, _f, n in sel.objects})),
            "truncated": log.truncated_at is not None,
            "content_hash_kind": "mcap-framing-sha256" if fingerprint else "sha256",
            # t = 0 of the tracks is this stamp [ns]: lets annotations line up with the log
            "t0_ns": first_stamp_ns,
            **read_stats,
            **({"metadata": dict(meta)} if meta else {}),
        },
    )
    return IngestResult(tracks, [ep], report, warnings)


def _numbered(piece: pl.DataFrame, topic_number: int) -> pl.DataFrame:
    """A topic's raw rows with the topic's number in their ``message`` keys."""
    if topic_number == 0:
        return piece
    return piece.with_columns(pl.col("message") + (topic_number << MESSAGE_TOPIC_SHIFT))


def _stamp_field(topic: str, sel: Any) -> str:
    """The field path of a topic's message stamps, for ``check_stamp_clock``'s errors."""
    fn, name = next((f, n) for t, f, n in sel.objects if t == topic)
    if name == "scene_update":
        return "entities[].timestamp"
    if name == "mapping":
        return str(getattr(getattr(fn, "__self__", None), "text", {}).get("stamp", "stamp"))
    return "header.stamp"


def ingest_file(
    path: str | Path,
    *,
    topic: str | Sequence[str] | None = None,
    mapping: str | Path | Any | None = None,
    rate: float = DEFAULT_RATE_HZ,
    max_gap: float = DEFAULT_MAX_GAP_S,
    accept_partial: bool = False,
    on_invalid: OnInvalid = "raise",
    verify_crc: bool = True,
    min_agents: int = 2,
) -> IngestResult:
    """Read one log or dataset file into the tracks table.

    Args:
        path: an MCAP file, a ROS 1 ``.bag``, a ROS 2 bag folder (or bare ``.db3``), or a
            dataset CSV (Argoverse 1, INTERACTION, highD, NGSIM, or the generic tracks CSV).
        topic: the topic(s) to read (a name, comma-separated names, or a list); default: the
            one topic an adapter fits.
        mapping: a user mapping file (YAML/TOML) or a loaded ``Mapping`` for an unknown type.
        rate: grid rate [Hz].
        max_gap: longest gap [s] to interpolate across.
        accept_partial: keep what a truncated log holds (with a warning) instead of failing.
        on_invalid: ``"raise"`` on bad rows, or ``"drop"`` them and count them in the report.
        verify_crc: read every MCAP chunk that holds a selected message whole, so that its
            CRC is checked (default: without it, single-byte flips inside compressed chunks
            mostly decode silently into wrong values). ``False`` trades that check for speed:
            a big chunk whose selected messages all lie in its first part (small messages
            sharing a chunk with e.g. a point cloud) is read only up to them, and its CRC,
            which covers every byte, is not checked; the episode's
            ``extra["chunks_read_in_part"]`` counts such chunks.
        min_agents: episodes with fewer agents are an error (or dropped); the traffic graph
            needs 2, ``detect`` takes 1.

    Returns:
        An ``IngestResult`` (tracks, episodes, report, warnings).

    Raises:
        IngestError: a subclass naming file, topic, message index and field.
    """
    path = Path(path)
    file = str(path)
    if not path.exists():
        raise UnknownFormatError("no such file or folder", file=file)
    from stylepredict.ingest.preflight import preflight_input

    preflight_input(path)
    if mapping is not None and not hasattr(mapping, "adapter"):
        from stylepredict.ingest.mapping import load_mapping

        mapping = load_mapping(mapping)
    try:
        # a log by its name or by its first bytes (an MCAP or ROS 1 bag named .csv, .log, …)
        is_log = path.is_dir() or path.suffix.lower() in LOG_SUFFIXES or has_log_magic(path)
        if not is_log and path.suffix.lower() in DATASET_SUFFIXES:
            from stylepredict.ingest.datasets import ingest_dataset

            return ingest_dataset(
                path, rate=rate, max_gap=max_gap, on_invalid=on_invalid, min_agents=min_agents
            )
        if not is_log:
            from stylepredict.ingest.datasets import GZIP_MAGIC, gzip_error

            with open(path, "rb") as fh:
                magic = fh.read(16)
            if magic.startswith(GZIP_MAGIC) and path.suffix.lower() == ".gz":
                raise gzip_error(path)  # a .csv.gz (or a gzipped log): not read compressed
        if is_log:
            return ingest_log(
                path,
                topic=topic,
                mapping=mapping,
                rate=rate,
                max_gap=max_gap,
                accept_partial=accept_partial,
                on_invalid=on_invalid,
                verify_crc=verify_crc,
                min_agents=min_agents,
            )
    except IngestError:
        raise
    except TracksError as exc:
        raise InvalidTracksError(str(exc)) from exc
    except (OSError, MemoryError, RecursionError) as exc:
        raise CorruptLogError(f"cannot read: {type(exc).__name__}: {exc}", file=file) from exc
    raise UnknownFormatError(
        f"unknown input format {path.suffix!r} (expected .mcap, .bag, a ROS 2 bag folder, "
        ".db3 or a dataset .csv)",
        file=file,
    )


TRACKS_TABLE_SUFFIXES = (".parquet", ".pq", ".csv")


def is_tracks_table(path: Path) -> bool:
    """A file named as a tracks table (``TRACKS_TABLE_SUFFIXES``) that is no log by its first
    bytes (an MCAP or ROS 1 bag named ``.csv`` is read as the log it is)."""
    return (
        path.is_file() and path.suffix.lower() in TRACKS_TABLE_SUFFIXES and not has_log_magic(path)
    )


class InputTracks(NamedTuple):
    """What ``read_input`` read: the tracks, what was dropped, the episodes' origins, and the
    reader's warnings.

    Attributes:
        tracks: the tracks table (each episode's ``t`` from its first frame, SPEC §1).
        report: what was dropped, by reason.
        origins: per episode, where its ``t = 0`` lies on the input's own time axis [s]
            (``t_input = t + origin``; episodes missing from it start at 0): a CSV's ``t``
            column, a dataset reader's time (highD ``frame / rate``, NGSIM seconds from the
            file's first ``Global_Time``). A log's is its first message's time (not given).
        warnings: what the reader assumed or accepted, one line each (a highD file without
            its recording meta file read at 25 Hz, a log read up to its truncation): a command
            prints them, as ``ingest`` does.
    """

    tracks: pl.DataFrame
    report: DropReport
    origins: dict[str, float]
    warnings: tuple[str, ...] = ()


def read_input(
    path: str | Path,
    *,
    topic: str | Sequence[str] | None = None,
    rate: float = DEFAULT_RATE_HZ,
    max_gap: float = DEFAULT_MAX_GAP_S,
    on_invalid: OnInvalid = "raise",
    min_agents: int = 2,
) -> InputTracks:
    """The tracks of any input a command takes, read the way its kind needs.

    A tracks Parquet or the generic tracks CSV goes to ``read_tracks``; a log (MCAP, bag) or a
    public dataset's own CSV (NGSIM, highD, ... by its header: ``datasets.detect``) to
    ``ingest_file``, which converts its units, clock and reference points.

    Args:
        path: the input file (or ROS 2 bag folder).
        topic: the log topic(s) to read (logs only).
        rate: grid rate [Hz].
        max_gap: longest gap [s] to interpolate across.
        on_invalid: ``"raise"`` on bad rows, or ``"drop"`` them and count them in the report.
        min_agents: episodes with fewer agents are an error (or dropped); ``detect`` takes 1
            (a lone vehicle still has its own kinematics).

    Returns:
        The tracks table, what was dropped, the episodes' origins and the reader's warnings
        (``InputTracks``).

    Raises:
        IngestError, TracksError: the input cannot be read (naming the file).
    """
    path = Path(path)
    if is_tracks_table(path):
        from stylepredict.ingest.datasets import detect

        if path.suffix.lower() != ".csv" or detect(path) == "generic":
            from stylepredict.tracks import read_tracks_with_origins

            return InputTracks(
                *read_tracks_with_origins(
                    path, rate=rate, max_gap=max_gap, on_invalid=on_invalid, min_agents=min_agents
                )
            )
    result = ingest_file(
        path,
        topic=topic,
        rate=rate,
        max_gap=max_gap,
        on_invalid=on_invalid,
        min_agents=min_agents,
    )
    origins = {
        ep.episode_id: float(ep.extra["t0_s"]) for ep in result.episodes if ep.extra.get("t0_s")
    }
    return InputTracks(result.tracks, result.report, origins, tuple(result.warnings))


def ingest_files(
    paths: Iterable[str | Path],
    *,
    topic: str | Sequence[str] | None = None,
    mapping: str | Path | Any | None = None,
    rate: float = DEFAULT_RATE_HZ,
    max_gap: float = DEFAULT_MAX_GAP_S,
    accept_partial: bool = False,
    on_invalid: OnInvalid = "raise",
    progress: Callable[[Path, IngestResult | IngestError], None] | None = None,
    verify_crc: bool = True,
) -> BatchResult:
    """Ingest many files; one bad file never stops the others.

    Args:
        paths: the inputs (see ``ingest_file``).
        progress: called after each file with its result or its error.
        Other arguments: as ``ingest_file``.

    Returns:
        A ``BatchResult``: the tracks of every good file concatenated, their episodes, the
        merged drop report, warnings, and ``failures`` as (path, IngestError) pairs. An
        episode id already taken by an earlier file makes the later file a failure.
    """
    if mapping is not None and not hasattr(mapping, "adapter"):
        from stylepredict.ingest.mapping import load_mapping

        mapping = load_mapping(mapping)
    tables: list[pl.DataFrame] = []
    episodes: list[EpisodeMeta] = []
    report = DropReport()
    warnings: list[str] = []
    failures: list[tuple[Path, IngestError]] = []
    seen: dict[str, str] = {}
    for p in paths:
        p = Path(p)
        outcome: IngestResult | IngestError
        try:
            res = ingest_file(
                p,
                topic=topic,
                mapping=mapping,
                rate=rate,
                max_gap=max_gap,
                accept_partial=accept_partial,
                on_invalid=on_invalid,
                verify_crc=verify_crc,
            )
            clash = [e.episode_id for e in res.episodes if e.episode_id in seen]
            if clash:
                raise InvalidTracksError(
                    f"episode id {clash[0]!r} was already read from {seen[clash[0]]}", file=str(p)
                )
            for e in res.episodes:
                seen[e.episode_id] = str(p)
            tables.append(res.tracks)
            episodes.extend(res.episodes)
            report.merge(res.report)
            warnings.extend(res.warnings)
            outcome = res
        except IngestError as exc:
            failures.append((p, exc))
            outcome = exc
        if progress is not None:
            progress(p, outcome)
    tracks = pl.concat(tables) if tables else empty_tracks()
    return BatchResult(tracks, episodes, report, warnings, failures)


def inspect_log(path: str | Path) -> list[TopicInfo]:
    """List a log's topics: type, encoding, message count, the adapter that fits, and what
    keeps a topic from being read (``TopicInfo.problem``: a bag's bad connection).

    ``inspect_report`` also says whether the file is truncated.

    Raises:
        IngestError: unreadable log.
    """
    return inspect_report(path).topics


def inspect_report(path: str | Path) -> LogInspection:
    """``inspect_log``'s topics, with where a truncated MCAP ends and the reader's warnings.

    Raises:
        IngestError: unreadable log.
    """
    path = Path(path)
    if not path.exists():
        raise UnknownFormatError("no such file or folder", file=str(path))
    if is_tracks_table(path):
        raise UnknownFormatError(
            "a table, not a log: inspect lists a log's topics (MCAP, .bag, a ROS 2 bag folder); "
            f"read a table with stylepredict ingest {path.name} -o tracks.parquet",
            file=str(path),
        )
    from stylepredict.ingest.preflight import preflight_input

    preflight_input(path)
    log = open_log(path)
    try:
        types = log.topic_types()
        counts = log.message_counts()
        problems = log.topic_problems()
        truncated_at, warnings = log.truncated_at, list(log.warnings)
    finally:
        log.close()
    topics = [
        TopicInfo(t, n, e, counts.get(t, 0), _adapter_name(n), problems.get(t))
        for t, (n, e) in sorted(types.items())
    ]
    return LogInspection(topics, truncated_at, warnings)


def _is_finite(v: float) -> bool:
    return math.isfinite(v)
