"""Nightly scoring over a folder: which logs are new, the manifest, and the per-log score step.

A manifest (``<root>/manifest.json``) records every file seen, by content hash, with its
status (``done`` or ``failed`` and the error): a file is processed once; a changed file (new
hash) is processed again; a failed one is not retried until it changes (the error stays
readable in the manifest and in the flow's return value).

``list_ready_logs`` is the one place that decides which files of the folder are logs ready to
read: complete (``stylepredict.claims.ready_logs``: an MCAP footer, a ``.done`` marker, or no
change for ``settle_s`` seconds). ``new_logs`` claims each new log in the watched folder
(``stylepredict.claims.claim``, an exclusive file create) and ``record`` releases the claim
with the outcome, so two flows never process one log twice.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import polars as pl

from stylepredict.claims import (
    DEFAULT_SETTLE_S,
    ClaimError,
    claim,
    finish,
    ready_logs,
    release,
)
from stylepredict.pipeline.cache import cache_key, input_hash, log_stem
from stylepredict.pipeline.cache import done as _done
from stylepredict.pipeline.cache import finish as _finish

LOG_SUFFIXES = (".mcap", ".bag", ".db3", ".csv")
MANIFEST = "manifest.json"
TIME_FORMAT = "%Y-%m-%dT%H:%M:%S"


def find_logs(folder: str | Path) -> list[Path]:
    """Logs under ``folder``: MCAP, ROS 1 bags, ROS 2 bag folders (metadata.yaml), CSV datasets."""
    root = Path(folder)
    found: list[Path] = []
    for path in sorted(root.rglob("*")):
        if path.is_dir() and (path / "metadata.yaml").is_file():
            found.append(path)
        elif path.is_file() and path.suffix.lower() in LOG_SUFFIXES:
            if any(parent in found for parent in path.parents):
                continue  # files inside a ROS 2 bag folder belong to the bag
            found.append(path)
    return found


def list_ready_logs(folder: str | Path, settle_s: float = DEFAULT_SETTLE_S) -> list[Path]:
    """The logs of ``folder`` that are complete and ready to process.

    Raises:
        ConfigError: ``folder`` is not a readable folder.
    """
    from stylepredict.errors import ConfigError

    root = Path(folder)
    if not root.is_dir():
        raise ConfigError(f"{root}: no such folder (the folder where new logs arrive)")
    return ready_logs(find_logs(root), settle_s=settle_s)


def read_manifest(root: str | Path) -> dict[str, Any]:
    """The manifest ({} if none)."""
    path = Path(root) / MANIFEST
    return dict(json.loads(path.read_text())) if path.is_file() else {}


def write_manifest(root: str | Path, manifest: dict[str, Any]) -> None:
    """Write the manifest atomically."""
    path = Path(root) / MANIFEST
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True))
    tmp.replace(path)


def new_logs(
    folder: str | Path, root: str | Path, settle_s: float = DEFAULT_SETTLE_S
) -> list[tuple[str, str]]:
    """``(path, content hash)`` of every ready log of ``folder`` not yet in the manifest, each
    claimed by this process (a log claimed by another is left to it)."""
    manifest = read_manifest(root)
    out = []
    for path in list_ready_logs(folder, settle_s):
        digest = input_hash(path)
        if digest not in manifest and claim(folder, digest, log=path):
            out.append((str(path), digest))
    return out


def release_unrecorded(folder: str | Path, new: list[tuple[str, str]]) -> list[str]:
    """Give back the claims of ``new`` logs that no outcome was recorded for (a run that stopped
    before ``record``: no model, MLflow unreachable), so the next run takes them again; return
    those logs. A claim that cannot be given back is logged and left (it goes stale), so the
    error that stopped the run is the one the run reports."""
    import logging

    released = []
    for path, digest in new:
        try:
            if release(folder, digest):
                released.append(path)
        except ClaimError as exc:
            logging.getLogger(__name__).warning("%s: claim not given back: %s", path, exc)
    return released


def score_step(
    features_path: str | Path,
    bundle_dir: str | Path,
    root: str | Path,
    tracks_path: str | Path | None = None,
    source: str | Path | None = None,
    model_uri: str = "",
) -> dict[str, Any]:
    """Score the agents of one feature table with a scoring bundle →
    ``root/scores/<log>-<key>.parquet``.

    The features must have been computed with the bundle's engine parameters (the nightly flow
    runs the features step with them). With ``tracks_path`` (the tracks the features came
    from) the scores hold each agent's detected events (``pipeline.score``), models that read
    events can be scored, and a cheung bundle reads them; an rnn bundle reads the polynomials
    the features step wrote beside the features (``*.polynomials.parquet``). The events'
    times are on the log's own clock (the origins the ingest step kept in the tracks file).

    Args:
        features_path: the features step's per-agent table.
        bundle_dir: the scoring bundle folder.
        root: the data folder.
        tracks_path: the tracks the features came from.
        source: the log they came from (the ``source`` column and the file's name; default
            the features file).
        model_uri: where the bundle came from (the ``model_uri`` column; default the folder).

    Raises:
        ModelError: the table lacks a column the model reads, or the bundle is unusable.
    """
    from stylepredict.models.bundle import load_scoring_model
    from stylepredict.pipeline.score import score_features

    key = cache_key(
        "score",
        [features_path, bundle_dir, *([tracks_path] if tracks_path else [])],
        source=source,
        model_uri=model_uri,
    )
    out = Path(root) / "scores" / f"{log_stem(source or features_path)}-{key}.parquet"
    marker = out.with_suffix(".done.json")
    if (done := _done(marker)) is not None:
        return done
    model = load_scoring_model(bundle_dir)
    polys = Path(str(features_path).replace(".features.parquet", ".polynomials.parquet"))
    tracks, origins = _tracks(tracks_path) if tracks_path is not None else (None, None)
    scores = score_features(
        pl.read_parquet(features_path),
        model,
        str(source or features_path),
        polynomials=pl.read_parquet(polys) if model.input == "sequences" else None,
        tracks=tracks,
        origins=origins,
        model_uri=model_uri or str(bundle_dir),
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    scores.write_parquet(out)
    return _finish(
        marker,
        {
            "scores": str(out),
            "features": str(features_path),
            "model": model.name,
            "agents": scores.height,
            "aggressive": int((scores["behavior"] == "aggressive").sum()),
        },
    )


def _tracks(path: str | Path) -> tuple[pl.DataFrame, dict[str, float]]:
    from stylepredict.tracks import read_tracks_with_origins

    tracks, _, origins = read_tracks_with_origins(path)
    return tracks, origins


def record(
    root: str | Path,
    new: list[tuple[str, str]],
    ingested: dict[str, dict[str, Any]],
    failed: dict[str, str],
    scored: dict[str, dict[str, Any]],
    folder: str | Path | None = None,
) -> list[str]:
    """Add the outcome of each new log to the manifest (and release its claim in ``folder``);
    return the logs that were done.

    Args:
        root: the data folder.
        new: ``(path, digest)`` of the logs this run processed.
        ingested: source path → ingest result.
        failed: source path → error.
        scored: source path → score result.
    """
    manifest = read_manifest(root)
    now = time.strftime(TIME_FORMAT)
    done = []
    for path, digest in new:
        entry: dict[str, Any] = {"path": path, "seen": now}
        if path in ingested and path in scored:
            entry.update(
                status="done", tracks=ingested[path]["tracks"], scores=scored[path]["scores"]
            )
            done.append(path)
        else:
            entry.update(status="failed", error=failed.get(path, "unknown error"))
        manifest[digest] = entry
    write_manifest(root, manifest)
    if folder is not None:
        for _path, digest in new:
            finish(folder, digest, manifest[digest]["status"])
    return done
