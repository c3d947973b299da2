"""The scheduled flow: score every new log of a folder (once) with the registered model.

New logs (``stylepredict.pipeline.nightly``: by content hash, against the manifest) are taken
only when complete (``stylepredict.claims.ready_logs``: an MCAP footer, a ``.done`` marker, or no
change for ``settle_s`` seconds) and claimed in the watched folder first, so two flows watching
one folder never process one log twice. They are ingested, their features computed **with the
model's own engine parameters**, and each agent scored: ``<root>/scores/<log>-<key>.parquet``
with the columns of ``stylepredict score`` (``pipeline.score.SCORE_COLUMNS``: the prediction,
how long the agent was observed, its detected events on the log's own clock, the model's
registered version, the log). One MLflow run per flow run (``stylepredict-nightly``), FAILED
when every new log failed. A run that stops before it can judge the logs (no model
registered, MLflow unreachable) gives their claims back, so the next run takes them again.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

from prefect import flow

from stylepredict import tracking
from stylepredict.claims import DEFAULT_SETTLE_S
from stylepredict.errors import ConfigError
from stylepredict.models.bundle import engine_params_from, read_scoring_spec
from stylepredict.pipeline import nightly

from . import settings as _settings  # noqa: F401  (Prefect defaults before any run)
from .pipeline import ingest_all
from .runners import results
from .tasks import features_task, score_task


def resolve_model(model: str, root: str) -> tuple[Path, str]:
    """A scoring bundle folder and where it came from: ``model`` itself when it is a folder,
    else the version an MLflow URI points to now (``models:/NAME/VERSION``), fetched into
    ``<root>/model-cache``.

    Raises:
        TrackingError: no such model in MLflow (with how to train one).
    """
    path = Path(model)
    if path.is_dir():
        return path.resolve(), str(path.resolve())
    uri = tracking.resolve_model_uri(model)
    return tracking.download_model(uri, Path(root) / "model-cache"), uri


@flow(name="nightly")
def nightly_flow(
    folder: str,
    root: str,
    model: str = tracking.DEFAULT_MODEL_URI,
    settle_s: float = DEFAULT_SETTLE_S,
) -> dict[str, Any]:
    """Score the complete logs of ``folder`` not yet in the manifest nor claimed elsewhere.

    Args:
        folder: where new logs arrive.
        root: the data folder (manifest, tracks, features, scores).
        model: a model URI (default ``models:/stylepredict-behavior@champion``) or bundle folder.
        settle_s: a log without a footer or ``.done`` marker is taken once unchanged this long [s].

    Returns:
        ``new`` (count), ``done`` and ``failed`` (path, error) logs, ``scores`` (path per log).

    Raises:
        ConfigError: ``folder`` missing, or every new log failed.
        TrackingError: no model registered, or MLflow unreachable.
    """
    new = nightly.new_logs(folder, root, settle_s=settle_s)
    if not new:
        return {"new": 0, "done": [], "failed": [], "scores": {}}
    try:
        with tracking.start_run("nightly", f"nightly {Path(folder).name}: {len(new)} new") as run:
            assert run is not None
            bundle, model_uri = resolve_model(model, root)
            spec = read_scoring_spec(bundle)
            engine = engine_params_from(spec, str(bundle))
            run.params(
                {
                    "folder": folder,
                    "model": model,
                    "model_uri": model_uri,
                    "model_name": spec["name"],
                }
            )
            ingested = ingest_all([p for p, _ in new], root)
            by_source = {r["source"]: r for r in ingested["ingested"]}
            failed = dict(ingested["failed"])
            sources = list(by_source)
            params = asdict(engine)
            futures = [features_task.submit(by_source[s]["tracks"], root, params) for s in sources]
            feats, feat_failed = results(futures, sources)
            failed.update(dict(feat_failed))
            sources = [s for s in sources if s not in failed]
            futures = [
                score_task.submit(f["features"], str(bundle), root, f["tracks"], s, model_uri)
                for s, f in zip(sources, feats, strict=True)
            ]
            ok, score_failed = results(futures, sources)
            failed.update(dict(score_failed))
            scored = dict(zip([s for s in sources if s not in failed], ok, strict=True))
            done = nightly.record(root, new, by_source, failed, scored, folder=folder)
            agents = sum(r["agents"] for r in scored.values())
            aggressive = sum(r["aggressive"] for r in scored.values())
            run.metrics(
                {
                    "logs_new": len(new),
                    "logs_done": len(done),
                    "logs_failed": len(new) - len(done),
                    "agents_scored": agents,
                    "aggressive_fraction": aggressive / agents if agents else None,
                }
            )
            if not done:
                raise ConfigError(
                    f"every new log of {folder} failed ({len(new)}): {next(iter(failed.values()))}"
                )
            return {
                "new": len(new),
                "done": done,
                "failed": sorted(failed.items()),
                "scores": {s: r["scores"] for s, r in scored.items()},
                "mlflow": run.info,
            }
    except BaseException:
        # stopped before every outcome was recorded: the logs without one are not at fault
        nightly.release_unrecorded(folder, new)
        raise
