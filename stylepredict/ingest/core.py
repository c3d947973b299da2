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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stylepredict.errors import IngestError, TracksError
from stylepredict.ingest import adapters as ad
from stylepredict.ingest.cdr import (
    BatchDecodeError,
    decode_tracked_agent_batch,
    normalise_type_name,
)
from stylepredict.ingest.errors import (
    AmbiguousTopicError,
    CorruptLogError,
    IdTypeChangedError,
    InvalidTracksError,
    MissingEgoPoseError,
    MissingFieldError,
    NoTopicError,
    TruncatedLogError,
    UnknownFormatError,
    UnknownSchemaError,
)
from stylepredict.ingest.frames import FrameTree, frames_needing_pose
from stylepredict.ingest.observations import Observations
from stylepredict.ingest.sources import LogReader, TopicInfo, open_log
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


@dataclass
class IngestResult:
    """What ``ingest_file`` returns.

    Attributes:
        tracks: the tracks table (schema of ``stylepredict.tracks``), resampled and validated.
        episodes: one ``EpisodeMeta`` per episode (rate, source file, topic, content hash).
        report: rows/observations dropped, by reason.
        warnings: non-fatal findings (truncated file accepted, frames, ...).
    """

    tracks: pl.DataFrame
    episodes: list[EpisodeMeta]
    report: DropReport
    warnings: list[str] = field(default_factory=list)


@dataclass
class BatchResult:
    """What ``ingest_files`` returns: the successes concatenated, the failures listed."""

    tracks: pl.DataFrame
    episodes: list[EpisodeMeta]
    report: DropReport
    warnings: list[str] = field(default_factory=list)
    failures: list[tuple[Path, IngestError]] = field(default_factory=list)


# -- topic selection --------------------------------------------------------------------------


@dataclass
class _Selection:
    objects: list[tuple[str, Callable[[Any, Observations, int], None], str]]  # topic, fn, name
    poses: list[tuple[str, str]]  # topic, "tf" | "odom"


def _adapter_name(type_name: str) -> str | None:
    a = ad.find_adapter(type_name)
    if a is not None:
        return a.name
    if normalise_type_name(type_name) in ad.ODOMETRY_TYPES:
        return "odometry"
    if normalise_type_name(type_name) in ad.TF_TYPES:
        return "tf (ego pose)"
    return None


def _select(
    log: LogReader, topic: str | Sequence[str] | None, mapping: Any | None, file: str
) -> _Selection:
    types = log.topic_types()
    odom = [t for t, (n, _e) in types.items() if normalise_type_name(n) in ad.ODOMETRY_TYPES]
    tf = [t for t, (n, _e) in types.items() if normalise_type_name(n) in ad.TF_TYPES]
    wanted: list[str]
    if isinstance(topic, str):
        wanted = [t.strip() for t in topic.split(",") if t.strip()]
    elif topic is not None:
        wanted = list(topic)
    else:
        wanted = []
    if mapping is not None:
        from stylepredict.ingest.mapping import select_mapping_topic

        mtopic = select_mapping_topic(mapping, types, wanted, file)
        return _Selection(
            [(mtopic, mapping.adapter, "mapping")],
            [(t, "tf") for t in tf] + [(t, "odom") for t in odom if t != mtopic],
        )
    if wanted:
        missing = [t for t in wanted if t not in types]
        if missing:
            raise NoTopicError(
                f"topic {missing[0]!r} is not in the log (topics: {sorted(types)})",
                file=file,
                topic=missing[0],
            )
        objects: list[tuple[str, Callable[[Any, Observations, int], None], str]] = []
        for t in wanted:
            name = types[t][0]
            a = ad.find_adapter(name)
            if a is not None:
                objects.append((t, a.fn, a.name))
            elif t in odom:
                objects.append((t, ad.make_odometry_adapter(t), "odometry"))
            else:
                raise UnknownSchemaError(
                    f"no adapter for message type {name!r}; describe it with --mapping",
                    file=file,
                    topic=t,
                )
        poses = [(t, "tf") for t in tf if t not in wanted]
        poses += [(t, "odom") for t in odom if t not in wanted]
        return _Selection(objects, poses)
    fits = [(t, ad.find_adapter(n)) for t, (n, _e) in sorted(types.items())]
    arrays = [(t, a) for t, a in fits if a is not None]
    if len(arrays) > 1:
        raise AmbiguousTopicError(
            f"several topics fit an adapter: {[t for t, _ in arrays]}; choose one with --topic",
            file=file,
        )
    if len(arrays) == 1:
        t, a = arrays[0]
        assert a is not None
        return _Selection(
            [(t, a.fn, a.name)], [(x, "tf") for x in tf] + [(x, "odom") for x in odom]
        )
    if odom:
        # no object-array topic: every odometry topic is one agent
        return _Selection(
            [(t, ad.make_odometry_adapter(t), "odometry") for t in odom], [(x, "tf") for x in tf]
        )
    raise NoTopicError(
        "no topic fits an adapter (types: "
        + ", ".join(sorted({n or "<no schema>" for n, _ in types.values()}))
        + "); choose a topic and describe it with --mapping",
        file=file,
    )


