"""Which logs in a watched folder are complete, and which worker processes each.

A scheduled flow that scans a folder while files are still being copied into it must not
ingest a half-written file, and two flows (two ``serve`` processes, even against two Prefect
servers) scanning one folder must not both process one log.

Completeness (:func:`is_complete`), in this order:

1. a marker ``<name>.done`` beside the file (or ``<folder>.done`` beside a ROS 2 bag folder)
   says the producer finished: complete;
2. an MCAP file that ends with the footer magic (``\\x89MCAP0\\r\\n``) is complete;
3. a ROS 1 bag whose header still has ``index_pos = 0`` is being recorded: not complete;
4. anything else (CSV, ``.db3``, ROS 2 bag folders, ROS 1 bags, MCAP files without a footer)
   is complete once it has not changed for ``settle_s`` seconds: its newest modification
   time (over every file of a folder) is that old, and its size did not change during
   ``probe_s``.

Hidden files (``.name``, the usual form of a copy tool's temporary file) are never logs.

Claims (:func:`claim`, :func:`finish`): a worker claims a log by creating
``<folder>/.stylepredict-claims/<key>.json`` with ``O_CREAT | O_EXCL``, which exactly one
process succeeds at, on one machine or over NFS v3+. ``key`` identifies the content (the
caller's content hash), so a changed file is claimed anew. A finished claim stays (status
``done`` or ``failed``), so no other worker takes the same content again; a claim left
``claimed`` for longer than ``stale_s`` (its worker died) can be taken over, again by exactly
one worker (an atomic rename of the stale file).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import stat
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stylepredict.errors import StylePredictError

__all__ = [
    "CLAIMS_DIR",
    "DONE_SUFFIX",
    "ClaimError",
    "claim",
    "claim_status",
    "finish",
    "is_complete",
    "ready_logs",
    "release",
    "worker_id",
]

CLAIMS_DIR = ".stylepredict-claims"
DONE_SUFFIX = ".done"
MCAP_MAGIC = b"\x89MCAP0\r\n"
ROSBAG1_MAGIC = b"#ROSBAG V2.0\n"
#: Default quiet period before a file without a footer or marker counts as complete [s].
DEFAULT_SETTLE_S = 60.0
#: A ``claimed`` claim older than this belongs to a dead worker [s] (longer than any ingest).
DEFAULT_STALE_S = 6 * 3600.0
#: Bytes of a ROS 1 bag read to find the header's ``index_pos`` field.
_BAG_HEADER_BYTES = 4096


class ClaimError(StylePredictError):
    """The claims folder cannot be created or written."""


def worker_id() -> str:
    """``host:pid`` of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _newest_mtime(path: Path) -> tuple[float, int]:
    """(newest mtime [s], total size [bytes]) of a file, or over every file of a folder."""
    if path.is_dir():
        newest, size = path.stat().st_mtime, 0
        for sub in path.rglob("*"):
            st = sub.stat()
            newest = max(newest, st.st_mtime)
            size += st.st_size if stat.S_ISREG(st.st_mode) else 0
        return newest, size
    st = path.stat()
    return st.st_mtime, st.st_size


def _ends_with_mcap_footer(path: Path) -> bool:
    with open(path, "rb") as fh:
        fh.seek(0, os.SEEK_END)
        if fh.tell() < 2 * len(MCAP_MAGIC):
            return False
        fh.seek(-len(MCAP_MAGIC), os.SEEK_END)
        return fh.read(len(MCAP_MAGIC)) == MCAP_MAGIC


def _ros1_bag_open(path: Path) -> bool:
    """A ROS 1 bag still being recorded: its header's ``index_pos`` is 0."""
    with open(path, "rb") as fh:
        head = fh.read(_BAG_HEADER_BYTES)
    if not head.startswith(ROSBAG1_MAGIC):
        return False
    marker = b"index_pos="
    at = head.find(marker)
    if at < 0 or at + len(marker) + 8 > len(head):
        return False
    value = int.from_bytes(head[at + len(marker) : at + len(marker) + 8], "little")
    return value == 0


def is_complete(
    path: str | Path,
    *,
    settle_s: float = DEFAULT_SETTLE_S,
    probe_s: float = 0.0,
    now: float | None = None,
) -> bool:
    """Whether a log is complete by the rules of the module docstring.

    Args:
        path: a log file or ROS 2 bag folder.
        settle_s: quiet period for files without footer or marker [s].
        probe_s: also require the size not to change over this many seconds (sleeps).
        now: the current time [s since the epoch] (default: ``time.time()``).

    Returns:
        True when the log may be ingested now.
    """
    p = Path(path)
    try:
        if p.with_name(p.name + DONE_SUFFIX).exists():
            return True
        if not p.is_dir():
            if not stat.S_ISREG(p.stat().st_mode):
                return False
            if p.suffix.lower() == ".mcap" and _ends_with_mcap_footer(p):
                return True
            if _ros1_bag_open(p):
                return False
        mtime, size = _newest_mtime(p)
        if (now if now is not None else time.time()) - mtime < settle_s:
            return False
        if probe_s > 0:
            time.sleep(probe_s)
            mtime2, size2 = _newest_mtime(p)
            return (mtime2, size2) == (mtime, size)
    except OSError:
        return False  # vanished or unreadable while looking: try again next time
    return True


