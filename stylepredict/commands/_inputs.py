"""Input files named on the command line: several files, a folder or a glob per option.

``--labels`` (and ``--annotations``) accept any mix of files, folders and glob patterns, so
that the one-labels-file-per-episode output of ``stylepredict simulate`` is read as it is:
``--labels sim/`` reads every ``*.labels.parquet`` / ``*labels*.csv`` in ``sim/``.
"""

from __future__ import annotations

import glob
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from stylepredict.errors import ConfigError

if TYPE_CHECKING:
    import polars as pl

LABEL_PATTERNS = ("*.labels.parquet", "*.labels.csv", "labels*.csv", "labels*.parquet")
ANNOTATION_PATTERNS = ("*.maneuvers.parquet", "*.maneuvers.csv", "*annotations*.csv")
GLOB_CHARACTERS = ("*", "?", "[")


def expand_paths(specs: Sequence[str | Path], patterns: Sequence[str], option: str) -> list[Path]:
    """Files named by ``specs``: each a file, a folder (its files matching ``patterns``) or a glob.

    Args:
        specs: what was given on the command line (the option may be repeated).
        patterns: the file-name patterns read from a folder.
        option: the option's name, for messages.

    Returns:
        The files, in the order given (a folder's and a glob's sorted), without repeats.

    Raises:
        ConfigError: a spec that names nothing, or a folder holding no matching file.
    """
    out: list[Path] = []
    for spec in specs:
        text = str(spec)
        path = Path(text)
        if path.is_dir():
            found = sorted({p for pattern in patterns for p in path.glob(pattern) if p.is_file()})
            if not found:
                raise ConfigError(
                    f"{option} {text}: the folder holds no {' or '.join(patterns)} file"
                )
        elif path.is_file():
            found = [path]
        elif any(c in text for c in GLOB_CHARACTERS):
            found = sorted(Path(p) for p in glob.glob(text) if Path(p).is_file())
            if not found:
                raise ConfigError(f"{option} {text}: the pattern matches no file")
        else:
            raise ConfigError(f"{option} {text}: no such file or folder")
        out += [p for p in found if p not in out]
    if not out:
        raise ConfigError(f"{option}: no file given")
    return out


def read_labels_sources(specs: Sequence[str | Path], option: str = "--labels") -> pl.DataFrame:
    """Read and concatenate every labels file that ``specs`` names (see ``expand_paths``).

    Args:
        specs: files, folders or globs.
        option: the option's name, for messages.

    Returns:
        The labels (``stylepredict.models.labels.read_labels`` columns), all files together.

    Raises:
        ConfigError: nothing to read.
        LabelsError: a file that cannot be read, or an agent labelled in two files.
    """
    import polars as pl

    from stylepredict.models.labels import LabelsError, read_labels

    files = expand_paths(specs, LABEL_PATTERNS, option)
    frames = [read_labels(f).with_columns(pl.lit(str(f)).alias("_source")) for f in files]
    labels = pl.concat(frames, how="diagonal_relaxed")
    keys = [c for c in ("episode_id", "agent_id") if c in labels.columns]
    dup = labels.filter(pl.struct(keys).is_duplicated())
    if dup.height:
        row = dup.row(0, named=True)
        same = dup.filter(pl.all_horizontal([pl.col(k) == row[k] for k in keys]))
        raise LabelsError(
            f"{option}: agent {row['agent_id']!r} (episode {row.get('episode_id')!r}) is "
            f"labelled twice ({' and '.join(same['_source'].to_list()[:2])})"
        )
    return labels.drop("_source")


def read_annotation_sources(
    specs: Sequence[str | Path], option: str = "--annotations", rate: float = 10.0
) -> pl.DataFrame:
    """Read and concatenate every maneuver-annotation file that ``specs`` names.

    Args:
        specs: files, folders (their ``ANNOTATION_PATTERNS`` files) or globs.
        option: the option's name, for messages.
        rate: frame rate [Hz] of event tables given in seconds (``read_annotations``).

    Returns:
        The annotations (``stylepredict.evaluation.annotations.read_annotations`` columns), all
        files together.

    Raises:
        ConfigError: nothing to read.
        StylePredictError: a file that cannot be read (``read_annotations``'s errors).
    """
    import polars as pl

    from stylepredict.evaluation.annotations import read_annotations

    files = expand_paths(specs, ANNOTATION_PATTERNS, option)
    return pl.concat([read_annotations(f, rate=rate) for f in files], how="diagonal_relaxed")
