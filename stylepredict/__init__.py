"""StylePredict: graph-theoretic prediction of human driver behaviour.

Python API (no server, no flow, no tracking needed)::

    import stylepredict
    tracks, _ = stylepredict.read_tracks("tracks.parquet")
    cent = stylepredict.centrality(tracks, radius=20.0)  # closeness, degree per agent-frame
    feats = stylepredict.features(tracks)  # one row per agent
    events = stylepredict.detect(tracks)  # lane changes, overtakes, ... one row per event

The functions here are the engine's entry points (``stylepredict.engine``), event detection
(``stylepredict.detection``) and the tracks table's I/O (``stylepredict.tracks``).
"""

from __future__ import annotations

__version__ = "0.1.0"

from stylepredict.detection import detect
from stylepredict.engine.centrality import centrality
from stylepredict.engine.features import EngineParams, run_engine
from stylepredict.engine.features import compute_features as features
from stylepredict.tracks import read_tracks, resample, write_tracks

__all__ = [
    "EngineParams",
    "__version__",
    "centrality",
    "detect",
    "features",
    "read_tracks",
    "resample",
    "run_engine",
    "write_tracks",
]
