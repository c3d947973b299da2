"""The feature sets' and detectors' names and their checks, apart from the code that builds
the tables (``models.feature_sets``): a command checks its ``--feature-set`` and
``--detector`` options without loading polars, numba or scipy."""

from __future__ import annotations

from stylepredict.detection.names import DETECTORS
from stylepredict.errors import ConfigError

PAPER = "paper"
EVENTS = "events"
PAPER_EVENTS = "paper+events"
#: The selectable feature sets.
FEATURE_SETS: tuple[str, ...] = (PAPER, EVENTS, PAPER_EVENTS)
DEFAULT_FEATURE_SET = PAPER


def check_feature_set(name: str) -> str:
    """``name`` when it is a feature set.

    Raises:
        ConfigError: an unknown feature set.
    """
    if name not in FEATURE_SETS:
        raise ConfigError(f"unknown feature set {name!r}; choose from {', '.join(FEATURE_SETS)}")
    return name


def check_detector(name: str) -> str:
    """``name`` when it is a detector of ``stylepredict.detect``.

    Raises:
        ConfigError: an unknown detector.
    """
    if name not in DETECTORS:
        raise ConfigError(f"unknown detector {name!r}; choose from {', '.join(DETECTORS)}")
    return name


def uses_events(feature_set: str) -> bool:
    """Whether the feature set reads detected events."""
    return check_feature_set(feature_set) != PAPER
