"""The scheduled flow: ingest every new log in a folder (once), compute features, score styles.

Only complete logs are taken (``stylepredict.claims.ready_logs``: an MCAP footer, a ``.done``
marker, or no change for ``settle_s`` seconds), and each log is claimed in the data folder
first, so two flows watching one folder never process one log twice.

A manifest (``<root>/manifest.json``) records every file seen, by content hash, with its
status (``done`` or ``failed`` and the error): a file is processed once; a changed file (new
hash) is processed again; a failed one is not retried until it changes (the error stays
readable in the manifest and in the flow's return value).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import polars as pl
from prefect import flow

from flows.pipeline import features_flow, ingest_flow
from stylepredict.claims import DEFAULT_SETTLE_S, claim, finish, ready_logs
from stylepredict.features import EngineParams
from stylepredict.tracks import content_hash

LOG_SUFFIXES = (".mcap", ".bag", ".db3", ".csv")
MANIFEST = "manifest.json"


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


def read_manifest(root: str | Path) -> dict[str, Any]:
    """The manifest ({} if none)."""
    path = Path(root) / MANIFEST
    return dict(json.loads(path.read_text())) if path.is_file() else {}


def write_manifest(root: str | Path, manifest: dict[str, Any]) -> None:
    path = Path(root) / MANIFEST
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True))
    tmp.replace(path)


@flow(name="nightly")
def nightly_flow(
    folder: str,
    root: str,
    params: dict[str, Any] | None = None,
    settle_s: float = DEFAULT_SETTLE_S,
) -> dict[str, Any]:
    """Process the complete logs of ``folder`` not yet in the manifest nor claimed elsewhere;
    write per-agent style scores."""
    manifest = read_manifest(root)
    new: list[tuple[Path, str]] = []
    for path in ready_logs(find_logs(folder), settle_s=settle_s):
        digest = content_hash(path)
        if digest not in manifest and claim(folder, digest, log=path):
            new.append((path, digest))
    if not new:
        return {"new": 0, "done": [], "failed": []}
    ingested = ingest_flow([str(p) for p, _ in new], root)
    by_source = {r["source"]: r for r in ingested["ingested"]}
    failed = dict(ingested["failed"])
    feats = (
        features_flow(
            [r["tracks"] for r in ingested["ingested"]],
            root,
            asdict(EngineParams(**(params or {}))),
        )
        if by_source
        else []
    )
    scores_dir = Path(root) / "scores"
    scores_dir.mkdir(parents=True, exist_ok=True)
    by_tracks = {f["tracks"]: f for f in feats}
    now = time.strftime("%Y-%m-%dT%H:%M:%S")
    done = []
    for path, digest in new:
        entry: dict[str, Any] = {"path": str(path), "seen": now}
        if str(path) in by_source:
            rec = by_source[str(path)]
            f = by_tracks.get(rec["tracks"])
            entry.update(status="done", tracks=rec["tracks"])
            if f is not None:
                scores = pl.read_parquet(f["features"])
                score_path = scores_dir / f"{path.stem}-{digest[:12]}.parquet"
                scores.write_parquet(score_path)
                entry["scores"] = str(score_path)
            done.append(str(path))
        else:
            entry.update(status="failed", error=failed.get(str(path), "unknown error"))
        manifest[digest] = entry
        finish(folder, digest, entry["status"])
    write_manifest(root, manifest)
    return {"new": len(new), "done": done, "failed": sorted(failed.items())}
