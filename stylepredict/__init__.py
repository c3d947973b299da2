"""StylePredict: graph-theoretic prediction of human driver behaviour.

Python API (no server, no flow, no tracking needed)::

    import stylepredict
    tracks, _ = stylepredict.read_tracks("tracks.parquet")
    cent = stylepredict.centrality(tracks, radius=20.0)   # episode_id, frame, agent_id, closeness, degree
    feats = stylepredict.features(tracks)                  # one row per agent

Heavy modules load on first use, so ``import stylepredict`` is cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_LAZY = {
    "centrality": "stylepredict.centrality",
    "features": "stylepredict.features",
    "read_tracks": "stylepredict.tracks",
    "write_tracks": "stylepredict.tracks",
    "resample": "stylepredict.tracks",
}

if TYPE_CHECKING:
    from stylepredict.centrality import centrality
    from stylepredict.features import features
    from stylepredict.tracks import read_tracks, resample, write_tracks

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        module = importlib.import_module(_LAZY[name])
        return getattr(module, name if name != "features" else "compute_features")
    raise AttributeError(f"module 'stylepredict' has no attribute {name!r}")