# -- decoding loop ----------------------------------------------------------------------------


def _add_tf(tree: FrameTree, msg: Any, static: bool) -> None:
    for k, tr in enumerate(ad.sequence(msg, "transforms", "transforms")):
        p = f"transforms[{k}]"
        stamp, parent = ad.header(tr, f"{p}.")
        child = ad.text(tr, "child_frame_id", f"{p}.child_frame_id")
        trf = ad.field(tr, "transform", f"{p}.transform")
        tl = ad.field(trf, "translation", f"{p}.transform.translation")
        yaw = ad.yaw_of(
            ad.field(trf, "rotation", f"{p}.transform.rotation"), f"{p}.transform.rotation"
        )
        tree.add(
            child,
            parent,
            stamp or 0,
            ad.number(tl, "x", f"{p}.transform.translation.x"),
            ad.number(tl, "y", f"{p}.transform.translation.y"),
            yaw,
            static=static,
        )


class _FastTopic:
    """Payloads of one ``TrackedAgentArray`` topic, decoded in batches straight into columns.

    Payloads are kept until ``BATCH_BYTES`` or ``BATCH_MESSAGES`` accumulate, then decoded by
    the numba batch kernel (``cdr.decode_tracked_agent_batch``) into a small polars frame; no
    Python object per agent is made. Memory stays bounded by the tracks produced.
    """

    BATCH_BYTES = 32 << 20  # [bytes] payloads held before a batch is decoded
    BATCH_MESSAGES = 16384

    def __init__(self, file: str, topic: str) -> None:
        self.file = file
        self.topic = topic
        self.payloads: list[bytes] = []
        self.msg_index: list[int] = []
        self.log_time: list[int] = []
        self.held = 0
        self.parts: list[pl.DataFrame] = []
        self.episode_ids: dict[str, None] = {}
        self.n_messages = 0
        self.n_agents = 0

    def add(self, msg_index: int, log_time: int, data: bytes) -> None:
        self.payloads.append(data)
        self.msg_index.append(msg_index)
        self.log_time.append(log_time)
        self.held += len(data)
        self.n_messages += 1
        if self.held >= self.BATCH_BYTES or len(self.payloads) >= self.BATCH_MESSAGES:
            self.flush()

    def flush(self) -> None:
        if not self.payloads:
            return
        try:
            cols = decode_tracked_agent_batch(self.payloads, empty_type="unknown")
        except BatchDecodeError as exc:
            text = str(exc)
            fld = None
            if text.startswith("field "):
                fld, _, text = text[6:].partition(": ")
            raise CorruptLogError(
                f"message does not decode: {text}",
                file=self.file,
                topic=self.topic,
                message_index=self.msg_index[exc.position],
                field=fld,
            ) from exc
        for ep in cols.episode_id:
            if ep:
                self.episode_ids.setdefault(ep)
        # a zero header stamp means "unset": the log time stands in (as on the generic path)
        stamps = np.where(cols.stamp_ns != 0, cols.stamp_ns, np.asarray(self.log_time))
        self.parts.append(
            pl.DataFrame(
                {
                    "agent_id": pl.from_arrow(cols.agent_id),
                    "stamp_ns": np.repeat(stamps, cols.n_agents),
                    "x": cols.x,
                    "y": cols.y,
                    "vx": cols.vx,
                    "vy": cols.vy,
                    "agent_type": pl.from_arrow(cols.agent_type),
                    "lane": cols.lane,
                },
                schema_overrides={"agent_id": pl.String, "agent_type": pl.String},
            )
        )
        self.n_agents += int(cols.n_agents.sum())
        self.payloads, self.msg_index, self.log_time, self.held = [], [], [], 0

    def __len__(self) -> int:
        return self.n_agents

    def frame(self) -> pl.DataFrame:
        """The raw table (``agent_id, stamp_ns, x, y, vx, vy, agent_type, lane``)."""
        self.flush()
        return _normalise_raw(pl.concat(self.parts) if self.parts else _EMPTY_RAW.clear())


