"""StylePredict: graph-theoretic prediction of human driver behaviour.

Python API (no server, no flow, no tracking needed)::

    import stylepredict
    tracks, _ = stylepredict.read_tracks("tracks.parquet")
    cent = stylepredict.centrality(tracks, radius=20.0)  # closeness, degree per agent-frame
    feats = stylepredict.features(tracks)  # one row per agent
    events = stylepredict.detect(tracks)  # lane changes, overtakes, ... one row per event

The functions here are the engine's entry points (``stylepredict.engine``), event detection
(``stylepredict.detection``) and the tracks table's I/O (``stylepredict.tracks``).

They are imported on first use (PEP 562): ``import stylepredict`` alone, which every command
line does for ``__version__``, loads none of numba, scipy or polars, so ``stylepredict
--help`` and the argument parser's own usage errors answer without them (a command's own
option checks may still load them).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from stylepredict._lazy import lazy_exports

__version__ = "0.1.0"

if TYPE_CHECKING:
    from stylepredict.detection import detect
    from stylepredict.engine.centrality import centrality
    from stylepredict.engine.features import EngineParams, run_engine
    from stylepredict.engine.features import compute_features as features
    from stylepredict.tracks import read_tracks, resample, write_tracks

__getattr__, __dir__ = lazy_exports(
    globals(),
    {
        "detect": ("stylepredict.detection", "detect"),
        "centrality": ("stylepredict.engine.centrality", "centrality"),
        "EngineParams": ("stylepredict.engine.features", "EngineParams"),
        "run_engine": ("stylepredict.engine.features", "run_engine"),
        "features": ("stylepredict.engine.features", "compute_features"),
        "read_tracks": ("stylepredict.tracks", "read_tracks"),
        "resample": ("stylepredict.tracks", "resample"),
        "write_tracks": ("stylepredict.tracks", "write_tracks"),
    },
)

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
