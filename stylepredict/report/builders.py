"""Pure table builders: engine results, TDE and comparisons in, one polars table out.

- **Table I**: the style ↔ centrality ↔ SLE/SIE mapping with the measured separation of
  aggressive from conservative agents (mean SLE_max per class, Cohen's d, AUC).
- **Table II**: TDE against the simulator's ground truth by density, noise and lanes, pooled
  and per style, beside the random-frame reference of the same windows; each noise row also
  compared with the noise-free run of the same episodes on the maneuvers both scored.
- **Table III**: TDE per style with the three chance references (random frame, window centre,
  peers) per dataset; and the detectors' rows (``table_iii_detector_rows``: every detector of
  ``stylepredict.detect`` against reference events, recall, precision and median |dt| beside
  the random-frame and window-centre references).
- **Table IV**: every row of ``models.evaluation.compare_models`` with its 95 % interval,
  permutation p-value and paired comparison with the best baseline.
- **Table V**: navigation, read from a finished grid, run, or reported as not run.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import polars as pl

from stylepredict.engine.features import EngineResult
from stylepredict.engine.styles import STYLE_ABBREVIATIONS
from stylepredict.evaluation.stats import auc, cohens_d
from stylepredict.evaluation.tde import PAIRED_COLUMNS, PAIRED_SCHEMA
from stylepredict.pipeline.sim_study import SimData
from stylepredict.report import ReportError
from stylepredict.report.paper import (
    CONSERVATIVE_MIRROR,
    PAPER_TABLE_I,
    PAPER_TABLE_II,
    PAPER_TABLE_III,
    PAPER_TABLE_IV,
)
from stylepredict.report.presets import Preset


def table_i(features: pl.DataFrame, labels: pl.DataFrame) -> pl.DataFrame:
    """Table I with the measured separation of aggressive from conservative agents.

    Args:
        features: per-agent features (``episode_id, agent_id, sle_max_<style>``).
        labels: ``episode_id, agent_id, behavior``.

    Returns:
        One row per row of the paper's Table I: ``class, style, abbreviation, centrality, sle,
        sie, paper_sle, sle_mean_aggressive, sle_mean_conservative, cohens_d, auc,
        n_aggressive, n_conservative, series``. ``series`` names the feature measured; the
        conservative rows read the low end of an aggressive style's series, so their numbers
        repeat it.

    Raises:
        ReportError: no agent has both features and a label.
    """
    joined = features.join(
        labels.select("episode_id", "agent_id", "behavior"), on=["episode_id", "agent_id"]
    )
    if joined.height == 0:
        raise ReportError("Table I: no agent has both features and a label")
    aggressive = joined.filter(pl.col("behavior") == "aggressive")
    conservative = joined.filter(pl.col("behavior") == "conservative")
    rows = []
    for cls, style, centrality, sle, sie, claim in PAPER_TABLE_I:
        measured = CONSERVATIVE_MIRROR.get(style, style)
        col = f"sle_max_{measured}"
        a = aggressive[col].cast(pl.Float64).to_numpy()
        c = conservative[col].cast(pl.Float64).to_numpy()
        rows.append(
            {
                "class": cls,
                "style": style,
                "abbreviation": STYLE_ABBREVIATIONS.get(style, ""),
                "centrality": centrality,
                "sle": sle,
                "sie": sie,
                "paper_sle": claim,
                "sle_mean_aggressive": float(a.mean()) if a.size else None,
                "sle_mean_conservative": float(c.mean()) if c.size else None,
                "cohens_d": _none_if_nan(cohens_d(a, c)),
                "auc": _none_if_nan(auc(a, c)),
                "n_aggressive": int(a.size),
                "n_conservative": int(c.size),
                "series": col,  # last: long, and the measured numbers matter more on screen
            }
        )
    return pl.DataFrame(rows)


def _none_if_nan(value: float) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def tde_step_frames(result: EngineResult, annotations: pl.DataFrame) -> dict[str, pl.DataFrame]:
    """TDE per maneuver and per style of an in-memory engine result (``pipeline.tde_step``'s twin).

    Args:
        result: the engine result (its ``styles`` and ``rates`` are used).
        annotations: reference intervals in the annotation schema.

    Returns:
        ``per_maneuver`` and ``summary`` (``evaluation.tde.tde_summary``).
    """
    from stylepredict.evaluation.annotations import validate_annotations
    from stylepredict.evaluation.tde import tde_per_maneuver, tde_summary

    per = tde_per_maneuver(result.styles, validate_annotations(annotations), dict(result.rates))
    return {"per_maneuver": per, "summary": tde_summary(per)}


TABLE_II_NOTE = (
    "the paper's noise column (0.001–0.05 s) reads as the change in TDE that noise causes, "
    "not as an absolute TDE; here each noise row is an absolute TDE, beside the noise-free one. "
    "Noise scores maneuvers the noise-free run leaves unscored (a flat series, e.g. of an agent "
    "with no neighbour in range), so a noise row's tde_s and n_scored cover other maneuvers "
    "than the noise-free row's; the paired columns compare the two runs on the maneuvers "
    "both scored: delta_tde_s = tde_paired_s − tde_paired_clean_s with its 95 % "
    "episode-bootstrap interval"
)


def table_ii_note(preset: Preset) -> str:
    """Table II's note: the sizes, what is measured, and how to read the noise rows."""
    return (
        f"{preset.episodes} episode(s) of {preset.duration:g} s per setting; TDE against the "
        "simulator's ground-truth intervals, pooled (the paper's number) and per style, beside "
        f"a random frame of the same windows; {TABLE_II_NOTE}"
    )


#: Table II's columns, in order (the paired ones are null outside the noise rows).
TABLE_II_SCHEMA: dict[str, pl.DataType] = {
    "axis": pl.String(),
    "value": pl.Float64(),
    "setting": pl.String(),
    "style": pl.String(),
    "abbreviation": pl.String(),
    "episodes": pl.Int64(),
    "n_scored": pl.Int64(),
    "n_unscored": pl.Int64(),
    "tde_s": pl.Float64(),
    "median_tde_s": pl.Float64(),
    "within_1s": pl.Float64(),
    "chance_random_s": pl.Float64(),
    "within_1s_random": pl.Float64(),
    "paper_tde_s": pl.Float64(),
    # the paired columns of ``evaluation.tde.paired_tde_summary`` (TABLE_II_PAIRED)
    **{c: PAIRED_SCHEMA[c] for c in PAIRED_COLUMNS if c != "n_paired_episodes"},
}
#: The paired columns of Table II (``evaluation.tde.paired_tde_summary``) it shows: all but
#: the count of episodes.
TABLE_II_PAIRED = tuple(c for c in PAIRED_COLUMNS if c != "n_paired_episodes")


def table_ii(data: SimData, preset: Preset, seed: int = 0) -> pl.DataFrame:
    """Table II: TDE [s] by density, noise and lanes, pooled and per style, paper beside.

    Args:
        data: the simulated study.
        preset: its sizes (``n_bootstrap``: resamples of the paired intervals).
        seed: seed of the episode bootstrap.

    Returns:
        ``TABLE_II_SCHEMA``: ``axis, value, setting, style, abbreviation, episodes, n_scored,
        n_unscored, tde_s, median_tde_s, within_1s, chance_random_s, within_1s_random,
        paper_tde_s`` — per (axis, value) one pooled row (``style = "overall"``, where the
        paper's number sits) and one row per style; the chance reference is the random frame
        of the same windows. A noise row also compares the noisy run with the noise-free one
        of the same episodes on the maneuvers both scored (``TABLE_II_PAIRED``,
        ``evaluation.tde.paired_tde_summary``); elsewhere those columns are null.
    """
    from stylepredict.evaluation.tde import paired_tde_summary
    from stylepredict.pipeline import maneuvers_as_annotations

    rows = []
    default = (preset.default_vehicles, preset.default_lanes)
    clean_tde: dict[tuple[int, int], dict[str, pl.DataFrame]] = {}
    annotations: dict[tuple[int, int], pl.DataFrame] = {}

    def cell_annotations(cell: tuple[int, int]) -> pl.DataFrame:
        if cell not in annotations:
            annotations[cell] = maneuvers_as_annotations(data.maneuvers[cell])
        return annotations[cell]

    def noise_free(cell: tuple[int, int]) -> dict[str, pl.DataFrame]:
        if cell not in clean_tde:
            clean_tde[cell] = tde_step_frames(data.results[cell], cell_annotations(cell))
        return clean_tde[cell]

    def add(axis: str, value: float, cell: tuple[int, int], result: EngineResult | None) -> None:
        paired: dict[str, dict[str, Any]] = {}
        if result is None:
            summary = noise_free(cell)["summary"]
        else:
            noisy = tde_step_frames(result, cell_annotations(cell))
            summary = noisy["summary"]
            table = paired_tde_summary(
                noise_free(cell)["per_maneuver"],
                noisy["per_maneuver"],
                n_resamples=preset.n_bootstrap,
                seed=seed,
            )
            paired = {r["style"]: r for r in table.iter_rows(named=True)}
        for r in summary.iter_rows(named=True):
            if r["style"] != "overall" and r["n_scored"] + r["n_unscored"] == 0:
                continue
            pair = paired.get(r["style"], {})
            rows.append(
                {
                    "axis": axis,
                    "value": float(value),
                    "setting": f"N={cell[0]}, L={cell[1]}"
                    + (f", ε={value:g}" if axis == "noise" else ""),
                    "style": r["style"],
                    "abbreviation": r["abbreviation"],
                    "episodes": int(data.tracks[cell]["episode_id"].n_unique()),
                    "n_scored": int(r["n_scored"]),
                    "n_unscored": int(r["n_unscored"]),
                    "tde_s": r["mean_tde_s"],
                    "median_tde_s": r["median_tde_s"],
                    "within_1s": r["within_1s"],
                    "chance_random_s": r["chance_random_s"],
                    "within_1s_random": r["within_1s_random"],
                    "paper_tde_s": (
                        PAPER_TABLE_II[axis].get(value) if r["style"] == "overall" else None
                    ),
                    **{c: pair.get(c) for c in TABLE_II_PAIRED},
                }
            )

    for n in preset.densities:
        add("density", n, (n, preset.default_lanes), None)
    for eps in preset.epsilons:
        add("noise", eps, default, data.noisy[float(eps)])
    for n_lanes in preset.lanes:
        add("lanes", n_lanes, (preset.default_vehicles, n_lanes), None)
    return pl.DataFrame(rows, schema=TABLE_II_SCHEMA)


TABLE_III_COLUMNS = (
    "n_censored",
    "mean_signed_s",
    "within_1s",
    "chance_random_s",
    "within_1s_random",
    "chance_centre_s",
    "chance_peer_s",
    "within_1s_peer",
    "mean_tde_uncensored_s",
)


def table_iii_rows(dataset: str, summary: pl.DataFrame) -> pl.DataFrame:
    """Table III rows of one dataset from a ``tde_summary``: TDE beside chance, per style.

    Args:
        dataset: the dataset's name.
        summary: ``evaluation.tde.tde_summary`` output.

    Returns:
        ``dataset, style, abbreviation, share, n_scored, n_unscored, tde_s, median_tde_s``,
        the chance references and censoring columns (``TABLE_III_COLUMNS``) and
        ``paper_<dataset>_tde_s`` for the paper's four real-world datasets; ``share`` is the
        style's fraction of the scored maneuvers. The last row is the pooled ``overall``.
    """
    per_style = summary.filter(pl.col("style") != "overall")
    total = int(per_style["n_scored"].sum())
    rows = []
    for row in summary.iter_rows(named=True):
        rows.append(
            {
                "dataset": dataset,
                "style": row["style"],
                "abbreviation": row["abbreviation"],
                "share": (row["n_scored"] / total) if total else None,
                "n_scored": int(row["n_scored"]),
                "n_unscored": int(row["n_unscored"]),
                "tde_s": row["mean_tde_s"],
                "median_tde_s": row["median_tde_s"],
                **{c: row[c] for c in TABLE_III_COLUMNS},
                **{f"paper_{k}_tde_s": v.get(row["style"]) for k, v in PAPER_TABLE_III.items()},
            }
        )
    schema: dict[str, Any] = {
        "dataset": pl.String(),
        "style": pl.String(),
        "abbreviation": pl.String(),
        "share": pl.Float64(),
        "n_scored": pl.Int64(),
        "n_unscored": pl.Int64(),
        "tde_s": pl.Float64(),
        "median_tde_s": pl.Float64(),
        **{c: (pl.Int64() if c == "n_censored" else pl.Float64()) for c in TABLE_III_COLUMNS},
        **{f"paper_{k}_tde_s": pl.Float64() for k in PAPER_TABLE_III},
    }
    return pl.DataFrame(rows, schema=schema)


#: Detector rows of Table III: the columns of ``detection.scoring.EventScore`` shown.
TABLE_III_DETECTOR_SCHEMA: dict[str, pl.DataType] = {
    "dataset": pl.String(),
    "detector": pl.String(),
    "style": pl.String(),
    "reference": pl.String(),
    "n_reference": pl.Int64(),
    "n_detected": pl.Int64(),
    "recall": pl.Float64(),
    "recall_ci_low": pl.Float64(),
    "recall_ci_high": pl.Float64(),
    "precision": pl.Float64(),
    "precision_ci_low": pl.Float64(),
    "precision_ci_high": pl.Float64(),
    "median_abs_dt_s": pl.Float64(),
    "median_abs_dt_matched_s": pl.Float64(),
    "recall_random": pl.Float64(),
    "median_abs_dt_random_s": pl.Float64(),
    "recall_centre": pl.Float64(),
    "median_abs_dt_centre_s": pl.Float64(),
    "precision_random": pl.Float64(),
    "direction_agreement": pl.Float64(),
}
#: Styles scored against the simulator's ground truth (``detection.reference``).
SIMULATOR_SCORED_STYLES = ("lane_change", "overtaking", "weaving", "overspeeding")


def _finite(value: float) -> float | None:
    """NaN (nothing to score) as null; an infinite median (more than half missed) stays."""
    return None if math.isnan(value) else float(value)


def table_iii_detector_rows(
    dataset: str,
    tracks: pl.DataFrame,
    references: pl.DataFrame,
    reference: str,
    ambiguous: pl.DataFrame | None = None,
    detectors: tuple[str, ...] | None = None,
    styles: tuple[str, ...] = SIMULATOR_SCORED_STYLES,
    detected: dict[str, pl.DataFrame] | None = None,
    executor: Any = None,
) -> pl.DataFrame:
    """Table III's detector rows of one dataset: every detector of ``stylepredict.detect``
    against reference events, beside the random-frame and window-centre references.

    Args:
        dataset: the dataset's name.
        tracks: its tracks (each detector runs on them with its default parameters).
        references: reference events (``detection.scoring.REFERENCE_SCHEMA``).
        reference: what the references are, in words (e.g. "lane-boundary crossing").
        ambiguous: references neither true nor false (left out of the precision).
        detectors: the detectors (default: every one of ``detection.DETECTORS``).
        styles: the styles to score (those with references are kept).
        detected: events already detected on ``tracks``, by detector name (the others are
            detected here).
        executor: where the detection runs, episodes spread over its workers
            (``detection.detect_on``); None: in this process.

    Returns:
        One row per (detector, style) with references (``TABLE_III_DETECTOR_SCHEMA``): recall
        (share of references with a detection within 1 s), precision (detections within
        1.5 s of a reference), each with its Wilson 95 % interval
        (``scoring.score_intervals``), median |dt| over every reference (a miss counts as
        infinite, so it is ``inf`` when more than half are missed) and over the matched ones,
        the chance references on the same windows, and the direction agreement where the
        references state a side.
    """
    from stylepredict.detection import DETECTORS, detect_on
    from stylepredict.detection.scoring import score_events, score_intervals

    present = set(references["style"].to_list())
    scored = [s for s in styles if s in present]
    rows = []
    for detector in detectors or DETECTORS:
        events = (detected or {}).get(detector)
        if events is None:
            events = detect_on(executor, tracks, detector)
        for style in scored:
            score = score_events(events, references, tracks, style, ambiguous=ambiguous)
            ci = score_intervals(score)
            rows.append(
                {
                    "dataset": dataset,
                    "detector": detector,
                    "style": style,
                    "reference": reference,
                    "n_reference": score.n_reference,
                    "n_detected": score.n_detected,
                    "recall": _finite(score.recall),
                    "recall_ci_low": _finite(ci["recall_ci"][0]),
                    "recall_ci_high": _finite(ci["recall_ci"][1]),
                    "precision": _finite(score.precision),
                    "precision_ci_low": _finite(ci["precision_ci"][0]),
                    "precision_ci_high": _finite(ci["precision_ci"][1]),
                    "median_abs_dt_s": _finite(score.median_abs_dt),
                    "median_abs_dt_matched_s": _finite(score.median_abs_dt_matched),
                    "recall_random": _finite(score.recall_random),
                    "median_abs_dt_random_s": _finite(score.median_abs_dt_random),
                    "recall_centre": _finite(score.recall_centre),
                    "median_abs_dt_centre_s": _finite(score.median_abs_dt_centre),
                    "precision_random": _finite(score.precision_random),
                    "direction_agreement": _finite(score.direction_agreement),
                }
            )
    return pl.DataFrame(rows, schema=TABLE_III_DETECTOR_SCHEMA)


TABLE_IV_SCHEMA: dict[str, pl.DataType] = {
    "dataset": pl.String(),
    "model": pl.String(),
    "row": pl.String(),
    "weighted_accuracy_pct": pl.Float64(),
    "ci_low_pct": pl.Float64(),
    "ci_high_pct": pl.Float64(),
    "p_value": pl.Float64(),
    "n_permutations": pl.Int64(),
    "vs_baseline": pl.String(),
    "diff_vs_baseline_pct": pl.Float64(),
    "diff_ci_low_pct": pl.Float64(),
    "diff_ci_high_pct": pl.Float64(),
    "p_vs_baseline": pl.Float64(),
    "accuracy_pct": pl.Float64(),
    "macro_f1": pl.Float64(),
    "weighted_accuracy_std_pct": pl.Float64(),
    "n": pl.Int64(),
    "paper_argoverse_pct": pl.Float64(),
}


def _pct(value: float | None) -> float | None:
    return None if value is None else 100.0 * value


def _compare(
    result: EngineResult,
    tracks: pl.DataFrame,
    labels: pl.DataFrame,
    preset: Preset,
    seed: int,
    feature_set: str = "paper",
    executor: Any = None,
    events: pl.DataFrame | None = None,
) -> Any:
    """``compare_models`` on an engine result with the preset's sizes (rows, permuted refits
    and the default detector's events, unless given, on ``executor`` when given)."""
    from stylepredict.detection import DEFAULT_DETECTOR, detect_on
    from stylepredict.models.evaluation import compare_models
    from stylepredict.models.inputs import classifier_sources
    from stylepredict.models.labels import validate_labels

    sources = classifier_sources(
        result.features,
        result.polynomials,
        tracks,
        result.params.radius,
        edges="dane" in preset.models,
    )
    return compare_models(
        labels_df=validate_labels(labels.select("episode_id", "agent_id", "behavior")),
        **sources,
        models=preset.models,
        n_splits=preset.folds,
        tune=preset.tune,
        permutation_rounds=preset.permutation_rounds,
        permutation_rounds_by_estimator=(
            {"svm": preset.svm_permutation_rounds}
            if preset.svm_permutation_rounds is not None
            else None
        ),
        random_state=seed,
        n_bootstrap=preset.n_bootstrap,
        feature_set=feature_set,
        executor=executor,
        events=events if events is not None else detect_on(executor, tracks, DEFAULT_DETECTOR),
        detector=DEFAULT_DETECTOR,
    )


def table_iv_rows(
    dataset: str,
    result: EngineResult,
    tracks: pl.DataFrame,
    labels: pl.DataFrame,
    preset: Preset,
    seed: int,
    feature_set: str = "paper",
    executor: Any = None,
    events: pl.DataFrame | None = None,
) -> tuple[pl.DataFrame, dict[str, Any]]:
    """Table IV rows of one dataset: ``compare_models`` on the engine's features (its permuted
    refits on ``executor``, a ``concurrent.futures.Executor``, when given; ``events``: the
    default detector's events of ``tracks`` when already detected).

    ``feature_set`` (``models.feature_sets``) is what the StylePredict rows read; the rows
    ``lr_events`` (detected events' rates and intensities) and ``lr_paper_events`` (centrality
    + events) are scored by the same protocol beside them.

    Returns:
        The rows (``TABLE_IV_SCHEMA``: the row's words in ``row``, weighted accuracy with its
        95 % episode-bootstrap interval and permutation p-value, the paired difference with
        the best baseline, the paper's Argoverse number where the paper has the row) and the
        comparison's JSON (protocol with the splitter, skipped rows, class counts).

    A dataset whose agents cannot be split by the protocol (one episode) gets one row that
    says so instead of scores.

    Raises:
        ModelError: misaligned inputs, labels that match no agent.
    """
    from stylepredict.models.evaluation import ProtocolError

    try:
        cmp = _compare(result, tracks, labels, preset, seed, feature_set, executor, events)
    except ProtocolError as exc:  # e.g. one episode: grouped CV impossible; said, not hidden
        row = {"dataset": dataset, "model": "all", "row": f"not scored: {exc}", "n": 0}
        frame = pl.DataFrame([row], schema=TABLE_IV_SCHEMA)
        return frame, {"protocol": {"splitter": f"not scored ({exc})"}, "skipped": {}}
    rows = []
    for row in cmp.table.iter_rows(named=True):
        rows.append(
            {
                "dataset": dataset,
                "model": row["model"],
                "row": row["label"],
                "weighted_accuracy_pct": _pct(row["weighted_accuracy"]),
                "ci_low_pct": _pct(row["ci_low"]),
                "ci_high_pct": _pct(row["ci_high"]),
                "p_value": row["p_value"],
                "n_permutations": row["n_permutations"],
                "vs_baseline": row["baseline"],
                "diff_vs_baseline_pct": _pct(row["diff_vs_baseline"]),
                "diff_ci_low_pct": _pct(row["diff_ci_low"]),
                "diff_ci_high_pct": _pct(row["diff_ci_high"]),
                "p_vs_baseline": row["p_vs_baseline"],
                "accuracy_pct": _pct(row["accuracy"]),
                "macro_f1": row["macro_f1"],
                "weighted_accuracy_std_pct": _pct(row["weighted_accuracy_std"]),
                "n": int(row["n"]),
                "paper_argoverse_pct": PAPER_TABLE_IV.get(row["model"]),
            }
        )
    for name, why in cmp.skipped.items():
        rows.append(
            {
                "dataset": dataset,
                "model": name,
                "row": f"skipped: {why}",
                "n": 0,
                "n_permutations": 0,
                "paper_argoverse_pct": PAPER_TABLE_IV.get(name),
            }
        )
    frame = pl.DataFrame(rows, schema=TABLE_IV_SCHEMA)
    info = {"protocol": cmp.protocol, "skipped": cmp.skipped, "class_counts": cmp.class_counts}
    return frame, info


ONE_SEED = (
    "one training seed: the intervals are over the evaluation episodes and do not cover "
    "training, which can move a cell by several of them (docs/REPORT.md, Table V over three "
    "training seeds); to compare policies, run `stylepredict nav grid --seed S` for several S "
    "and `stylepredict nav spread`"
)
NAV_NOT_RUN = (
    "not run: the navigation grid trains 12 DQN policies (quick nav preset: tens of minutes on "
    "2 cores); run `stylepredict nav grid --preset quick --out NAV` and pass `--nav NAV`, or "
    "use `--preset full`"
)


def table_v_from(
    nav_dir: str | Path | None, run_preset: str | None, seed: int
) -> tuple[pl.DataFrame | None, str]:
    """Table V: read a finished grid, run one (resumable), or report that it was not run.

    With ``run_preset`` (the grid this run trains), the folder goes through
    ``nav.grid.run_table_v`` even where its table is there already: it resumes from the
    finished settings and refuses a folder made with another preset or seed (before
    2026-12-25 an earlier run's table was read as it was). Without it, a finished grid's table
    is read as it is.

    Args:
        nav_dir: a folder holding ``table_v.parquet`` (``stylepredict nav grid``) or where to
            run the grid.
        run_preset: the navigation preset to run when no finished table is there, or None.
        seed: training seed.

    Returns:
        The table (``stylepredict.nav.evaluate.table_v``) or None, and a note saying where it
        came from.
    """
    from stylepredict.nav.evaluate import table_v

    if nav_dir is not None and run_preset is None:  # a finished grid, given to be read
        done = Path(nav_dir) / "table_v.parquet"
        if done.is_file():
            return table_v(pl.read_parquet(done)), f"read from {done}; {ONE_SEED}"
    if run_preset is None or nav_dir is None:
        return None, NAV_NOT_RUN
    from stylepredict.nav.grid import run_table_v

    start = time.perf_counter()
    table = run_table_v(nav_dir, preset=run_preset, seed=seed, track=False)
    seconds = time.perf_counter() - start
    return table, f"nav preset {run_preset!r}, trained in {seconds:.0f} s; {ONE_SEED}"
