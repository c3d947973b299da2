"""The per-run cache: where outputs go, and the key that says whether a step's output is current.

A step's output path carries a *cache key*: the sha256 of the step name, a fingerprint of the
package's source (so a code change invalidates every output), the content hashes of its inputs
and its parameters. Each input file is hashed once per process (keyed by path, size and
modification time), so a large log is read once however many steps key on it.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import asdict
from functools import lru_cache
from pathlib import Path
from typing import Any

from stylepredict import __version__
from stylepredict.tracks import content_hash

DATA_DIR_ENV = "STYLEPREDICT_DATA_DIR"
DEFAULT_DATA_DIR = "stylepredict-data"
KEY_CHARS = 24  # hex characters of a cache key kept in file names
PACKAGE_ROOT = Path(__file__).resolve().parents[1]
SOURCE_SUFFIXES = (".py", ".msg", ".json")  # files whose change changes results
_HASHES: dict[tuple[str, int, int], str] = {}


def data_dir(path: str | Path | None = None) -> Path:
    """The data folder: ``path``, else ``$STYLEPREDICT_DATA_DIR``, else ``./stylepredict-data``."""
    out = Path(path or os.environ.get(DATA_DIR_ENV) or DEFAULT_DATA_DIR).resolve()
    out.mkdir(parents=True, exist_ok=True)
    return out


@lru_cache(maxsize=1)
def source_fingerprint() -> str:
    """sha256 over the package's source files (relative path and content), with its version."""
    h = hashlib.sha256(__version__.encode())
    for path in sorted(PACKAGE_ROOT.rglob("*")):
        if path.is_file() and path.suffix in SOURCE_SUFFIXES and "__pycache__" not in path.parts:
            h.update(str(path.relative_to(PACKAGE_ROOT)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def input_hash(path: str | Path) -> str:
    """The content hash of a file or folder, computed once per process while it is unchanged.

    A missing input hashes to ``"missing"`` (the step itself reports it).
    """
    p = Path(path)
    try:
        st = p.stat()
    except OSError:
        return "missing"
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _HASHES:
        _HASHES[key] = content_hash(p)
    return _HASHES[key]


def jsonable(value: Any) -> Any:
    """Paths, mappings, sequences and dataclasses as JSON-ready values (mappings sorted)."""
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in sorted(value.items())}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if hasattr(value, "__dataclass_fields__"):
        return jsonable(asdict(value))
    return value


def cache_key(step: str, inputs: Iterable[str | Path] = (), **params: Any) -> str:
    """sha256 of the step, the source fingerprint, the inputs' contents and the parameters."""
    h = hashlib.sha256()
    h.update(f"{step}|{source_fingerprint()}|".encode())
    for path in sorted(str(p) for p in inputs):
        h.update(input_hash(path).encode())
    h.update(json.dumps(jsonable(params), sort_keys=True, default=str).encode())
    return h.hexdigest()[:KEY_CHARS]


def done(marker: Path) -> dict[str, Any] | None:
    """The recorded result of a finished step, or None."""
    if marker.is_file():
        return dict(json.loads(marker.read_text()))
    return None


def finish(marker: Path, result: dict[str, Any]) -> dict[str, Any]:
    """Record a step's result atomically (a half-written step never looks finished)."""
    marker.parent.mkdir(parents=True, exist_ok=True)
    tmp = marker.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=1, default=str))
    tmp.replace(marker)
    return result


def log_stem(path: str | Path) -> str:
    """The log's name in a step's output file: the name without its suffix, and without the
    cache key an earlier step's output added (``drive-2026-12-25.csv``,
    ``drive-2026-12-25-<key>.parquet`` and ``drive-2026-12-25-<key>.features.parquet`` all
    give ``drive-2026-12-25``)."""
    name = Path(path).name
    name = (
        name[: -len(".features.parquet")] if name.endswith(".features.parquet") else Path(name).stem
    )
    return re.sub(rf"-[0-9a-f]{{{KEY_CHARS}}}$", "", name)
