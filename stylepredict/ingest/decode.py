"""The decoding loop: selected topics → observations (a batched fast path for
tracked-agent arrays; TF and odometry into a frame tree) → a raw table in the fixed frame."""

from __future__ import annotations

from typing import Any

import numpy as np
import polars as pl

from stylepredict.ingest import adapters as ad
from stylepredict.ingest.cdr import (
    BatchDecodeError,
    decode_tracked_agent_batch,
)
from stylepredict.ingest.errors import (
    CorruptLogError,
    IdTypeChangedError,
    IngestError,
    MissingEgoPoseError,
    MissingFieldError,
    RepeatedIdError,
    UnknownSchemaError,
)
from stylepredict.ingest.frames import FrameTree, frames_needing_pose
from stylepredict.ingest.observations import Observations
from stylepredict.ingest.selection import _Selection
from stylepredict.ingest.sources import ChannelRefused, LogReader
from stylepredict.tracks import (
    DropReport,
)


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
        # per message: index, header stamp (0: unset), log time; for check_stamp_clock
        self.stamp_parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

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
        log_time = np.asarray(self.log_time, dtype=np.int64)
        msg_index = np.asarray(self.msg_index, dtype=np.int64)
        stamps = np.where(cols.stamp_ns != 0, cols.stamp_ns, log_time)
        self.stamp_parts.append((msg_index, cols.stamp_ns, log_time))
        self.parts.append(
            pl.DataFrame(
                {
                    "message": np.repeat(msg_index, cols.n_agents),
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

    def message_stamps(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per message: (index in the topic, header stamp [ns], 0 when unset; log time [ns])."""
        self.flush()
        if not self.stamp_parts:
            return _NO_STAMPS
        idx, stamp, log_time = zip(*self.stamp_parts, strict=True)
        return np.concatenate(idx), np.concatenate(stamp), np.concatenate(log_time)

    def frame(self) -> pl.DataFrame:
        """The raw table (``message, agent_id, stamp_ns, x, y, vx, vy, agent_type, lane``)."""
        self.flush()
        return _normalise_raw(pl.concat(self.parts) if self.parts else _EMPTY_RAW.clear())


_NO_STAMPS = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64))

_EMPTY_RAW = pl.DataFrame(
    schema={
        "message": pl.Int64,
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
) -> tuple[dict[str, Observations | _FastTopic], FrameTree, dict[str, str], int, list[str]]:
    """Decode the selected topics. Returns (observations per topic, frame tree, episode ids
    found in the messages, number of messages decoded, warnings).

    A pose topic (``/tf``, odometry read as poses) that cannot be read (a bad connection, a
    schema that does not build, a message that does not decode) is set aside and matters only
    where the selected topics need a pose: see ``_settle_pose_failures``.
    """
    fns = {t: f for t, f, _n in sel.objects}
    id_fields = {t: id_field(n, f) for t, f, n in sel.objects}
    pose_kind = dict(sel.poses)
    decoders = {t: log.decoder(t) for t in fns}
    pose_failures: dict[str, IngestError] = {}
    for t in pose_kind:
        try:
            decoders[t] = log.decoder(t)
        except IngestError as exc:
            pose_failures[t] = exc
    obs: dict[str, Observations | _FastTopic] = {
        t: _FastTopic(file, t) if decoders[t].fast else Observations() for t, _f, _n in sel.objects
    }
    tree = FrameTree()
    counters = dict.fromkeys(decoders, 0)
    episode_ids: dict[str, str] = {}
    n_msgs = 0
    for topic, log_time, data, channel in log.iter(set(decoders)):
        if topic in pose_failures:
            continue  # a pose topic whose earlier message failed: set aside
        i = counters[topic]
        counters[topic] = i + 1
        n_msgs += 1
        dec = decoders[topic]
        try:
            # one decoder per channel where the topic's channels carry different schemas
            decode = dec.decode if dec.channels is None else dec.for_channel(channel)
            if topic in fns:
                out = obs[topic]
                if isinstance(out, _FastTopic):
                    out.add(i, log_time, data)
                else:
                    out.log_time_ns[i] = log_time
                    msg = decode(data)
                    before = len(out)
                    try:
                        fns[topic](msg, out, i)
                        _check_unique_ids(out.agent_id[before:], id_fields[topic])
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
                msg = decode(data)
                if pose_kind[topic] == "tf":
                    _add_tf(tree, msg, static="static" in topic)
                else:
                    stamp, frame, child, x, y, yaw, _vx, _vy = ad.odometry_pose(msg)
                    tree.add(child or topic, frame, stamp or log_time, x, y, yaw)
        except _RepeatedId as exc:
            raise RepeatedIdError(
                exc.why, file=file, topic=topic, message_index=i, field=exc.path
            ) from exc
        except ad.FieldMissing as exc:
            error: IngestError = MissingFieldError(
                exc.why, file=file, topic=topic, message_index=i, field=exc.path
            )
            if topic not in pose_kind:
                raise error from exc
            pose_failures[topic] = error
        except ChannelRefused as exc:
            error = UnknownSchemaError(str(exc), file=file, topic=topic, message_index=i)
            if topic not in pose_kind:
                raise error from exc
            pose_failures[topic] = error
        except (ValueError, TypeError, OverflowError, AttributeError, KeyError, IndexError) as exc:
            text = str(exc)
            fld = None
            if text.startswith("field "):
                fld, _, text = text[6:].partition(": ")
            error = CorruptLogError(
                f"message does not decode: {text}",
                file=file,
                topic=topic,
                message_index=i,
                field=fld,
            )
            if topic not in pose_kind:
                raise error from exc
            pose_failures[topic] = error
    for t, o in obs.items():
        if isinstance(o, _FastTopic):
            o.flush()
            for ep in o.episode_ids:
                episode_ids.setdefault(ep, t)
    warnings = _settle_pose_failures(pose_failures, obs, set(log.topic_problems()))
    return obs, tree, episode_ids, n_msgs, warnings


def _settle_pose_failures(
    failures: dict[str, IngestError],
    obs: dict[str, Observations | _FastTopic],
    warned: set[str],
) -> list[str]:
    """Raise the failure of a pose topic that the selected topics need, or name the unneeded
    ones in warnings.

    The selected topics need the log's poses when an observation carries a frame id: the
    frame tree then decides whether (and where) it moves, and a pose topic that could not be
    read might have held that frame's pose, so leaving it out could leave positions in a
    moving frame without a word. Observations without a frame id (``TrackedAgentArray``,
    whose positions are fixed by definition; an empty ``header.frame_id``) are never moved, so
    then a bad pose topic is only a warning (none is added for a topic the reader has warned
    about already: a bag's bad connection, ``warned``).

    Raises:
        IngestError: the first (by topic) needed pose topic's own error (class, file, topic,
            message, field), saying which topic's frame needs it.
    """
    if not failures:
        return []
    framed = next(
        (
            (t, frame)
            for t, o in obs.items()
            if isinstance(o, Observations)
            for frame in o.frame_id
            if frame
        ),
        None,
    )
    if framed is not None:
        _topic, exc = min(failures.items())
        raise _with_reason(
            exc,
            f"{exc.reason}; this pose topic is needed: topic {framed[0]}'s positions are in "
            f"frame {framed[1]!r}, which the log's poses (/tf, odometry) may move",
        ) from exc
    return [
        f"WARNING {' '.join(str(exc).split())}; the topic is not read (the selected topic(s) "
        "need no pose: their positions carry no frame id)"
        for t, exc in sorted(failures.items())
        if t not in warned
    ]


def _with_reason(exc: IngestError, reason: str) -> IngestError:
    """An error of ``exc``'s class, at its place (file, topic, message, field), saying
    ``reason``."""
    return type(exc)(
        reason, file=exc.file, topic=exc.topic, message_index=exc.message_index, field=exc.field
    )


#: The id's field path per adapter ({k}: the object's place in the message's array, where the
#: adapter keeps one observation per element; the others skip some elements).
ID_FIELDS = {
    "tracked_agent_array": "agents[{k}].id",
    "object_array": "objects[{k}].id",
    "detection3d_array": "detections[{k}].id",
    "autoware_tracked_objects": "objects[{k}].object_id.uuid",
    "marker_array": "markers[].ns/id",
    "scene_update": "entities[].id",
}


def id_field(adapter: str, fn: Any) -> str:
    """The field path of an adapter's agent id (a mapping's own ``array``/``id`` paths)."""
    if adapter == "mapping":
        text = getattr(getattr(fn, "__self__", None), "text", {})
        return (f"{text['array']}[{{k}}]." if text.get("array") else "") + str(text.get("id", "id"))
    return ID_FIELDS.get(adapter, "id")


class _RepeatedId(ad.FieldMissing):
    """Internal: an agent id listed twice in one message (wrapped into RepeatedIdError)."""


def repeated_id_text(agent_id: Any, first: int, again: int, template: str) -> tuple[str, str]:
    """(field path, reason) for agent id ``agent_id`` at places ``first`` and ``again`` of one
    message (the one text for the per-message and the batch path)."""
    return template.format(k=again), (
        f"agent id {agent_id!r} is repeated in this message ({template.format(k=first)} holds "
        "it already; an id names one object within a message)"
    )


def _check_unique_ids(ids: list[Any], template: str) -> None:
    """Refuse a message whose observations repeat an agent id."""
    if len(ids) < 2:
        return
    try:
        if len(set(ids)) == len(ids):
            return
    except TypeError:  # an unhashable id: _ids_to_str refuses its type later
        return
    seen: dict[Any, int] = {}
    for k, v in enumerate(ids):
        first = seen.setdefault(v, k)
        if first != k:
            raise _RepeatedId(*repeated_id_text(v, first, k, template))


def message_stamps(obs: Observations) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per message with observations: (index in the topic, header stamp [ns] (its objects'
    earliest), log time [ns]); messages whose stamps are all unset are left out."""
    stamps = pl.Series(obs.stamp_ns, dtype=pl.Int64)
    is_set = stamps.is_not_null().to_numpy()
    msg = np.asarray(obs.msg_index, dtype=np.int64)[is_set]
    if not msg.size:
        return _NO_STAMPS
    values = stamps.drop_nulls().to_numpy()
    starts = np.flatnonzero(np.r_[True, msg[1:] != msg[:-1]])
    idx = msg[starts]
    log_time = np.fromiter(
        map(obs.log_time_ns.__getitem__, idx.tolist()), dtype=np.int64, count=idx.size
    )
    return idx, np.minimum.reduceat(values, starts), log_time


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
    """Observations → a raw table (``message, agent_id, stamp_ns, x, y, vx, vy, agent_type,
    lane``; ``message`` is the index of the observation's message in the topic),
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
            "message": np.asarray(obs.msg_index, dtype=np.int64),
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
