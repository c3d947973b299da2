"""CLI command ``evaluate``: the paper's Table IV (and Table III TDE when annotations are given).

``stylepredict evaluate --tracks T --labels L... [--test-tracks T2 --test-labels L2...]
[--annotations A...] [--json OUT]`` runs the engine on the tracks, scores every classifier,
baseline and reference row with one protocol (``stylepredict.models.evaluation``: intervals,
paired comparison with the best baseline, permutation p-values), prints the table and writes it
as JSON: ``{"models": [{"model", "weighted_accuracy", "ci_low", "ci_high", "p_value",
"n_permutations", ...}], ...}`` and, with ``--annotations``, ``"tde"``: one entry per style
(``evaluation.tde.tde_json``) with the chance references beside the detector's error.
``--feature-set paper|events|paper+events`` chooses what the StylePredict rows read
(``stylepredict.models.feature_sets``). Labels and annotations may be several files, folders
or globs (``stylepredict.commands._inputs``), so a ``stylepredict simulate`` folder is read as
it is.

With MLflow on (the default; ``--no-mlflow`` turns it off) the comparison is a run of
``stylepredict-evaluate`` with one child run per row; every compared model of
``pipeline.models.LOGGED_MODELS`` is refitted on every labelled training agent and logged as an
MLflow model, and the champion (``pipeline.models.choose_champion``: best weighted accuracy,
ties to the simpler model) is registered as ``stylepredict-behavior@champion`` unless
``--no-register`` — the same code path as the pipeline flow (``pipeline.record``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import typer

if TYPE_CHECKING:
    import polars as pl

    from stylepredict.models.evaluation import ComparisonResult
    from stylepredict.tracking import RunLogger

EVALUATE_EXAMPLE = (
    "Example: stylepredict evaluate --tracks tracks.parquet --labels sim/ "
    "--annotations sim/ --json table_iv.json"
)


def _engine_inputs(tracks: pl.DataFrame, radius: float, kinematic: bool) -> dict[str, Any]:
    from stylepredict.engine.features import run_engine
    from stylepredict.models.inputs import classifier_sources

    result = run_engine(tracks, radius=radius, kinematic_features=kinematic)
    sources = classifier_sources(result.features, result.polynomials, tracks, radius)
    return {**sources, "_result": result}


def record_evaluation(
    run: RunLogger,
    run_name: str,
    result: ComparisonResult,
    train: dict[str, Any],
    labels: pl.DataFrame,
    names: list[str],
    tracks_path: Path,
    seed: int,
    device: str,
    register: bool,
    feature_set: str = "paper",
    detector: str | None = None,
) -> dict[str, Any]:
    """Log the comparison and every refitted model to MLflow; register the champion.

    Args:
        run: the evaluation's open run (``stylepredict-evaluate``).
        run_name: its name (the child runs are ``<run_name> / <model>``).
        result: the comparison.
        train: the training inputs (``_engine_inputs``).
        labels: the training labels.
        names: the compared models.
        tracks_path: the training tracks file (logged as the run's dataset when Parquet).
        seed: the models' seed.
        device: torch device of mlp and rnn.
        register: register the champion.
        feature_set: what the per-agent-feature models read (``models.feature_sets``).
        detector: the event detector of the event features (default: the default detector).

    Returns:
        ``run`` (ids), ``models`` (name → logged model URI), ``champion`` and, when registered,
        ``registered`` (``stylepredict.tracking.register_champion``).

    Raises:
        TrackingError: MLflow unreachable or refusing.
    """
    import tempfile
    from dataclasses import asdict

    from stylepredict.detection import DEFAULT_DETECTOR
    from stylepredict.pipeline.models import LOGGED_MODELS, fit_final_models
    from stylepredict.pipeline.record import log_comparison

    engine = train["_result"].params
    with tempfile.TemporaryDirectory(prefix="stylepredict-evaluate-") as tmp:
        run.params(
            {
                "engine": asdict(engine),
                "models": ",".join(names),
                "seed": seed,
                "tracks": tracks_path,
                "feature_set": feature_set,
            }
        )
        if tracks_path.suffix.lower() == ".parquet":
            run.dataset(tracks_path, name=tracks_path.name, context="training")
        folder = Path(tmp)
        result.table.write_parquet(folder / "table_iv.parquet")
        (folder / "table_iv.json").write_text(json.dumps(result.as_json(), default=str))
        train["features_df"].write_parquet(folder / "features.parquet")
        bundles = fit_final_models(
            train["features_df"],
            labels,
            folder / "models",
            engine,
            seed=seed,
            names=tuple(m for m in LOGGED_MODELS if m in names),
            sequences=train["sequences"],
            edges_df=train["edges_df"],
            tracks=train["tracks"],
            device=device,
            feature_set=feature_set,
            detector=detector or DEFAULT_DETECTOR,
        )
        p_value = (result.permutation_test or {}).get("p_value")
        comparison = {
            "table": str(folder / "table_iv.parquet"),
            "details": str(folder / "table_iv.json"),
            "models": bundles,
            "metrics": {"permutation_p_value": p_value},
        }
        logged = log_comparison(
            run, run_name, comparison, str(folder / "features.parquet"), register
        )
        return {"run": run.info, **logged}


def _print_record(logged: dict[str, Any], reads: str) -> None:
    from stylepredict.commands._output import info
    from stylepredict.tracking import browse_hint

    champion = logged.get("champion")
    reg = logged.get("registered")
    models = ", ".join(sorted(logged.get("models", {})))
    info(f"MLflow: run {logged['run']['run_id']} with model(s) {models}; {browse_hint()}")
    if champion is None:
        info("no champion: no candidate model (lr, svm, mlp, rnn) has a score")
    elif reg is not None:
        useful = "" if champion["beats_majority"] else " (does not beat the majority class)"
        info(
            f"registered {champion['model']} as {reg['name']}@{reg['alias']} "
            f"(version {reg['version']}, reading {reads}){useful}: `stylepredict score` and "
            "the nightly flow now use it"
        )


def _pct(value: float | None) -> str:
    return "–" if value is None else f"{100 * value:.1f}"


def print_comparison(result: ComparisonResult) -> None:
    """Print the Table IV layout (percentages, 95 % intervals, p-values) with the protocol."""
    from rich.table import Table

    from stylepredict.commands._output import print_table, stderr_console

    console = stderr_console()
    table = Table(title="Behaviour prediction (weighted accuracy = balanced accuracy)")
    for col in ("method", "weighted acc %", "95 % CI", "p", "vs best baseline", "acc %", "n"):
        table.add_column(col, justify="left" if col == "method" else "right", no_wrap=True)
    for r in result.table.iter_rows(named=True):
        ci = "" if r["ci_low"] is None else f"[{_pct(r['ci_low'])}, {_pct(r['ci_high'])}]"
        p = "–" if r["p_value"] is None else f"{r['p_value']:.3f}"
        if r["diff_vs_baseline"] is None:
            vs = ""
        elif r["p_vs_baseline"] is None:  # too few episodes to judge (stats.paired_judgeable)
            vs = f"{100 * r['diff_vs_baseline']:+.1f} [—] p=—"
        else:
            vs = (
                f"{100 * r['diff_vs_baseline']:+.1f} [{100 * r['diff_ci_low']:+.1f}, "
                f"{100 * r['diff_ci_high']:+.1f}] p={r['p_vs_baseline']:.3f}"
            )
        table.add_row(
            r["label"], _pct(r["weighted_accuracy"]), ci, p, vs, _pct(r["accuracy"]), str(r["n"])
        )
    for name, why in result.skipped.items():
        table.add_row(name, "skipped", "", "", "", "", why)
    print_table(table)
    counts = ", ".join(f"{k}: {v}" for k, v in result.class_counts.items())
    proto = result.protocol
    console.print(f"labelled agents: {counts}; splitter: {proto.get('splitter')}")
    console.print(f"tuning: {proto.get('tuning')}; permutation: {proto.get('permutation')}")
    if proto.get("dropped_columns"):
        console.print(f"observation-length columns dropped: {', '.join(proto['dropped_columns'])}")
    if not_judged := proto.get("paired_not_judged"):
        why = "; ".join(sorted(set(not_judged.values())))
        console.print(
            f"[yellow]warning: vs best baseline: too few to judge for {len(not_judged)} row(s) "
            f"({why}): the paired interval and p are left out (—), only the difference is "
            "shown[/]"
        )
    missing = proto.get("labels_not_in_tracks", 0)
    if missing:
        console.print(f"[yellow]{missing} label(s) name no agent of the tracks (left out)[/]")


def _s(value: float | None, digits: int = 2) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _print_tde(summary: pl.DataFrame) -> None:
    from rich.table import Table

    from stylepredict.commands._output import print_table

    table = Table(title="Time deviation error \\[s] beside chance on the same windows")
    for col in (
        "style",
        "scored",
        "unscored",
        "|TDE| mean",
        "median",
        "signed",
        "≤1 s",
        "random",
        "≤1 s random",
        "centre",
        "peer",
    ):
        table.add_column(col)
    for r in summary.iter_rows(named=True):
        if r["n_scored"] + r["n_unscored"] == 0:
            continue
        table.add_row(
            r["abbreviation"],
            str(r["n_scored"]),
            str(r["n_unscored"]),
            _s(r["mean_tde_s"]),
            _s(r["median_tde_s"]),
            _s(r["mean_signed_s"]),
            _s(r["within_1s"]),
            _s(r["chance_random_s"]),
            _s(r["within_1s_random"]),
            _s(r["chance_centre_s"]),
            _s(r["chance_peer_s"]),
        )
    print_table(table)


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""

    @app.command("evaluate", epilog=EVALUATE_EXAMPLE)
    def evaluate(
        tracks: Path = typer.Option(
            ...,
            "--tracks",
            help="Training tracks (Parquet, the generic CSV, or a log/dataset file `ingest` "
            "reads).",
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
            200,
            "--permutations",
            min=0,
            help="Label permutations per row (0: no p-values; 200 resolve p to 0.005).",
        ),
        radius: float = typer.Option(20.0, "--radius", help="Graph radius [m]."),
        kinematic: bool = typer.Option(
            False,
            "--kinematic/--centrality-only",
            help="The StylePredict rows read the paper's centrality features (default) or "
            "centrality plus 4 speed/acceleration statistics (the rows then say so). The "
            "reference rows show kinematics separately either way.",
        ),
        feature_set: str = typer.Option(
            "paper",
            "--feature-set",
            help="What the StylePredict rows (lr, svm, mlp) read: paper (SLE/SIE and "
            "centrality), events (detected events per minute and their scores, no counts) or "
            "paper+events. The reference rows on events are added either way.",
        ),
        detector: str | None = typer.Option(
            None,
            "--detector",
            help="The event detector of the event features (default: the default detector of "
            "`stylepredict detect`).",
        ),
        references: bool = typer.Option(
            True,
            "--references/--no-references",
            help="Add the reference rows: centrality + kinematics, kinematics only, graph-only "
            "embedding, observation length only, speed only.",
        ),
        within_episode: bool = typer.Option(
            False,
            "--within-episode-permutation",
            help="Permute labels within each episode (default: across all agents).",
        ),
        bootstrap: int = typer.Option(
            1000,
            "--bootstrap",
            min=0,
            help="Episode-bootstrap resamples of the 95 % intervals (0: no intervals).",
        ),
        rate: float = typer.Option(10.0, "--rate", help="Grid rate for CSV tracks [Hz]."),
        pad_s: float = typer.Option(2.0, "--pad", help="TDE window padding per maneuver [s]."),
        seed: int = typer.Option(
            0, "--seed", min=0, help="Seed of splits, models and permutations."
        ),
        device: str = typer.Option("cpu", "--device", help="torch device (cpu, cuda, auto)."),
        drop_invalid: bool = typer.Option(
            False, "--drop-invalid", help="Drop and count bad rows instead of failing."
        ),
        use_mlflow: bool = typer.Option(
            True,
            "--mlflow/--no-mlflow",
            help="Log the comparison and every refitted model to MLflow "
            "(MLFLOW_TRACKING_URI, default ./mlflow.db).",
        ),
        register: bool = typer.Option(
            True,
            "--register/--no-register",
            help="Register the champion (best weighted accuracy, ties to the simpler model) as "
            "stylepredict-behavior@champion (needs --mlflow).",
        ),
    ) -> None:
        """Compare the StylePredict rows, baselines and reference rows, with uncertainty."""
        from stylepredict import tracking
        from stylepredict.commands._inputs import read_annotation_sources, read_labels_sources
        from stylepredict.commands._output import info, progress_bar
        from stylepredict.detection import DEFAULT_DETECTOR
        from stylepredict.errors import ConfigError
        from stylepredict.evaluation.annotations import annotations_on_tracks_axis
        from stylepredict.evaluation.tde import tde_json, tde_per_maneuver, tde_summary
        from stylepredict.ingest import read_input
        from stylepredict.models.choices import check_detector, check_feature_set
        from stylepredict.models.evaluation import compare_models
        from stylepredict.safeio import check_output, write_text

        check_feature_set(feature_set)
        detector = detector or DEFAULT_DETECTOR
        check_detector(detector)

        test_labels = test_labels or None
        if (test_tracks is None) != (test_labels is None):
            raise ConfigError("--test-tracks and --test-labels go together")
        read_paths: list[str | Path] = [tracks, *labels, *(test_labels or []), *(annotations or [])]
        if test_tracks is not None:
            read_paths.append(test_tracks)
        if json_out is not None:
            check_output(json_out, read_paths)
        names = [m.strip() for m in models.split(",") if m.strip()]
        from stylepredict.models.evaluation import ROW_SPECS

        if unknown := [m for m in names if m not in ROW_SPECS]:  # before the engine runs
            raise ConfigError(
                f"--models: unknown row {unknown[0]!r} (rows: {', '.join(ROW_SPECS)})"
            )
        if not pad_s >= 0:
            raise ConfigError(f"--pad must be ≥ 0 s, got {pad_s}")
        on_invalid: Literal["raise", "drop"] = "drop" if drop_invalid else "raise"
        label_df = read_labels_sources(labels)
        test_label_df = (
            read_labels_sources(test_labels, "--test-labels") if test_labels is not None else None
        )
        annotation_df = read_annotation_sources(annotations, rate=rate) if annotations else None
        if json_out is not None and json_out.is_dir():
            raise ConfigError(f"--json {json_out}: is a folder, give a file name")
        # the run opens before any work (an unreachable store fails first) and ends FAILED
        # on any error
        run_name = f"evaluate {tracks.name}: {','.join(names)} (seed {seed})"
        with tracking.start_run("evaluate", run_name, enabled=use_mlflow) as run:
            info("engine: centrality → polynomials → SLE/SIE features")
            train_read = read_input(tracks, rate=rate, on_invalid=on_invalid)
            train = _engine_inputs(train_read.tracks, radius, kinematic)
            origins = train_read.origins
            test = None
            if test_tracks is not None and test_label_df is not None:
                test_read = read_input(test_tracks, rate=rate, on_invalid=on_invalid)
                test = _engine_inputs(test_read.tracks, radius, kinematic)
                test["labels_df"] = test_label_df
                origins = test_read.origins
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
                    references=references,
                    n_bootstrap=bootstrap,
                    permutation_scheme="within-episode" if within_episode else "all",
                    progress=lambda done, total: update(done, total=total),
                    feature_set=feature_set,
                    detector=detector,
                )
            print_comparison(result)
            payload = result.as_json()
            tde = None
            if annotation_df is not None:
                engine = (test or train)["_result"]
                # annotated on the input's axis (the tracks' episodes start at 0, SPEC §1)
                on_grid = annotations_on_tracks_axis(annotation_df, origins, engine.rates)
                per = tde_per_maneuver(engine.styles, on_grid, engine.rates, pad_s=pad_s)
                summary = tde = tde_summary(per)
                _print_tde(summary)
                payload["tde"] = tde_json(summary)
                payload["tde_maneuvers"] = per.to_dicts()
                payload["tde_pad_s"] = pad_s
            if run is not None:
                # the protocol, and the TDE table beside its chance references
                run.params(
                    {
                        "folds": folds,
                        "permutations": permutations,
                        "bootstrap": bootstrap,
                        "tune": tune,
                        "within_episode": within_episode,
                        "kinematic": kinematic,
                        "detector": detector,
                        "tde_pad_s": pad_s,
                    }
                )
                if tde is not None:
                    run.table("tde_summary", tde)
                logged = record_evaluation(
                    run,
                    run_name,
                    result,
                    train,
                    label_df,
                    names,
                    tracks,
                    seed,
                    device,
                    register,
                    feature_set,
                    detector,
                )
                reads = f"the {feature_set} feature set " + (
                    "with speed/acceleration summaries" if kinematic else "without kinematics"
                )
                _print_record(logged, reads)
                payload["mlflow"] = {
                    "run": logged["run"],
                    "models": logged["models"],
                    "champion": logged["champion"],
                    "registered": logged.get("registered"),
                }
            if json_out is not None:
                write_text(json.dumps(payload, indent=2, default=str), json_out, read_paths)