_EMPTY_RAW = pl.DataFrame(
    schema={
        "agent_id": pl.String,
        "stamp_ns": pl.Int64,
        "x": pl.Float64,
        "y": pl.Float64,
        "vx": pl.Float64,
        "vy": pl.Float64,
        "agent_type": pl.String,
        "lane": pl.Int16,
    }
)


def _normalise_raw(df: pl.DataFrame) -> pl.DataFrame:
    """lane -1 → null (Int16); NaN velocity → null."""
    return df.with_columns(
        pl.when(pl.col("lane") >= 0)
        .then(pl.col("lane"))
        .otherwise(None)
        .cast(pl.Int16, strict=False),
        pl.when(pl.col("vx").is_nan()).then(None).otherwise(pl.col("vx")).alias("vx"),
        pl.when(pl.col("vy").is_nan()).then(None).otherwise(pl.col("vy")).alias("vy"),
    )


def _decode_all(
    log: LogReader, sel: _Selection, file: str
) -> tuple[dict[str, Observations | _FastTopic], FrameTree, dict[str, str], int]:
    """Decode the selected topics. Returns (observations per topic, frame tree, episode ids
    found in the messages, number of messages decoded)."""
    fns = {t: f for t, f, _n in sel.objects}
    pose_kind = dict(sel.poses)
    decoders = {t: log.decoder(t) for t in list(fns) + list(pose_kind)}
    obs: dict[str, Observations | _FastTopic] = {
        t: _FastTopic(file, t) if decoders[t].fast else Observations() for t, _f, _n in sel.objects
    }
    tree = FrameTree()
    counters = dict.fromkeys(decoders, 0)
    episode_ids: dict[str, str] = {}
    n_msgs = 0
    for topic, log_time, data in log.iter(set(decoders)):
        i = counters[topic]
        counters[topic] = i + 1
        n_msgs += 1
        dec = decoders[topic]
        try:
            if topic in fns:
                out = obs[topic]
                if isinstance(out, _FastTopic):
                    out.add(i, log_time, data)
                else:
                    out.log_time_ns[i] = log_time
                    msg = dec.decode(data)
                    before = len(out)
                    try:
                        fns[topic](msg, out, i)
                    except BaseException:
                        _rollback(out, before)
                        raise
                    mep: Any = (
                        getattr(msg, "episode_id", None)
                        if not isinstance(msg, dict)
                        else msg.get("episode_id")
                    )
                    if isinstance(mep, str) and mep:
                        episode_ids.setdefault(mep, topic)
            else:
                msg = dec.decode(data)
                if pose_kind[topic] == "tf":
                    _add_tf(tree, msg, static="static" in topic)
                else:
                    stamp, frame, child, x, y, yaw, _vx, _vy = ad.odometry_pose(msg)
                    tree.add(child or topic, frame, stamp or log_time, x, y, yaw)
        except ad.FieldMissing as exc:
            raise MissingFieldError(
                exc.why, file=file, topic=topic, message_index=i, field=exc.path
            ) from exc
        except (ValueError, TypeError, OverflowError, AttributeError, KeyError, IndexError) as exc:
            text = str(exc)
            fld = None
            if text.startswith("field "):
                fld, _, text = text[6:].partition(": ")
            raise CorruptLogError(
                f"message does not decode: {text}",
                file=file,
                topic=topic,
                message_index=i,
                field=fld,
            ) from exc
    for t, o in obs.items():
        if isinstance(o, _FastTopic):
            o.flush()
            for ep in o.episode_ids:
                episode_ids.setdefault(ep, t)
    return obs, tree, episode_ids, n_msgs


def _rollback(out: Observations, n: int) -> None:
    for name in (
        "msg_index",
        "stamp_ns",
        "agent_id",
        "x",
        "y",
        "vx",
        "vy",
        "agent_type",
        "lane",
        "frame_id",
    ):
        del getattr(out, name)[n:]


def _ids_to_str(ids: list[Any], msg_index: list[int], file: str, topic: str) -> list[str]:
    kinds = {type(v) for v in ids}
    ok_int = kinds <= {int}
    ok_str = kinds <= {str}
    if not (ok_int or ok_str):
        if kinds <= {int, str}:
            first = type(ids[0])
            k = next(j for j, v in enumerate(ids) if type(v) is not first)
            raise IdTypeChangedError(
                f"agent id changes type from {first.__name__} to {type(ids[k]).__name__} "
                f"(value {ids[k]!r})",
                file=file,
                topic=topic,
                message_index=msg_index[k],
                field="id",
            )
        k = next(j for j, v in enumerate(ids) if type(v) not in (int, str))
        raise MissingFieldError(
            f"agent id must be a string or an integer, got {type(ids[k]).__name__}",
            file=file,
            topic=topic,
            message_index=msg_index[k],
            field="id",
        )
    return ids if ok_str else [str(v) for v in ids]


