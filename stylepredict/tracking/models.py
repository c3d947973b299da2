"""Behaviour classifiers as MLflow models: log a scoring bundle, register the champion, fetch it.

Every model (lr, svm, mlp, rnn, cheung, dane) is logged as a pyfunc from code
(``behavior_pyfunc.py``) whose artifact is the pickle-free scoring bundle; its signature is
what ``predict`` reads and returns: the bundle's columns (doubles) in, ``behavior`` (string) and
``p_aggressive`` (double) out, one row per input row; for a ``sequences`` bundle (the RNN),
``episode_id``, ``agent_id`` (strings), ``step`` (long) and the per-frame channels in, and one
row per agent out, keyed by ``episode_id`` and ``agent_id``. The input example is the bundle's
``example.parquet`` (a few training agents' inputs) when it has one. The chosen model is
registered as ``stylepredict-behavior`` with alias ``champion``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from stylepredict.tracking.config import TrackingError, configure, one_line, tracking_uri
from stylepredict.tracking.runs import RunLogger

REGISTERED_MODEL = "stylepredict-behavior"
CHAMPION_ALIAS = "champion"
DEFAULT_MODEL_URI = f"models:/{REGISTERED_MODEL}@{CHAMPION_ALIAS}"
EXAMPLE_ROWS = 5  # rows of the input example stored with each model
PIP_REQUIREMENTS = ["scikit-learn==1.9.1", "skops==0.16.0", "torch==2.13.0", "polars"]
PYFUNC_FILE = Path(__file__).with_name("behavior_pyfunc.py")
TRAIN_HINT = (
    "train and register one with `stylepredict demo` (or the `pipeline` flow on labelled "
    "logs), point MLFLOW_TRACKING_URI at the store that has it, or pass --model DIR"
)
SQLITE_PREFIX = "sqlite:///"


def _signature(columns: list[str], input_kind: str) -> Any:
    from mlflow.models import ModelSignature
    from mlflow.types import ColSpec, Schema

    outputs: list[Any] = [ColSpec("string", "behavior"), ColSpec("double", "p_aggressive")]
    inputs: list[Any] = [ColSpec("double", c) for c in columns]
    if input_kind == "sequences":
        keys = [ColSpec("string", "episode_id"), ColSpec("string", "agent_id")]
        inputs = [*keys, ColSpec("long", "step"), *inputs]
        outputs = [*keys, *outputs]
    return ModelSignature(inputs=Schema(inputs), outputs=Schema(outputs))


def _example(spec: dict[str, Any], bundle_dir: Path, example: Any) -> Any:
    import polars as pl

    from stylepredict.models.serving import EXAMPLE_FILE

    own = bundle_dir / EXAMPLE_FILE
    frame = pl.read_parquet(own) if own.is_file() else example
    if frame is None:
        raise TrackingError(f"{bundle_dir}: no input example (no {EXAMPLE_FILE}, none given)")
    columns = [str(c) for c in spec["columns"]]
    values = frame.select(pl.col(columns).cast(pl.Float64).fill_null(0.0).fill_nan(0.0))
    if spec.get("input") == "sequences":
        keys = frame.select(
            pl.col("episode_id").cast(pl.String),
            pl.col("agent_id").cast(pl.String),
            pl.col("step").cast(pl.Int64),
        )
        return keys.hstack(values).to_pandas()  # whole agents: the example's own size
    return values.head(EXAMPLE_ROWS).to_pandas()


def log_behavior_model(run: RunLogger, bundle_dir: str | Path, example: Any = None) -> str:
    """Log a scoring bundle as an MLflow model of ``run``.

    Args:
        run: the run the model belongs to (a child run per model).
        bundle_dir: a folder written by ``stylepredict.models.bundle.save_scoring_model``.
        example: a polars DataFrame holding (at least) the bundle's columns, used when the
            bundle has no ``example.parquet`` of its own.

    Returns:
        The logged model's URI (``models:/m-…``).

    Raises:
        TrackingError: MLflow refused the model.
    """
    import mlflow.pyfunc
    from mlflow.models import Model

    from stylepredict.models.bundle import read_scoring_spec

    spec = read_scoring_spec(bundle_dir)
    columns = [str(c) for c in spec["columns"]]
    sample = _example(spec, Path(bundle_dir), example)
    info = _log(run, Model, mlflow.pyfunc, spec, bundle_dir, columns, sample)
    return str(info.model_uri)


def _log(
    run: RunLogger,
    model_cls: Any,
    flavor: Any,
    spec: dict[str, Any],
    bundle_dir: str | Path,
    columns: list[str],
    sample: Any,
) -> Any:
    name = str(spec["name"])
    # created here so the model belongs to the run's experiment (not MLflow's active one)
    logged = run._call(
        "create_logged_model",
        run.client.create_logged_model,
        run.experiment_id,
        name=name,
        source_run_id=run.run_id,
        tags={"stylepredict.model": name, "stylepredict.input": str(spec["input"])},
    )
    return run._call(
        "log_model",
        model_cls.log,
        None,
        model_id=logged.model_id,
        name=name,
        flavor=flavor,
        run_id=run.run_id,
        python_model=str(PYFUNC_FILE),
        artifacts={"bundle": str(Path(bundle_dir).resolve())},
        signature=_signature(columns, str(spec["input"])),
        input_example=sample,
        pip_requirements=PIP_REQUIREMENTS,
    )


def register_champion(
    model_uri: str, run: RunLogger, description: str, tags: dict[str, Any] | None = None
) -> dict[str, str]:
    """Register ``model_uri`` as a new version of ``stylepredict-behavior``, alias ``champion``.

    Goes through ``MlflowClient`` rather than ``mlflow.register_model``: the fluent call prints
    "Registered model … already exists. Creating a new version of this model..." and "Created
    version …" with ``eprint``, on MLflow's own stream (``MLFLOW_LOGGING_STREAM``, not a logger,
    so no log level hides them), on every registration. The caller reports the version itself.
    As the fluent call does, the logged model is tagged with the versions registered from it
    (``mlflow.modelVersions``, what the UI links).

    Args:
        model_uri: a logged model (``models:/m-…``, what ``log_behavior_model`` returns).
        run: the run the model was logged in.
        description: the new version's description.
        tags: the new version's tags (values stringified).

    Returns:
        ``name``, ``version``, ``alias`` and ``uri`` (``models:/stylepredict-behavior/<v>``).

    Raises:
        TrackingError: the registry refused.
    """
    from mlflow.exceptions import MlflowException
    from mlflow.utils.mlflow_tags import MLFLOW_MODEL_VERSIONS

    mlflow = configure()
    client = mlflow.MlflowClient(tracking_uri())
    model_id = _logged_model_id(model_uri)
    try:
        try:
            client.get_registered_model(REGISTERED_MODEL)
        except MlflowException:
            client.create_registered_model(
                REGISTERED_MODEL,
                description="Per-agent driver behaviour (aggressive / conservative) from the "
                "engine's features; alias 'champion' is the model `stylepredict score` uses.",
            )
        version = client.create_model_version(
            REGISTERED_MODEL,
            model_uri,
            tags={k: str(v) for k, v in (tags or {}).items()},
            description=description,
            await_creation_for=0,
            model_id=model_id,
        )
        client.set_registered_model_alias(REGISTERED_MODEL, CHAMPION_ALIAS, version.version)
    except (MlflowException, OSError) as exc:
        raise TrackingError(
            f"MLflow at {tracking_uri()}: cannot register {REGISTERED_MODEL}: {one_line(exc)}"
        ) from exc
    if model_id is not None:
        # the logged model's link to its versions (what mlflow.register_model sets); as
        # there, failing to set it is a warning, not a registration that did not happen
        try:
            logged = client.get_logged_model(model_id)
            links = json.loads(logged.tags.get(MLFLOW_MODEL_VERSIONS) or "[]")
            if not isinstance(links, list):
                raise ValueError(f"its {MLFLOW_MODEL_VERSIONS} tag is no JSON list")
            links.append({"name": version.name, "version": version.version})
            client.set_logged_model_tags(model_id, {MLFLOW_MODEL_VERSIONS: json.dumps(links)})
        except (MlflowException, OSError, ValueError) as exc:
            logging.getLogger(__name__).warning(
                "registered %s v%s, but could not link logged model %s to it: %s",
                REGISTERED_MODEL,
                version.version,
                model_id,
                one_line(exc),
            )
    return {
        "name": REGISTERED_MODEL,
        "version": str(version.version),
        "alias": CHAMPION_ALIAS,
        "uri": f"models:/{REGISTERED_MODEL}/{version.version}",
    }


def _logged_model_id(model_uri: str) -> str | None:
    """The id of a logged model's URI (``models:/m-…``), None for any other URI."""
    prefix = "models:/"
    rest = model_uri[len(prefix) :] if model_uri.startswith(prefix) else ""
    return rest if rest and "/" not in rest and "@" not in rest else None


