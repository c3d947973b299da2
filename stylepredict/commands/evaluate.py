"""CLI command ``evaluate``: the paper's Table IV (and Table III TDE when annotations are given).

``stylepredict evaluate --tracks T --labels L... [--test-tracks T2 --test-labels L2...]
[--annotations A...] [--json OUT]`` runs the engine on the tracks, scores every classifier and
baseline with one protocol (``stylepredict.models.evaluation``), prints the table and writes it
as JSON. Labels and annotations may be several files, folders or globs
(``stylepredict.commands._inputs``), so a ``stylepredict simulate`` folder is read as it is.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import typer

if TYPE_CHECKING:
    import polars as pl

    from stylepredict.models.evaluation import ComparisonResult

DISPLAY_NAMES = {
    "dane": "DANE",
    "cheung": "Cheung et al.",
    "lr": "StylePredict + LR",
    "rnn": "StylePredict + RNN",
    "svm": "StylePredict + SVM",
    "mlp": "StylePredict + MLP",
    "majority": "majority class",
}
TABLE_ORDER = ("dane", "cheung", "lr", "rnn", "svm", "mlp", "majority")
EVALUATE_EXAMPLE = (
    "Example: stylepredict evaluate --tracks tracks.parquet --labels sim/ "
    "--annotations sim/ --json table_iv.json"
)


def _engine_inputs(tracks: pl.DataFrame, radius: float, kinematic: bool) -> dict[str, Any]:
    from stylepredict.engine.features import run_engine, sequences_from_result
    from stylepredict.engine.graph import accumulated_edges

    result = run_engine(tracks, radius=radius, kinematic_features=kinematic)
    return {
        "features_df": result.features,
        "sequences": sequences_from_result(result),
        "edges_df": accumulated_edges(tracks, radius),
        "tracks": tracks,
        "_result": result,
    }


def print_comparison(result: ComparisonResult) -> None:
    """Print the Table IV layout (percentages) with the protocol and permutation test."""
    from rich.table import Table

    from stylepredict.commands._output import print_table, stderr_console

    console = stderr_console()
    table = Table(title="Behaviour prediction (weighted accuracy = balanced accuracy)")
    for col in ("method", "weighted acc %", "± std", "acc %", "F1 %", "n"):
        table.add_column(col, justify="left" if col == "method" else "right", no_wrap=True)
    rows = {r["model"]: r for r in result.table.iter_rows(named=True)}
    for name in TABLE_ORDER:
        if name not in rows:
            continue
        r = rows[name]
        std = r["weighted_accuracy_std"]
        table.add_row(
            DISPLAY_NAMES[name],
            f"{100 * r['weighted_accuracy']:.2f}",
            "" if std is None else f"{100 * std:.2f}",
            f"{100 * r['accuracy']:.2f}",
            f"{100 * r['macro_f1']:.2f}",
            str(r["n"]),
        )
    for name, why in result.skipped.items():
        table.add_row(DISPLAY_NAMES[name], "skipped", "", "", "", why)
    print_table(table)
    counts = ", ".join(f"{k}: {v}" for k, v in result.class_counts.items())
    console.print(f"labelled agents: {counts}; protocol: {result.protocol}")
    missing = result.protocol.get("labels_not_in_tracks", 0)
    if missing:
        console.print(f"[yellow]{missing} label(s) name no agent of the tracks (left out)[/]")
    if result.permutation_test:
        p = result.permutation_test
        console.print(
            f"label-permutation test ({p['model']}, {p['n_permutations']} permutations): "
            f"score {100 * p['score']:.2f} %, p = {p['p_value']:.3g}"
            + ("  [yellow](labels carry little signal)[/]" if p["p_value"] > 0.05 else "")
        )


def _print_tde(summary: pl.DataFrame) -> None:
    from rich.table import Table

    from stylepredict.commands._output import print_table

    table = Table(title=r"Time deviation error \[s]")  # escaped: [s] is Rich markup
    for col in ("style", "mean TDE", "median TDE", "scored", "unscored"):
        table.add_column(col)
    for r in summary.iter_rows(named=True):
        mean = "–" if r["mean_tde_s"] is None else f"{r['mean_tde_s']:.3f}"
        med = "–" if r["median_tde_s"] is None else f"{r['median_tde_s']:.3f}"
        table.add_row(r["abbreviation"], mean, med, str(r["n_scored"]), str(r["n_unscored"]))
    print_table(table)


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""

    @app.command("evaluate", epilog=EVALUATE_EXAMPLE)
    def evaluate(
        tracks: Path = typer.Option(
            ...,
            "--tracks",
            help="Training tracks (Parquet or CSV).",
            exists=True,
            dir_okay=False,
        ),
        labels: list[str] = typer.Option(
            ...,
            "--labels",
            help="Labels (CSV/Parquet: agent/track id, behaviour aggressive|conservative, "
            "optional episode_id); repeatable, each a file, a folder (its *.labels.parquet "
            "and labels*.csv files) or a glob.",
        ),
        test_tracks: Path | None = typer.Option(
            None, "--test-tracks", help="Held-out tracks.", exists=True, dir_okay=False
        ),
        test_labels: list[str] | None = typer.Option(
            None, "--test-labels", help="Held-out labels (files, folders or globs, repeatable)."
        ),
        annotations: list[str] | None = typer.Option(
            None,
            "--annotations",
            help="Maneuver annotations (CSV/Parquet) for TDE; repeatable, each a file, a "
            "folder (its *.maneuvers.parquet files) or a glob.",
        ),
        json_out: Path | None = typer.Option(
            None, "--json", help="Write the results as JSON to this file."
        ),
        models: str = typer.Option(
            "lr,svm,rnn,mlp,dane,cheung", "--models", help="Comma-separated model names."
        ),
        folds: int = typer.Option(5, "--folds", help="Outer cross-validation folds [count]."),
        tune: bool = typer.Option(True, "--tune/--no-tune", help="Nested hyper-parameter search."),
        permutations: int = typer.Option(
            100, "--permutations", help="Label permutations of the permutation test (0: skip)."
        ),
        radius: float = typer.Option(20.0, "--radius", help="Graph radius [m]."),
        kinematic: bool = typer.Option(
            True,
            "--kinematic/--centrality-only",
            help="Centrality features plus 4 speed/acceleration statistics (default), or the "
            "paper's centrality-only features.",
        ),
        rate: float = typer.Option(10.0, "--rate", help="Grid rate for CSV tracks [Hz]."),
        pad_s: float = typer.Option(2.0, "--pad", help="TDE window padding per maneuver [s]."),
        seed: int = typer.Option(0, "--seed", help="Seed of splits, models and permutations."),
        device: str = typer.Option("cpu", "--device", help="torch device (cpu, cuda, auto)."),
        drop_invalid: bool = typer.Option(
            False, "--drop-invalid", help="Drop and count bad rows instead of failing."
        ),
    ) -> None:
        """Compare LR, SVM, RNN, MLP, DANE and Cheung et al. against the majority class."""
        from stylepredict.commands._inputs import read_annotation_sources, read_labels_sources
        from stylepredict.commands._output import info, progress_bar
        from stylepredict.errors import ConfigError
        from stylepredict.metrics import tde_per_maneuver, tde_summary
        from stylepredict.models.evaluation import compare_models
        from stylepredict.safeio import check_output, write_text
        from stylepredict.tracks import read_tracks

        test_labels = test_labels or None
        if (test_tracks is None) != (test_labels is None):
            raise ConfigError("--test-tracks and --test-labels go together")
        read_paths: list[str | Path] = [tracks, *labels, *(test_labels or []), *(annotations or [])]
        if test_tracks is not None:
            read_paths.append(test_tracks)
        if json_out is not None:
            check_output(json_out, read_paths)
        names = [m.strip() for m in models.split(",") if m.strip()]
        on_invalid: Literal["raise", "drop"] = "drop" if drop_invalid else "raise"
        label_df = read_labels_sources(labels)
        test_label_df = (
            read_labels_sources(test_labels, "--test-labels") if test_labels is not None else None
        )
        annotation_df = read_annotation_sources(annotations) if annotations else None
        if json_out is not None and json_out.is_dir():
            raise ConfigError(f"--json {json_out}: is a folder, give a file name")
        info("engine: centrality → polynomials → SLE/SIE features")
        train_tracks, _ = read_tracks(tracks, rate=rate, on_invalid=on_invalid)
        train = _engine_inputs(train_tracks, radius, kinematic)
        test = None
        if test_tracks is not None and test_label_df is not None:
            t_tracks, _ = read_tracks(test_tracks, rate=rate, on_invalid=on_invalid)
            test = _engine_inputs(t_tracks, radius, kinematic)
            test["labels_df"] = test_label_df
        with progress_bar("evaluate", None) as update:
            result = compare_models(
                train["features_df"],
                label_df,
                sequences=train["sequences"],
                edges_df=train["edges_df"],
                tracks=train["tracks"],
                models=names,
                n_splits=folds,
                tune=tune,
                permutation_rounds=permutations,
                random_state=seed,
                device=device,
                test=test,
                progress=lambda done, total: update(done, total=total),
            )
        print_comparison(result)
        payload = result.as_json()
        if annotation_df is not None:
            engine = (test or train)["_result"]
            per = tde_per_maneuver(engine.styles, annotation_df, engine.rates, pad_s=pad_s)
            summary = tde_summary(per)
            _print_tde(summary)
            payload["tde"] = {
                "summary": summary.to_dicts(),
                "maneuvers": per.to_dicts(),
                "pad_s": pad_s,
            }
        if json_out is not None:
            write_text(json.dumps(payload, indent=2, default=str), json_out, read_paths)