def observations_frame(
    obs: Observations, tree: FrameTree, file: str, topic: str, report: DropReport
) -> pl.DataFrame:
    """Observations → a raw table (``agent_id, stamp_ns, x, y, vx, vy, agent_type, lane``),
    moved into the fixed frame where they were reported in a moving one."""
    n = len(obs)
    ids = _ids_to_str(obs.agent_id, obs.msg_index, file, topic)
    stamps = np.fromiter(
        (
            s if s is not None else obs.log_time_ns[m]
            for s, m in zip(obs.stamp_ns, obs.msg_index, strict=True)
        ),
        dtype=np.int64,
        count=n,
    )
    x = np.asarray(obs.x, dtype=float)
    y = np.asarray(obs.y, dtype=float)
    vx = np.asarray(obs.vx, dtype=float)
    vy = np.asarray(obs.vy, dtype=float)
    keep = np.ones(n, dtype=bool)
    frames = set(obs.frame_id)
    missing = frames_needing_pose(frames, tree)
    if missing:
        k = obs.frame_id.index(missing[0])
        raise MissingEgoPoseError(
            f"objects are in the moving frame {missing[0]!r} and the log has no pose for it "
            "(no /tf transform or odometry with that child frame)",
            file=file,
            topic=topic,
            message_index=obs.msg_index[k],
            field="header.frame_id",
        )
    for f in frames:
        if not f or not tree.has(f):
            continue
        mask = np.fromiter((fr == f for fr in obs.frame_id), dtype=bool, count=n)
        xr, yr, _yaw, ok = tree.to_root(f, stamps[mask], x[mask], y[mask])
        x[mask], y[mask] = xr, yr
        # velocities in a moving frame are relative to it: dropped, derived from positions later
        vx[mask], vy[mask] = np.nan, np.nan
        bad = np.flatnonzero(mask)[~ok]
        keep[bad] = False
        if bad.size:
            report.add(
                "observations without an ego pose at their stamp",
                int(bad.size),
                f"{file}: topic {topic}: {bad.size} observations in frame {f!r} outside the "
                "pose's time span",
            )
    lane = pl.Series("lane", obs.lane, dtype=pl.Int64, strict=False)
    df = pl.DataFrame(
        {
            "agent_id": pl.Series(ids, dtype=pl.String),
            "stamp_ns": stamps,
            "x": x,
            "y": y,
            "vx": vx,
            "vy": vy,
            "agent_type": pl.Series(obs.agent_type, dtype=pl.String),
            "lane": lane,
        }
    )
    return _normalise_raw(df).filter(pl.Series(keep))


def _finish(
    raw: pl.DataFrame,
    episode_id: str,
    *,
    file: str,
    rate: float,
    max_gap: float,
    on_invalid: OnInvalid,
    report: DropReport,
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
        tracks = check_agent_counts(tracks, 2, source=file, on_invalid=on_invalid, report=report)
    except TracksError as exc:
        raise InvalidTracksError(str(exc), file=None) from exc
    return tracks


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
        obs, tree, msg_episode_ids, n_msgs = _decode_all(log, sel, file)
        warnings = list(log.warnings)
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
        pieces = [
            o.frame() if isinstance(o, _FastTopic) else observations_frame(o, tree, file, t, report)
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
        from stylepredict.plausibility import check_observations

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
        is_log = path.is_dir() or path.suffix.lower() in LOG_SUFFIXES
        if not is_log and path.suffix.lower() in DATASET_SUFFIXES:
            from stylepredict.ingest.datasets import ingest_dataset

            return ingest_dataset(path, rate=rate, max_gap=max_gap, on_invalid=on_invalid)
        if not is_log:
            with open(path, "rb") as fh:
                is_log = fh.read(16).startswith((b"\x89MCAP", b"#ROSBAG"))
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
    """List a log's topics: type, encoding, message count and the adapter that fits.

    Raises:
        IngestError: unreadable log.
    """
    path = Path(path)
    if not path.exists():
        raise UnknownFormatError("no such file or folder", file=str(path))
    from stylepredict.ingest.preflight import preflight_input

    preflight_input(path)
    log = open_log(path)
    try:
        types = log.topic_types()
        counts = log.message_counts()
    finally:
        log.close()
    return [
        TopicInfo(t, n, e, counts.get(t, 0), _adapter_name(n))
        for t, (n, e) in sorted(types.items())
    ]


def _is_finite(v: float) -> bool:
    return math.isfinite(v)
