"""Map-free detection of driving events (lane changes, overtakes, weaving, overspeeding).

``detect(tracks, ...)`` returns the events table (``stylepredict.detect.schema``). The road
frame comes from the traffic itself (``stylepredict.detect.flow``); the per-frame signals
(``stylepredict.detect.signals``) are computed apart from the offline decisions that read them
(``lane_change``, ``overtaking``, ``maneuvers``), and the paper's SLE-argmax detector
(``paper``) is kept beside them as the reference.
"""

from __future__ import annotations
