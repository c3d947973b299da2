"""Behaviour-guided navigation (SPEC §10): a DQN ego among conservative and aggressive traffic.

Public API: :func:`train_policy`, :func:`evaluate_policy`, :func:`table_v`, :func:`load_policy`.
Heavy libraries (torch, stable-baselines3, highway-env, mlflow) load when these are first used.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "PAPER_TABLE_V",
    "EvaluationResult",
    "NavPolicy",
    "TrainResult",
    "evaluate_policy",
    "format_table_v",
    "load_policy",
    "table_v",
    "train_policy",
]

_LOCATIONS = {
    "train_policy": "stylepredict.nav.train",
    "TrainResult": "stylepredict.nav.train",
    "evaluate_policy": "stylepredict.nav.evaluate",
    "EvaluationResult": "stylepredict.nav.evaluate",
    "table_v": "stylepredict.nav.evaluate",
    "format_table_v": "stylepredict.nav.evaluate",
    "PAPER_TABLE_V": "stylepredict.nav.evaluate",
    "NavPolicy": "stylepredict.nav.policy",
    "load_policy": "stylepredict.nav.policy",
}


def __getattr__(name: str) -> Any:
    if name in _LOCATIONS:
        import importlib

        return getattr(importlib.import_module(_LOCATIONS[name]), name)
    raise AttributeError(f"module 'stylepredict.nav' has no attribute {name!r}")
