"""CLI command ``score``: a trained model's predictions for every agent of logs or tracks.

``stylepredict score LOG_OR_TRACKS… -o SCORES.parquet [--model URI|DIR]`` writes one row per
agent (``episode_id, agent_id, behavior, p_aggressive, dominant_style``, the detected events:
``n_<style>`` counts, ``events`` with their times, ``event_detector``, and ``source``;
``stylepredict.pipeline.score``); the default model is the registered champion,
``models:/stylepredict-behavior@champion``.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

URI_MARK = ":/"  # models:/…, runs:/…, file:/…


def resolve_model(model: str) -> Path:
    """A scoring bundle folder: ``model`` when it is a folder, else fetched from MLflow by URI.

    Raises:
        ConfigError: neither a folder nor a URI.
        TrackingError: no such model in MLflow (the message says how to train one).
    """
    from stylepredict.errors import ConfigError

    path = Path(model)
    if path.is_dir():
        return path
    if URI_MARK not in model:
        raise ConfigError(
            f"--model {model}: no such folder, and not an MLflow model URI (models:/NAME@ALIAS)"
        )
    from stylepredict.tracking import download_model

    return download_model(model)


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
        from stylepredict.errors import ConfigError
        from stylepredict.models.bundle import load_scoring_model
        from stylepredict.models.serving import check_servable
        from stylepredict.pipeline.score import score_inputs

        for path in inputs:
            if not path.exists():
                raise ConfigError(f"{path}: no such file or folder")
        bundle = load_scoring_model(resolve_model(model))
        check_servable(bundle, f"--model {model}")
        scores = score_inputs(inputs, bundle, rate=rate, topic=topic)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            scores.write_parquet(out)
        except OSError as exc:
            raise ConfigError(f"cannot write {out}: {exc}") from None
        aggressive = int((scores["behavior"] == "aggressive").sum())
        summary = {
            "out": str(out),
            "model": model,
            "model_name": bundle.name,
            "inputs": len(inputs),
            "agents": scores.height,
            "aggressive": aggressive,
        }
        if as_json:
            typer.echo(json.dumps(summary))
        else:
            typer.echo(
                f"scored {scores.height} agents of {len(inputs)} input(s) with {bundle.name} "
                f"({model}): {aggressive} aggressive → {out}"
            )
