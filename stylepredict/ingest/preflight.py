"""Checks made before an input is opened: regular files only, bag folders self-contained.

Opening a FIFO blocks until a writer appears (``ingest`` and ``inspect`` would hang), and a
device or socket is no log. A ROS 2 bag's ``metadata.yaml`` names the files of the bag; a
name such as ``../other.mcap`` or ``/etc/passwd`` would make the reader open a file outside
the folder the user gave, so every named path must resolve (symlinks followed) inside it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from stylepredict.errors import IngestError
from stylepredict.safeio import InputError, require_regular_file

__all__ = ["UnsafeInputError", "bag_folder_files", "preflight_input"]

METADATA_FILE = "metadata.yaml"
#: Largest ``metadata.yaml`` read [bytes]; rosbag2 writes a few kB.
METADATA_MAX_BYTES = 4 * 1024 * 1024


class UnsafeInputError(IngestError):
    """An input is not a regular file, or a bag folder names files outside itself."""


def _named_paths(info: dict[str, Any]) -> list[str]:
    names = [str(p) for p in info.get("relative_file_paths") or []]
    for entry in info.get("files") or []:
        if isinstance(entry, dict) and "path" in entry:
            names.append(str(entry["path"]))
    return names


def bag_folder_files(folder: Path) -> list[Path]:
    """The files a ROS 2 bag folder's ``metadata.yaml`` names, each checked to lie inside.

    Args:
        folder: the bag folder.

    Returns:
        The resolved paths of the named files (empty if there is no metadata).

    Raises:
        UnsafeInputError: a named path resolves outside the folder, or is not a regular file.
    """
    import yaml

    meta = folder / METADATA_FILE
    if not meta.exists():
        return []
    try:
        require_regular_file(meta)
    except InputError as exc:
        raise UnsafeInputError(str(exc), file=str(meta)) from None
    if meta.stat().st_size > METADATA_MAX_BYTES:
        raise UnsafeInputError(f"is over {METADATA_MAX_BYTES} bytes", file=str(meta))
    try:
        doc = yaml.safe_load(meta.read_text())
    except (yaml.YAMLError, OSError, UnicodeDecodeError):
        return []  # the bag reader reports damaged metadata with its own message
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        return []
    root = folder.resolve()
    out = []
    for name in _named_paths(info):
        target = (folder / name).resolve()
        if not target.is_relative_to(root):
            raise UnsafeInputError(
                f"names {name!r}, which resolves to {target}, outside the bag folder "
                "(a bag's files must lie inside its folder)",
                file=str(meta),
                field="relative_file_paths",
            )
        if target.exists():
            try:
                require_regular_file(target)
            except InputError as exc:
                raise UnsafeInputError(str(exc), file=str(meta)) from None
        out.append(target)
    return out


def preflight_input(path: str | Path) -> None:
    """Refuse an input that cannot be read safely, before anything opens it.

    Args:
        path: a log file, dataset file or ROS 2 bag folder.

    Raises:
        UnsafeInputError: a FIFO, device, socket, or a bag folder naming outside files.
    """
    p = Path(path)
    if p.is_dir():
        bag_folder_files(p)
        return
    try:
        require_regular_file(p)
    except InputError as exc:
        raise UnsafeInputError(str(exc)) from None
