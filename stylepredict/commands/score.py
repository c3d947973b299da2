"""CLI command ``score``: a trained model's predictions for every agent of logs or tracks.

``stylepredict score LOG_OR_TRACKS… -o SCORES.parquet [--model URI|DIR]`` writes one row per
agent (``episode_id, agent_id, behavior, p_aggressive, dominant_style``, the detected events:
``n_<style>`` counts, ``events`` with their times, ``event_detector``, and ``source``;
``stylepredict.pipeline.score``); the default model is the registered champion,
``models:/stylepredict-behavior@champion``.
"""

from __future__ import annotations

import contextlib
import json
import tempfile
from collections.abc import Iterator
from pathlib import Path

import typer

URI_MARK = ":/"  # models:/…, runs:/…, file:/…


@contextlib.contextmanager
def model_bundle(model: str) -> Iterator[tuple[Path, str]]:
    """A scoring bundle folder and where it came from, for as long as the block runs.

    ``model`` is a bundle folder (used as it is) or an MLflow URI: an alias
    (``models:/NAME@ALIAS``) is resolved to the version it points to now, which is downloaded
    into a temporary folder removed when the block ends. The second value is that version's
    URI (``models:/NAME/VERSION``) or the folder's absolute path.

    Raises:
        ConfigError: neither a folder nor a URI.
        TrackingError: no such model in MLflow (the message says how to train one).
    """
    from stylepredict.errors import ConfigError

    path = Path(model)
    if path.is_dir():
        yield path, str(path.resolve())
        return
    if URI_MARK not in model:
        raise ConfigError(
            f"--model {model}: no such folder, and not an MLflow model URI (models:/NAME@ALIAS)"
        )
    from stylepredict.tracking import download_model, resolve_model_uri

    uri = resolve_model_uri(model)
    with tempfile.TemporaryDirectory(prefix="stylepredict-model-") as tmp:
        yield download_model(uri, tmp), uri


def register(app: typer.Typer) -> None:
    """Add the ``score`` command to the app."""

    @app.command(
        "score",
        epilog="Example: stylepredict score run.mcap -o scores.parquet "
        "--model models:/stylepredict-behavior@champion",
    )
    def score_cmd(
        inputs: list[Path] = typer.Argument(
            ..., help="Logs (MCAP, bag, dataset CSV) or tracks Parquet files to score."
        ),
        out: Path = typer.Option(..., "--out", "-o", help="The scores Parquet to write."),
        model: str = typer.Option(
            "models:/stylepredict-behavior@champion",
            "--model",
            help="An MLflow model URI or a saved model folder.",
        ),
        rate: float = typer.Option(10.0, "--rate", help="Grid rate for logs and CSV [Hz]."),
        topic: str | None = typer.Option(None, "--topic", help="Topic to read the tracks from."),
        as_json: bool = typer.Option(False, "--json", help="Print a JSON summary."),
    ) -> None:
        """Score every agent: behavior, p_aggressive, dominant style and detected events.

        The model's own features are recomputed (its engine parameters and feature set).

        Example: stylepredict score drive.mcap -o scores.parquet
        """
        from stylepredict.commands._output import (
            print_lines,
            print_warnings,
            progress_bar,
        )
        from stylepredict.errors import ConfigError
        from stylepredict.models.base import ModelError
        from stylepredict.models.bundle import load_scoring_model
        from stylepredict.models.serving import check_servable
        from stylepredict.pipeline.score import score_batch
        from stylepredict.safeio import check_output

        for path in inputs:
            if not path.exists():
                raise ConfigError(f"{path}: no such file or folder")
        check_output(out, inputs)
        with model_bundle(model) as (folder, uri):
            bundle = load_scoring_model(folder)
            check_servable(bundle, f"--model {model}")
            with progress_bar("score", len(inputs)) as update:
                done: list[str] = []

                def step(path: str) -> None:
                    done.append(path)
                    update(len(done), description=Path(path).name)

                batch = score_batch(
                    inputs, bundle, rate=rate, topic=topic, model_uri=uri, progress=step
                )
        scores = batch.scores
        print_warnings(batch.warnings)
        if scores.height:
            try:
                out.parent.mkdir(parents=True, exist_ok=True)
                scores.write_parquet(out)
            except OSError as exc:
                raise ConfigError(f"cannot write {out}: {exc}") from None
        aggressive = int((scores["behavior"] == "aggressive").sum())
        window = bundle.engine.window
        short = int((scores["n_frames"] < window).sum())
        summary = {
            "out": str(out) if scores.height else None,
            "model": model,
            "model_uri": uri,
            "model_name": bundle.name,
            "feature_set": bundle.feature_set,
            "inputs": len(inputs),
            "inputs_failed": len(batch.failures),
            "agents": scores.height,
            "aggressive": aggressive,
            "agents_shorter_than_window": short,
            "failures": [
                {"file": path, "error": " ".join(str(exc).split())} for path, exc in batch.failures
            ],
        }
        if as_json:
            typer.echo(json.dumps(summary))
        else:
            left = f"; the {out} already there is an earlier run's" if out.exists() else ""
            written = f"→ {out}" if scores.height else f"(nothing written{left})"
            typer.echo(
                f"scored {scores.height} agents of {len(inputs) - len(batch.failures)} input(s) "
                f"with {bundle.name} on {bundle.feature_set} features ({uri}): "
                f"{aggressive} aggressive {written}"
            )
            if short:
                typer.echo(
                    f"{short} agent(s) observed for fewer frames than the model's window "
                    f"({window}): judged on less than one window (n_frames in the scores)"
                )
        if batch.failures:
            print_lines(f"  {path}: {' '.join(str(why).split())}" for path, why in batch.failures)
            # a StylePredictError becomes `error: ...` and exit status 2 in stylepredict.cli.main
            scored = len(inputs) - len(batch.failures)
            raise ModelError(
                f"{len(batch.failures)} of {len(inputs)} input(s) could not be scored (listed "
                + ("above; the others were scored)" if scored else "above; nothing was written)")
            )
