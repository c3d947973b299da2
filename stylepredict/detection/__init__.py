"""Map-free detection of driving events (lane changes, overtakes, weaving, overspeeding).

``detect(tracks, ...)`` returns the events table (``stylepredict.detection.schema``). The road
frame comes from the traffic itself (``stylepredict.detection.flow``); the per-frame signals
(``stylepredict.detection.signals``) are computed apart from the offline decisions that read them
(``lane_change``, ``overtaking``, ``maneuvers``), and the paper's SLE-argmax detector
(``paper``) is kept beside them as the reference.
"""

from __future__ import annotations

from stylepredict.detection.api import (
    DEFAULT_DETECTOR,
    DETECTORS,
    DetectParams,
    detect,
    detect_on,
)
from stylepredict.detection.schema import EVENT_STYLES, EVENTS_SCHEMA, empty_events, on_input_axis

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