def resolve_model_uri(uri: str) -> str:
    """The registered version an alias URI points to now: ``models:/NAME@ALIAS`` →
    ``models:/NAME/VERSION``; any other URI is returned as it is.

    Scores record this (``model_uri``), so two score files made while the alias pointed to
    different versions can be told apart.

    Raises:
        TrackingError: no such alias (with how to train one), or MLflow unreachable.
    """
    prefix = "models:/"
    if not uri.startswith(prefix) or "@" not in uri[len(prefix) :]:
        return uri
    from mlflow.tracking import MlflowClient

    name, alias = uri[len(prefix) :].split("@", 1)
    store = tracking_uri()
    if store.startswith(SQLITE_PREFIX) and not Path(store[len(SQLITE_PREFIX) :]).is_file():
        raise TrackingError(f"no model {uri}: no MLflow store at {store}; {TRAIN_HINT}")
    configure()
    with _registry_errors(uri):
        version = MlflowClient().get_model_version_by_alias(name, alias)
    return f"{prefix}{name}/{version.version}"


@contextlib.contextmanager
def _registry_errors(uri: str) -> Iterator[None]:
    """MLflow's errors about ``uri`` as one-line ``TrackingError``: no such model (with how
    to train one), or the store unreachable."""
    from mlflow.exceptions import MlflowException

    try:
        yield
    except MlflowException as exc:
        if exc.error_code in ("RESOURCE_DOES_NOT_EXIST", "NOT_FOUND", "INVALID_PARAMETER_VALUE"):
            raise TrackingError(
                f"no model {uri} in MLflow at {tracking_uri()}; {TRAIN_HINT}"
            ) from None
        raise TrackingError(f"MLflow at {tracking_uri()}: {uri}: {one_line(exc)}") from exc
    except OSError as exc:
        raise TrackingError(f"MLflow at {tracking_uri()}: {uri}: {one_line(exc)}") from exc