def ready_logs(
    logs: Iterable[str | Path],
    *,
    settle_s: float = DEFAULT_SETTLE_S,
    probe_s: float = 0.0,
) -> list[Path]:
    """The complete, non-hidden logs among ``logs`` (order kept); see :func:`is_complete`."""
    now = time.time()
    out = []
    for log in logs:
        p = Path(log)
        if p.name.startswith("."):
            continue
        if is_complete(p, settle_s=settle_s, probe_s=probe_s, now=now):
            out.append(p)
    return out


@dataclass(frozen=True)
class _Claim:
    path: Path
    data: dict[str, Any]


def _claims_dir(folder: str | Path) -> Path:
    out = Path(folder) / CLAIMS_DIR
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ClaimError(f"{out}: cannot create the claims folder: {exc.strerror}") from None
    return out


def _read(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return {"status": "unreadable"}
    return data if isinstance(data, dict) else {"status": "unreadable"}


def _safe_key(key: str) -> str:
    if not key or any(c not in "0123456789abcdefABCDEF-_" for c in key) or len(key) > 128:
        raise ClaimError(f"claim key must be a hex digest, got {key!r}")
    return key


def _mtime(path: Path) -> float:
    try:
        return path.stat().st_mtime
    except OSError:
        return time.time()


def claim_status(folder: str | Path, key: str) -> dict[str, Any] | None:
    """The claim record of ``key`` (worker, status, time, log) or None if unclaimed."""
    return _read(Path(folder) / CLAIMS_DIR / f"{_safe_key(key)}.json")


def claim(
    folder: str | Path,
    key: str,
    *,
    worker: str | None = None,
    log: str | Path = "",
    stale_s: float = DEFAULT_STALE_S,
) -> bool:
    """Claim the log with content ``key`` for ``worker``; True if this worker holds it.

    Args:
        folder: the watched data folder (the claims live in it, shared by every worker).
        key: the content hash of the log.
        worker: the claimant (default :func:`worker_id`).
        log: the log's path, recorded for people reading the claims.
        stale_s: age after which a ``claimed`` record of another worker is taken over [s].

    Returns:
        True when this worker created the claim (or already held it); False when another
        worker holds it or finished the same content.

    Raises:
        ClaimError: the claims folder cannot be written.
    """
    me = worker or worker_id()
    target = _claims_dir(folder) / f"{_safe_key(key)}.json"
    record = {"worker": me, "status": "claimed", "time": time.time(), "log": str(log)}
    for _attempt in range(2):
        try:
            fd = os.open(target, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            held = _read(target)
            if held is None:
                continue  # released between the open and the read: try once more
            if held.get("worker") == me and held.get("status") == "claimed":
                return True
            # an empty record is a claimant that died between creating and writing it
            since = held.get("time") or _mtime(target)
            age = time.time() - float(since)
            if held.get("status") not in ("claimed", "unreadable") or age < stale_s:
                return False
            stale = target.with_name(f"{target.name}.stale-{os.getpid()}-{time.time_ns()}")
            try:
                os.rename(target, stale)  # one taker wins; the others find no file
            except FileNotFoundError:
                return False
            with contextlib.suppress(OSError):
                stale.unlink()
            continue
        except OSError as exc:
            raise ClaimError(f"{target}: cannot claim: {exc.strerror}") from None
        with os.fdopen(fd, "w") as fh:
            json.dump(record, fh)
        return True
    return False


def finish(folder: str | Path, key: str, status: str, *, worker: str | None = None) -> None:
    """Mark this worker's claim ``done`` or ``failed`` (kept, so no one takes it again).

    Raises:
        ClaimError: the claim is not this worker's, or cannot be written.
    """
    me = worker or worker_id()
    target = Path(folder) / CLAIMS_DIR / f"{_safe_key(key)}.json"
    held = _read(target)
    if held is None or held.get("worker") != me:
        raise ClaimError(f"{target}: not claimed by {me}")
    held.update(status=status, finished=time.time())
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(json.dumps(held))
        os.replace(tmp, target)
    except OSError as exc:
        raise ClaimError(f"{target}: cannot write: {exc.strerror}") from None


def release(folder: str | Path, key: str, *, worker: str | None = None) -> bool:
    """Give back this worker's unfinished claim (delete it), so the next run takes the log again.

    For a run that stopped before it could judge the log (no model, MLflow unreachable): the
    log is not at fault, so it is neither ``done`` nor ``failed``. A claim that is finished, or
    held by another worker, is left as it is: the record is first moved aside under a name of
    this process's own (one atomic rename), read there, and deleted only if it is this
    worker's unfinished claim; another's (taken over as stale between a read and a delete)
    is put back where no newer claim has been made.

    Returns:
        True when a claim was given back.

    Raises:
        ClaimError: the claim cannot be moved or deleted.
    """
    me = worker or worker_id()
    target = Path(folder) / CLAIMS_DIR / f"{_safe_key(key)}.json"
    held = _read(target)
    if held is None or held.get("worker") != me or held.get("status") != "claimed":
        return False
    aside = target.with_name(f".{target.name}.release-{os.getpid()}-{time.time_ns()}")
    try:
        os.rename(target, aside)
    except FileNotFoundError:
        return False
    except OSError as exc:
        raise ClaimError(f"{target}: cannot release: {exc.strerror}") from None
    moved = _read(aside)
    try:
        if moved is not None and moved.get("worker") == me and moved.get("status") == "claimed":
            aside.unlink()
            return True
        with contextlib.suppress(FileExistsError):
            os.link(aside, target)  # not ours after all: back, unless a newer claim is there
        aside.unlink()
    except OSError as exc:
        raise ClaimError(f"{target}: cannot release: {exc.strerror}") from None
    return False
