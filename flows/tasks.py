"""Prefect tasks: each wraps one plain function of ``stylepredict.pipeline``.

Caching: every task's cache key is ``stylepredict.pipeline.cache_key`` — the source
fingerprint, the content hash of its input files and its parameters — with results persisted
(JSON, under ``$PREFECT_LOCAL_STORAGE_PATH``). A second run with unchanged inputs finds each
task ``Cached``; a run killed half-way resumes without redoing finished tasks. Retries: 2,
except for errors that a retry cannot fix (bad input, bad parameters, an unusable model).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from prefect import task
from prefect.context import TaskRunContext

from stylepredict import pipeline
from stylepredict.engine.features import EngineParams
from stylepredict.errors import ConfigError, IngestError, TracksError
from stylepredict.models.base import ModelError

FAIL_ONCE_ENV = "STYLEPREDICT_FAIL_ONCE"
RETRIES = 2
RETRY_DELAY_S = 1


def _retry_unless_bad_input(task: Any, task_run: Any, state: Any) -> bool:
    """Retry transient failures; bad input, parameters or models fail at once."""
    try:
        state.result()
    except (IngestError, TracksError, ConfigError, ModelError):
        return False
    except Exception:
        return True
    return True


def maybe_fail_once(name: str) -> None:
    """Fault injection for tests and drills: ``STYLEPREDICT_FAIL_ONCE=<task>:<marker file>``.

    The named task raises once (creating the marker), then runs normally.
    """
    spec = os.environ.get(FAIL_ONCE_ENV, "")
    if not spec or ":" not in spec:
        return
    target, marker = spec.split(":", 1)
    if target == name and not Path(marker).exists():
        Path(marker).write_text("failed once\n")
        raise RuntimeError(f"injected failure in task {name} ({FAIL_ONCE_ENV})")


def start_task(name: str) -> None:
    """What every task does first, in the process that runs it (the CLI's, or a Dask worker:
    this package travels to workers by value, so only function bodies run there): glibc's
    malloc keeps freed memory for reuse, as in the CLI's process (``stylepredict._allocator``;
    once per process is enough, later calls only repeat it), then the fault injection."""
    from stylepredict._allocator import tune_allocator

    tune_allocator()
    maybe_fail_once(name)


def _key(step: str, input_params: tuple[str, ...]) -> Any:
    def key_fn(context: TaskRunContext, parameters: dict[str, Any]) -> str:
        inputs: list[str | Path] = []
        rest = {}
        for name, value in parameters.items():
            if name in input_params:
                inputs.extend([value] if isinstance(value, str | Path) else list(value))
            else:
                rest[name] = value
        return f"{step}-{pipeline.cache_key(step, inputs, **rest)}"

    return key_fn


COMMON: dict[str, Any] = {
    "retries": RETRIES,
    "retry_delay_seconds": RETRY_DELAY_S,
    "retry_condition_fn": _retry_unless_bad_input,
    "persist_result": True,
    "result_serializer": "json",
}


@task(name="simulate", cache_key_fn=_key("simulate", ()), **COMMON)
def simulate_task(
    out_dir: str, seed: int, vehicles: int, lanes: int, aggressive_share: float, duration: float
) -> dict[str, Any]:
    """One simulated, labelled episode (MCAP + sidecars)."""
    start_task("simulate")
    return pipeline.simulate_step(out_dir, seed, vehicles, lanes, aggressive_share, duration)


@task(name="ingest", cache_key_fn=_key("ingest", ("log",)), **COMMON)
def ingest_task(
    log: str, root: str, rate: float = 10.0, topic: str | None = None
) -> dict[str, Any]:
    """One log or dataset file → tracks Parquet."""
    start_task("ingest")
    return pipeline.ingest_step(log, root, rate=rate, topic=topic)


@task(name="features", cache_key_fn=_key("features", ("tracks_path",)), **COMMON)
def features_task(tracks_path: str, root: str, params: dict[str, Any]) -> dict[str, Any]:
    """One tracks file → features, per-frame styles and polynomials (Parquet)."""
    start_task("features")
    return pipeline.features_step(tracks_path, root, EngineParams(**params))


@task(
    name="train_compare",
    cache_key_fn=_key("train_compare", ("feature_paths", "label_paths")),
    **COMMON,
)
def train_compare_task(
    feature_paths: list[str],
    label_paths: list[str],
    tracks_paths: list[str],
    root: str,
    params: dict[str, Any],
    folds: int = 5,
    seed: int = 0,
    models: list[str] | None = None,
    permutation_rounds: int = 200,
    feature_set: str = "paper",
) -> dict[str, Any]:
    """Train and compare the classifiers and baselines (cross-validated) → comparison Parquet."""
    start_task("train_compare")
    return pipeline.train_compare_step(
        feature_paths,
        label_paths,
        tracks_paths,
        root,
        EngineParams(**params),
        folds=folds,
        seed=seed,
        models=tuple(models) if models else None,
        permutation_rounds=permutation_rounds,
        feature_set=feature_set,
    )


@task(
    name="score",
    cache_key_fn=_key("score", ("features_path", "bundle_dir", "tracks_path")),
    **COMMON,
)
def score_task(
    features_path: str,
    bundle_dir: str,
    root: str,
    tracks_path: str | None = None,
    source: str | None = None,
    model_uri: str = "",
) -> dict[str, Any]:
    """One feature table (and its tracks) → per-agent predictions and events (scores Parquet,
    named after the ``source`` log); a cheung model also reads the tracks."""
    from stylepredict.pipeline.nightly import score_step

    start_task("score")
    return score_step(features_path, bundle_dir, root, tracks_path, source, model_uri)
