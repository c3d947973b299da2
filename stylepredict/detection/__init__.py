"""Map-free detection of driving events (lane changes, overtakes, weaving, overspeeding).

``detect(tracks, ...)`` returns the events table (``stylepredict.detection.schema``). The road
frame comes from the traffic itself (``stylepredict.detection.flow``); the per-frame signals
(``stylepredict.detection.signals``) are computed apart from the offline decisions that read them
(``lane_change``, ``overtaking``, ``maneuvers``), and the paper's SLE-argmax detector
(``paper``) is kept beside them as the reference.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from stylepredict._lazy import lazy_exports
from stylepredict.detection.names import DEFAULT_DETECTOR, DETECTORS

if TYPE_CHECKING:
    from stylepredict.detection.api import DetectParams, detect, detect_on
    from stylepredict.detection.schema import (
        EVENT_STYLES,
        EVENTS_SCHEMA,
        empty_events,
        on_input_axis,
    )

# loaded on first use (stylepredict/_lazy.py): the detectors' names (``detection.names``) come
# without numba, scipy or polars, for the command line's option checks
__getattr__, __dir__ = lazy_exports(
    globals(),
    {
        "DetectParams": ("stylepredict.detection.api", "DetectParams"),
        "detect": ("stylepredict.detection.api", "detect"),
        "detect_on": ("stylepredict.detection.api", "detect_on"),
        "EVENT_STYLES": ("stylepredict.detection.schema", "EVENT_STYLES"),
        "EVENTS_SCHEMA": ("stylepredict.detection.schema", "EVENTS_SCHEMA"),
        "empty_events": ("stylepredict.detection.schema", "empty_events"),
        "on_input_axis": ("stylepredict.detection.schema", "on_input_axis"),
    },
)

__all__ = [
    "DEFAULT_DETECTOR",
    "DETECTORS",
    "EVENTS_SCHEMA",
    "EVENT_STYLES",
    "DetectParams",
    "detect",
    "detect_on",
    "empty_events",
    "on_input_axis",
]