def download_model(uri: str = DEFAULT_MODEL_URI, dst: str | Path | None = None) -> Path:
    """Fetch a logged or registered behaviour model and return its local scoring bundle folder.

    Args:
        uri: ``models:/stylepredict-behavior@champion``, ``models:/<name>/<version>``,
            ``models:/m-…`` or ``runs:/<id>/<name>``.
        dst: where to put it (default: a new temporary folder).

    Raises:
        TrackingError: no such model (with how to train one), or MLflow unreachable.
    """
    import mlflow.artifacts
    from mlflow.models import Model

    store = tracking_uri()
    if store.startswith(SQLITE_PREFIX) and not Path(store[len(SQLITE_PREFIX) :]).is_file():
        raise TrackingError(f"no model {uri}: no MLflow store at {store}; {TRAIN_HINT}")
    configure()
    out = Path(dst) if dst is not None else Path(tempfile.mkdtemp(prefix="stylepredict-model-"))
    with _registry_errors(uri):
        local = Path(mlflow.artifacts.download_artifacts(artifact_uri=uri, dst_path=str(out)))
    try:
        flavor = Model.load(str(local / "MLmodel")).flavors["python_function"]
        bundle: str = flavor["artifacts"]["bundle"]["path"]
    except (OSError, KeyError, TypeError, json.JSONDecodeError) as exc:
        raise TrackingError(f"{uri}: not a stylepredict behaviour model ({exc})") from None
    return local / bundle
