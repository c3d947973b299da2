"""The paper's Tables I–V, regenerated, with the paper's numbers beside ours (SPEC §5, §8, §11).

One entry point, ``paper_tables(out_dir, preset, seed, ...)``:

1. simulates the Table II settings (``pipeline.sim_study``: MCAP written and read back through
   ingestion), and the default cell again under the speed-matched control;
2. runs the engine on every episode (noise-free, and once per noise level ε on the default
   setting), and on a user's real dataset when given;
3. builds the tables (``report.builders``): Table I (separation of the classes per style),
   Table II (TDE by density, noise and lanes, pooled and per style, beside a random frame;
   each noise row paired with the noise-free run on the maneuvers both scored),
   Table III (TDE per style with the random, centre and peer references, simulated and real;
   and every detector of ``stylepredict.detect`` against reference events, with the
   random-frame and window-centre references),
   Table IV (every row of ``models.evaluation.compare_models`` with its 95 % interval, p-value
   and paired comparison with the best baseline: simulation, speed-matched simulation, real),
   Table V (navigation, or a note that it was not run).

**Decision (Table II):** the paper does not say which (N, L) its density and noise columns hold
fixed; here the other axis stays at the default (N = 20, L = 4) and that cell is simulated once
and shared by the three columns.

Every table is a polars DataFrame with ``paper_*`` columns; ``TableSet`` keeps the notes (which
splitter ran, what was not run and why) and the engine results the figures draw on. Same seed →
same tables: the simulator, the engine's noise, every model, bootstrap and permutation are
seeded from ``seed``.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import polars as pl

from stylepredict.engine.features import EngineParams, EngineResult, run_engine
from stylepredict.errors import ConfigError
from stylepredict.pipeline.sim_study import SimData, combined_result, simulate_data
from stylepredict.report.builders import (
    TABLE_II_PAIRED,
    table_i,
    table_ii,
    table_ii_note,
    table_iii_detector_rows,
    table_iii_rows,
    table_iv_rows,
    table_v_from,
    tde_step_frames,
)
from stylepredict.report.paper import PAPER_TABLE_IV
from stylepredict.report.presets import Preset, get_preset

SPEED_MATCHED_DATASET = "simulation speed-matched"  # Table IV's speed-matched column


@dataclass
class TableSet:
    """What one ``paper_tables`` run produced.

    Attributes:
        tables: name (``table_i`` … ``table_v``) → table.
        notes: name → a one-line note (source, what was not run and why).
        data: the simulated data (for figures).
        params: everything the run depended on (JSON-ready).
        seconds: wall time per stage and in total.
        extra: comparison protocols and the like.
        sim_result: the engine result on all noise-free simulated episodes (for figures).
        sim_tde: its TDE tables (``per_maneuver``, ``summary``).
        sim_annotations: the simulator's intervals in the annotation schema.
    """

    tables: dict[str, pl.DataFrame]
    notes: dict[str, str]
    data: SimData
    params: dict[str, Any]
    seconds: dict[str, float]
    extra: dict[str, Any] = field(default_factory=dict)
    sim_result: EngineResult | None = None
    sim_tde: dict[str, pl.DataFrame] = field(default_factory=dict)
    sim_annotations: pl.DataFrame | None = None

    def metrics(self) -> dict[str, float]:
        """Flat metrics for MLflow: TDE per Table II cell and style, accuracy per model."""
        out: dict[str, float] = {}
        # each TDE beside its chance reference (a random frame of the same window), where the
        # table has one
        for row in self.tables["table_ii"].iter_rows(named=True):
            key = f"table_ii.{row['axis']}.{row['value']:g}.{row['abbreviation']}"
            # the noise rows' paired comparison with the noise-free run (TABLE_II_PAIRED)
            for col in ("tde_s", "chance_random_s", *TABLE_II_PAIRED):
                if row.get(col) is not None:
                    out[f"{key}.{col}"] = row[col]
        for row in self.tables["table_iii"].iter_rows(named=True):
            key = f"table_iii.{row['dataset']}.{row['abbreviation']}"
            for col in ("tde_s", "chance_random_s"):
                if row.get(col) is not None:
                    out[f"{key}.{col}"] = row[col]
        if "table_iii_detectors" in self.tables:
            for row in self.tables["table_iii_detectors"].iter_rows(named=True):
                key = f"table_iii_detectors.{row['dataset']}.{row['detector']}.{row['style']}"
                for col in (
                    "recall",
                    "recall_ci_low",
                    "recall_ci_high",
                    "precision",
                    "precision_ci_low",
                    "precision_ci_high",
                    "median_abs_dt_s",
                ):
                    value = row[col]
                    if value is not None and math.isfinite(value):
                        out[f"{key}.{col}"] = value
        for row in self.tables["table_iv"].iter_rows(named=True):
            if row["weighted_accuracy_pct"] is not None:
                key = f"table_iv.{row['dataset']}.{row['model']}"
                out[f"{key}.weighted_accuracy_pct"] = row["weighted_accuracy_pct"]
                for col in ("ci_low_pct", "ci_high_pct", "p_value"):
                    if row[col] is not None:
                        out[f"{key}.{col}"] = row[col]
        for row in self.tables["table_i"].iter_rows(named=True):
            if row["auc"] is not None and row["class"] == "aggressive":
                out[f"table_i.{row['abbreviation']}.auc"] = row["auc"]
        for k, v in self.seconds.items():
            out[f"seconds.{k}"] = v
        # MLflow metric names allow alphanumerics, _ - . space : / only (dataset names vary)
        return {re.sub(r"[^\w\-. :/]", "_", k): v for k, v in out.items()}


def paper_tables(
    out_dir: str | Path,
    preset: str | Preset = "quick",
    seed: int = 0,
    params: EngineParams | None = None,
    real_tracks: str | Path | None = None,
    real_annotations: str | Path | None = None,
    real_labels: str | Path | None = None,
    real_name: str | None = None,
    nav_dir: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
    feature_set: str = "paper",
    dask_address: str | None = None,
) -> TableSet:
    """Regenerate Tables I–V (see the module docstring).

    Args:
        out_dir: working folder (simulated logs under ``out_dir/sim``, the navigation grid
            under ``out_dir/nav`` when the preset runs it).
        preset: ``test``, ``quick`` or ``full`` (or a ``Preset``).
        seed: seed of the simulation, the engine's noise and the models.
        params: engine parameters.
        real_tracks: a real dataset's tracks: Parquet, the generic CSV, or a dataset/log file
            that ``ingest.read_input`` reads.
        real_annotations: its annotation file (Table III).
        real_labels: its labels file (Table IV).
        real_name: the dataset's name in the tables (default: the tracks file's stem).
        nav_dir: a finished ``nav grid`` folder for Table V.
        progress: called with one-line messages.
        feature_set: what Table IV's StylePredict rows read (``models.feature_sets``:
            ``paper``, ``events`` or ``paper+events``).
        dask_address: ``tcp://host:port`` of a ``dask scheduler``: the episodes and the
            per-cell engine runs go to its workers (they must see ``out_dir``); default: the
            preset's local worker processes. The tables do not depend on where they ran.

    Returns:
        The ``TableSet``.

    Raises:
        ConfigError: unknown preset, annotations or labels without tracks.
        ReportError, IngestError, TracksError, MetricsError, ModelError: bad inputs.
        SimulationError: the Dask scheduler cannot be reached.
    """
    from stylepredict.models.choices import check_feature_set
    from stylepredict.sim.cluster import open_executor

    p = get_preset(preset) if isinstance(preset, str) else preset
    check_feature_set(feature_set)
    with open_executor(dask_address, p.workers) as executor:
        return _paper_tables(
            out_dir,
            p,
            seed,
            params,
            real_tracks,
            real_annotations,
            real_labels,
            real_name,
            nav_dir,
            progress,
            executor,
            feature_set,
        )


def _paper_tables(
    out_dir: str | Path,
    p: Preset,
    seed: int,
    params: EngineParams | None,
    real_tracks: str | Path | None,
    real_annotations: str | Path | None,
    real_labels: str | Path | None,
    real_name: str | None,
    nav_dir: str | Path | None,
    progress: Callable[[str], None] | None,
    executor: Executor | None,
    feature_set: str,
) -> TableSet:
    """``paper_tables`` with an open executor (None: in this process)."""
    from stylepredict.pipeline import maneuvers_as_annotations

    if (real_annotations or real_labels) and not real_tracks:
        raise ConfigError("--annotations and --labels need --tracks (the dataset they annotate)")
    if real_tracks and not (real_annotations or real_labels):
        raise ConfigError("--tracks needs --annotations (Table III) and/or --labels (Table IV)")
    for option, given in (
        ("--tracks", real_tracks),
        ("--annotations", real_annotations),
        ("--labels", real_labels),
    ):
        if given is not None and not Path(given).exists():
            raise ConfigError(f"{option} {given}: no such file")  # before minutes of simulation
    say = progress or (lambda _msg: None)
    params = params or EngineParams()
    started = time.perf_counter()
    out = Path(out_dir)
    if nav_dir is None and p.nav:  # the grid this run trains: refused now, not after Table IV
        from stylepredict.nav.grid import check_grid_settings, grid_settings

        check_grid_settings(
            out / "nav", grid_settings(p.nav, seed, 10_000, None, None, "vector"), record=False
        )
    data = simulate_data(out, p, seed, params, progress=say, executor=executor)
    seconds = dict(data.seconds)
    notes: dict[str, str] = {}
    extra: dict[str, Any] = {}

    say("tables I–III")
    start = time.perf_counter()
    all_tracks = data.all_tracks()
    all_labels = data.all_labels()
    sim_result = combined_result(list(data.results.values()), list(data.tracks.values()), params)
    t1 = table_i(sim_result.features, all_labels)
    t2 = table_ii(data, p, seed)
    sim_annotations = maneuvers_as_annotations(data.all_maneuvers())
    sim_tde = tde_step_frames(sim_result, sim_annotations)
    t3 = [table_iii_rows("simulation", sim_tde["summary"])]
    from stylepredict.detection import DEFAULT_DETECTOR, DETECTORS, detect_on
    from stylepredict.detection.reference import crossing_references, simulator_references

    sim_events = {d: detect_on(executor, all_tracks, d) for d in DETECTORS}
    t3_detect = [
        table_iii_detector_rows(
            "simulation",
            all_tracks,
            simulator_references(all_tracks, data.all_maneuvers()),
            "simulator ground truth",
            detected=sim_events,
        )
    ]
    detect_note = (
        "simulation: against the lane-index flip, the passing moment, weaving's middle and "
        "overspeeding's onset (no posted limit given: overspeeding is relative to neighbours)"
    )
    notes["table_i"] = (
        f"{all_labels.height} simulated agents over {data.index.height} episodes; AUC = "
        "P(SLE_max aggressive > conservative)"
    )
    notes["table_ii"] = table_ii_note(p)
    real_tracks_df: pl.DataFrame | None = None
    real_result: EngineResult | None = None
    real_events: dict[str, pl.DataFrame] = {}  # detected once, for Tables III and IV
    origins: dict[str, float] = {}
    name = real_name or (Path(real_tracks).stem if real_tracks else "")
    if real_tracks:
        from stylepredict.ingest import read_input

        real_read = read_input(real_tracks)
        real_tracks_df, origins = real_read.tracks, real_read.origins
        real_result = run_engine(real_tracks_df, params)
    if real_result is not None and real_tracks_df is not None and real_annotations:
        from stylepredict.detection.reference import references_on_tracks_axis
        from stylepredict.evaluation.annotations import (
            annotations_on_tracks_axis,
            read_annotations,
        )

        rates = dict(real_result.rates)
        rate = next(iter(rates.values())) if rates else 10.0
        # annotated on the input's own axis; the tracks' episodes start at 0 (SPEC §1)
        real_ann = annotations_on_tracks_axis(
            read_annotations(real_annotations, rate=rate), origins, rates
        )
        real_tde = tde_step_frames(real_result, real_ann)
        t3.append(table_iii_rows(name, real_tde["summary"]))
        extra[f"table_iii.{name}.per_maneuver"] = real_tde["per_maneuver"].to_dicts()
        try:
            confirmed, ambiguous = crossing_references(real_annotations)
        except ConfigError as exc:
            detect_note += f"; {name}: no detector rows ({exc})"
        else:
            confirmed = references_on_tracks_axis(confirmed, origins)
            ambiguous = references_on_tracks_axis(ambiguous, origins)
            real_events = {d: detect_on(executor, real_tracks_df, d) for d in DETECTORS}
            t3_detect.append(
                table_iii_detector_rows(
                    name,
                    real_tracks_df,
                    confirmed,
                    "lane-boundary crossing",
                    ambiguous=ambiguous,
                    styles=("lane_change",),
                    detected=real_events,
                )
            )
            detect_note += (
                f"; {name}: confirmed lane changes against the boundary crossing, detections "
                "near an unconfirmed switch left out of the precision"
            )
    notes["table_iii"] = (
        "TDE = |t_detect − t_ref| (event time where the annotation has one, else E[T]); chance "
        "on the same windows: random = exact expectation of a uniform frame, centre = window "
        "centre, peer = the same detector on agents of the episode without the maneuver; "
        "simulation: all noise-free episodes"
        + (f"; {name}: {real_annotations}" if real_annotations else "; no real dataset given")
    )
    seconds["tables_i_iii"] = time.perf_counter() - start

    say("table IV (classifiers)")
    start = time.perf_counter()
    t4_sim, info = table_iv_rows(
        "simulation",
        sim_result,
        all_tracks,
        all_labels,
        p,
        seed,
        feature_set,
        executor,
        events=sim_events[DEFAULT_DETECTOR],
    )
    t4 = [t4_sim]
    extra["table_iv.simulation"] = info
    matched_note = ""
    if data.speed_matched is not None:
        m = data.speed_matched
        t4_matched, info_matched = table_iv_rows(
            SPEED_MATCHED_DATASET, m.result, m.tracks, m.labels, p, seed, feature_set, executor
        )
        t4.append(t4_matched)
        extra[f"table_iv.{SPEED_MATCHED_DATASET}"] = info_matched
        matched_note = (
            f"; {SPEED_MATCHED_DATASET}: {p.speed_matched_episodes} episode(s) of the default "
            "cell, both classes with desired speed uniform in 26–39 m/s (they differ only in "
            "gaps, accelerations and lane-change parameters), "
            + info_matched["protocol"]["splitter"]
        )
    if real_result is not None and real_tracks_df is not None and real_labels:
        from stylepredict.models.labels import read_labels

        t4_real, info_real = table_iv_rows(
            name,
            real_result,
            real_tracks_df,
            read_labels(real_labels),
            p,
            seed,
            feature_set,
            executor,
            events=real_events.get(DEFAULT_DETECTOR),
        )
        t4.append(t4_real)
        extra[f"table_iv.{name}"] = info_real
    left_out = [m for m in PAPER_TABLE_IV if m not in p.models]
    real_note = "".join(
        f"; {k.removeprefix('table_iv.')}: {v['protocol']['splitter']}"
        for k, v in extra.items()
        if k.startswith("table_iv.")
        and k not in ("table_iv.simulation", f"table_iv.{SPEED_MATCHED_DATASET}")
    )
    notes["table_iv"] = (
        f"simulation: {info['protocol']['splitter']}{matched_note}{real_note}; "
        f"nested search {'on' if p.tune else 'off'}; 95 % interval: {p.n_bootstrap} episode "
        "resamples; p: "
        + (
            f"{p.permutation_rounds} label permutations across all agents, each row refitted"
            + (
                ""
                if p.svm_permutation_rounds is None
                else " (the SVM row not permuted)"
                if p.svm_permutation_rounds == 0
                else f" ({p.svm_permutation_rounds} for the SVM row: p resolves to "
                f"{1 / (1 + p.svm_permutation_rounds):.3g})"
            )
            if p.permutation_rounds
            else f"not run in preset {p.name!r}"
        )
        + "; vs_baseline: the difference to the best baseline row, its paired episode-bootstrap "
        "interval and the p of a paired randomization test (predictions swapped within "
        "episodes); "
        "observation-length columns dropped from every input; "
        + (
            f"StylePredict rows read feature set {feature_set!r}; "
            if feature_set != "paper"
            else ""
        )
        + f"detected events (LR): the {DEFAULT_DETECTOR} detector's events per minute and "
        "scores per style (no counts); paper: Argoverse"
        + (f"; not run in preset {p.name!r}: {', '.join(left_out)}" if left_out else "")
    )
    seconds["table_iv"] = time.perf_counter() - start

    notes["table_iii_detectors"] = (
        "every detector of `stylepredict detect` with its default parameters; recall: share "
        "of reference events with a detection of the same agent and style within 1 s; "
        "precision: detections within 1.5 s of one; both with Wilson 95 % intervals (each "
        "reference or detection a trial); median |dt| counts a miss as infinite; "
        "random = a uniform frame of the reference window (exact expectation), centre = the "
        "window's centre (needs the reference span: not a detector); " + detect_note
    )
    tables = {
        "table_i": t1,
        "table_ii": t2,
        "table_iii": pl.concat(t3),
        "table_iii_detectors": pl.concat(t3_detect),
        "table_iv": pl.concat(t4),
    }
    start = time.perf_counter()
    if nav_dir is not None:  # a finished grid the user gives: read as it is
        nav_run_dir: str | Path | None = nav_dir
        t5, notes["table_v"] = table_v_from(nav_dir, None, seed)
    else:  # the preset's grid, trained (or resumed) under the run's folder
        nav_run_dir = out / "nav" if p.nav else None
        t5, notes["table_v"] = table_v_from(nav_run_dir, p.nav, seed)
    if t5 is not None:
        tables["table_v"] = t5
    seconds["table_v"] = time.perf_counter() - start
    seconds["total"] = time.perf_counter() - started
    run_params = {
        "preset": asdict(p),
        "seed": seed,
        "feature_set": feature_set,
        "engine": asdict(params),
        "real": {
            "tracks": str(real_tracks or ""),
            "annotations": str(real_annotations or ""),
            "labels": str(real_labels or ""),
            "name": name,
        },
        "nav_dir": str(nav_run_dir or ""),
    }
    return TableSet(
        tables, notes, data, run_params, seconds, extra, sim_result, sim_tde, sim_annotations
    )
