"""The paper's Tables I–V, regenerated, with the paper's numbers beside ours (SPEC §5, §8, §11).

One entry point, ``paper_tables(out_dir, preset, seed, ...)``:

1. simulates the Table II settings with the project's simulator (``stylepredict.sim``), writes
   each episode as MCAP with its ground-truth sidecars and reads it back through the project's
   ingestion (``stylepredict.ingest.ingest_file``) — simulated traffic enters through the same
   door as real logs (SPEC §9);
2. runs the engine on every episode (noise-free, and once per noise level ε on the default
   setting);
3. builds the tables:

   - **Table I** — the style ↔ centrality ↔ SLE/SIE mapping, and per style the measured
     separation of aggressive from conservative agents: mean SLE_max per class, Cohen's d
     (pooled standard deviation) and the AUC = P(SLE_max of an aggressive agent > that of a
     conservative one), ties counted one half (the Mann–Whitney statistic / (n_a n_c)).
   - **Table II** — mean TDE (all styles pooled) against the simulator's ground-truth intervals
     by density N (L = 4), by noise ε (N = 20, L = 4) and by lanes L (N = 20).
     **Decision:** the paper does not say which (N, L) its density and noise columns hold fixed;
     here the other axis stays at the default (N = 20, L = 4) and that cell is simulated once
     and shared by the three columns.
   - **Table III** — TDE per style (OS/OT/SLC/W) with each style's share of the scored
     maneuvers: on all noise-free simulated episodes, and on a user's real dataset
     (tracks + annotation file) when given. The paper's four real-world rows are columns beside.
   - **Table IV** — weighted (balanced) accuracy of every model and baseline
     (``stylepredict.models.evaluation.compare_models``: grouped, stratified cross-validation,
     nested search), on the simulated agents and on a user's labelled dataset when given.
   - **Table V** — navigation (``stylepredict.nav``): read from a finished ``nav grid`` folder,
     run (resumable) when the preset asks for it, otherwise **not run**, with a note that says
     why and how — never invented numbers.

Every table is a polars DataFrame with ``paper_*`` columns; ``TableSet`` keeps the notes (what
was not run and why) and the engine results the figures draw on. Same seed → same tables:
the simulator, the engine's noise and every model are seeded from ``seed``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stylepredict.errors import ConfigError
from stylepredict.features import EngineParams, EngineResult, run_engine
from stylepredict.noise import PAPER_EPSILONS
from stylepredict.report import ReportError
from stylepredict.styles import STYLE_ABBREVIATIONS, STYLES

# --------------------------------------------------------------------------------------------
# The paper's numbers (SPEC §11)
# --------------------------------------------------------------------------------------------

#: Table II, simulation TDE [s] by axis and value.
PAPER_TABLE_II: dict[str, dict[float, float]] = {
    "density": {5: 0.08, 13: 0.15, 20: 0.56, 25: 0.79},
    "noise": {1e-4: 0.001, 1e-3: 0.001, 1e-2: 0.013, 1e-1: 0.050},
    "lanes": {2: 0.10, 4: 0.27, 6: 0.53, 8: 0.98},
}
#: Table III, real-world TDE [s] per dataset, in OS/OT/SLC/W order.
PAPER_TABLE_III: dict[str, dict[str, float]] = {
    "argoverse": dict(zip(STYLES, (0.25, 0.67, 0.23, 0.26), strict=True)),
    "singapore": dict(zip(STYLES, (0.54, 0.88, 1.21, 1.28), strict=True)),
    "apolloscape": dict(zip(STYLES, (0.74, 0.44, 0.39, 0.23), strict=True)),
    "traf": dict(zip(STYLES, (0.81, 0.38, 0.19, 0.06), strict=True)),
}
#: Table IV, weighted accuracy [%] on Argoverse (no number for the majority baseline).
PAPER_TABLE_IV: dict[str, float] = {
    "dane": 65.50,
    "cheung": 62.50,
    "lr": 69.90,
    "rnn": 70.80,
    "svm": 75.00,
    "mlp": 89.90,
}
#: Table I as the paper states it: (global class, style, centrality, SLE, SIE, paper's claim).
PAPER_TABLE_I: tuple[tuple[str, str, str, str, str, str], ...] = (
    ("aggressive", "overspeeding", "degree", "abs ζ_d′", "abs ζ_d″", "high"),
    ("aggressive", "overtaking", "closeness", "abs ζ_c′", "abs ζ_c″", "high"),
    ("aggressive", "sudden_lane_change", "closeness", "abs ζ_c′", "abs ζ_c″", "high"),
    ("aggressive", "weaving", "closeness", "# sharp critical points", "ε-sharpness", "high"),
    ("conservative", "driving_slowly", "degree", "abs ζ_d′ ≈ 0", "abs ζ_d″ low", "≈ 0"),
    ("conservative", "no_lane_change", "closeness", "abs ζ_c′ ≈ 0", "abs ζ_c″ low", "≈ 0"),
)
#: The conservative rows read the same series as an aggressive style (its low end).
CONSERVATIVE_MIRROR = {"driving_slowly": "overspeeding", "no_lane_change": "sudden_lane_change"}

# --------------------------------------------------------------------------------------------
# Presets
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Preset:
    """Sizes of one ``paper_tables`` run.

    Attributes:
        name: preset name.
        episodes: simulated episodes per Table II setting (the paper: 100).
        duration: episode length [s].
        densities: N values of Table II (at ``default_lanes``).
        lanes: L values of Table II (at ``default_vehicles``).
        epsilons: noise ε values of Table II (on the default setting).
        default_vehicles: N of the default setting.
        default_lanes: L of the default setting.
        aggressive_share: share of aggressive drivers.
        folds: outer cross-validation folds of Table IV.
        tune: nested hyper-parameter search in Table IV.
        permutation_rounds: label permutations of Table IV's permutation test.
        models: models of Table IV.
        nav: navigation preset to run for Table V, or None (Table V not run unless a finished
            grid folder is given).
        workers: simulation processes (1: in this process).
    """

    name: str
    episodes: int
    duration: float
    densities: tuple[int, ...] = (5, 13, 20, 25)
    lanes: tuple[int, ...] = (2, 4, 6, 8)
    epsilons: tuple[float, ...] = PAPER_EPSILONS
    default_vehicles: int = 20
    default_lanes: int = 4
    aggressive_share: float = 0.3
    folds: int = 5
    tune: bool = True
    permutation_rounds: int = 0
    models: tuple[str, ...] = ("lr", "rnn", "svm", "mlp", "dane", "cheung", "majority")
    nav: str | None = None
    workers: int = 2

    def settings(self) -> list[tuple[int, int]]:
        """The distinct (N, L) cells to simulate, the default one first."""
        cells = [(self.default_vehicles, self.default_lanes)]
        cells += [(n, self.default_lanes) for n in self.densities]
        cells += [(self.default_vehicles, n_lanes) for n_lanes in self.lanes]
        seen: list[tuple[int, int]] = []
        for c in cells:
            if c not in seen:
                seen.append(c)
        return seen


PRESETS: dict[str, Preset] = {
    # CI-sized: every row of every table, one short episode per cell, no inner search.
    # The torch models (rnn, mlp) are left out here (Table IV's note says so): they cost most of
    # the run; the reproducibility test covers them on a smaller scene.
    "test": Preset(
        "test",
        episodes=1,
        duration=10.0,
        folds=2,
        tune=False,
        workers=1,
        models=("lr", "svm", "dane", "cheung", "majority"),
    ),
    # a few minutes on the 2-core machine
    "quick": Preset("quick", episodes=3, duration=25.0, folds=3, tune=False),
    # the paper's sizes: 100 episodes per setting, 40 s each, the full navigation grid
    "full": Preset("full", episodes=100, duration=40.0, folds=5, tune=True, nav="full"),
}


def get_preset(name: str) -> Preset:
    """The preset called ``name``.

    Raises:
        ConfigError: no such preset.
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"preset must be one of {tuple(PRESETS)}, got {name!r}") from None


# --------------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------------


def cohens_d(a: np.ndarray, b: np.ndarray) -> float:
    """Cohen's d of ``a`` against ``b``: (mean a − mean b) / pooled standard deviation.

    Returns:
        d, or NaN when either group has fewer than 2 values or the pooled deviation is 0.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.size < 2 or b.size < 2:
        return math.nan
    pooled = ((a.size - 1) * a.var(ddof=1) + (b.size - 1) * b.var(ddof=1)) / (a.size + b.size - 2)
    if not pooled > 0:
        return math.nan
    return float((a.mean() - b.mean()) / math.sqrt(pooled))


def auc(positive: np.ndarray, negative: np.ndarray) -> float:
    """P(X_pos > X_neg) + ½ P(X_pos = X_neg), from ranks (the Mann–Whitney U / (n_p n_n)).

    Returns:
        The AUC, or NaN when a group is empty.
    """
    from scipy.stats import rankdata

    p = np.asarray(positive, dtype=np.float64)
    n = np.asarray(negative, dtype=np.float64)
    if p.size == 0 or n.size == 0:
        return math.nan
    ranks = rankdata(np.concatenate([p, n]))
    u = ranks[: p.size].sum() - p.size * (p.size + 1) / 2.0
    return float(u / (p.size * n.size))


# --------------------------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------------------------


@dataclass
class SimData:
    """The simulated episodes of one run, read back through ingestion, with the engine run.

    Attributes:
        tracks: (N, L) → tracks of that cell's episodes.
        labels: (N, L) → labels (one row per agent).
        maneuvers: (N, L) → ground-truth maneuver intervals.
        results: (N, L) → the noise-free engine result.
        noisy: ε → the engine result on the default cell with centrality noise ε.
        index: the simulator's episode index (one row per episode).
        seconds: wall time per stage.
    """

    tracks: dict[tuple[int, int], pl.DataFrame]
    labels: dict[tuple[int, int], pl.DataFrame]
    maneuvers: dict[tuple[int, int], pl.DataFrame]
    results: dict[tuple[int, int], EngineResult]
    noisy: dict[float, EngineResult]
    index: pl.DataFrame
    seconds: dict[str, float] = field(default_factory=dict)

    def all_tracks(self) -> pl.DataFrame:
        """Every cell's tracks stacked."""
        return pl.concat(list(self.tracks.values()), how="vertical_relaxed")

    def all_labels(self) -> pl.DataFrame:
        """Every cell's labels stacked."""
        return pl.concat(list(self.labels.values()), how="vertical_relaxed")

    def all_maneuvers(self) -> pl.DataFrame:
        """Every cell's maneuvers stacked."""
        return pl.concat(list(self.maneuvers.values()), how="vertical_relaxed")


def simulate_data(
    out_dir: str | Path,
    preset: Preset,
    seed: int = 0,
    params: EngineParams | None = None,
    progress: Callable[[str], None] | None = None,
) -> SimData:
    """Simulate every Table II cell, ingest the MCAP logs, run the engine.

    Args:
        out_dir: folder for the simulated logs (``out_dir/sim``).
        preset: the sizes.
        seed: first simulation seed of every cell (episode k uses ``seed + k``); the engine's
            noise uses ``seed`` too.
        params: engine parameters (default ``EngineParams()``).
        progress: called with one-line messages.

    Returns:
        The data.

    Raises:
        SimulationError: the simulator failed.
        IngestError: a written log could not be read back.
    """
    from stylepredict.ingest import ingest_file
    from stylepredict.sim.batch import scenario_jobs, simulate_batch
    from stylepredict.sim.recorder import ScenarioConfig

    say = progress or (lambda _msg: None)
    params = params or EngineParams()
    sim_dir = Path(out_dir) / "sim"
    seconds: dict[str, float] = {}
    jobs = []
    for n, n_lanes in preset.settings():
        config = ScenarioConfig(
            vehicles=n,
            lanes=n_lanes,
            aggressive_share=preset.aggressive_share,
            duration=preset.duration,
            name="tables",
        )
        jobs += scenario_jobs(config, preset.episodes, seed)
    say(f"simulating {len(jobs)} episodes ({len(preset.settings())} settings)")
    start = time.perf_counter()
    index = simulate_batch(jobs, sim_dir, workers=preset.workers, progress=False).sort("episode_id")
    seconds["simulate"] = time.perf_counter() - start

    start = time.perf_counter()
    tracks: dict[tuple[int, int], list[pl.DataFrame]] = {}
    labels: dict[tuple[int, int], list[pl.DataFrame]] = {}
    maneuvers: dict[tuple[int, int], list[pl.DataFrame]] = {}
    for row in index.iter_rows(named=True):
        cell = (int(row["vehicles"]), int(row["lanes"]))
        tracks.setdefault(cell, []).append(ingest_file(row["mcap"]).tracks)
        labels.setdefault(cell, []).append(pl.read_parquet(row["labels"]))
        maneuvers.setdefault(cell, []).append(pl.read_parquet(row["maneuvers"]))
    seconds["ingest"] = time.perf_counter() - start

    say("running the engine")
    start = time.perf_counter()
    stacked = {c: pl.concat(v, how="vertical_relaxed") for c, v in tracks.items()}
    results = {c: run_engine(t, params) for c, t in stacked.items()}
    default = (preset.default_vehicles, preset.default_lanes)
    noisy = {
        float(eps): run_engine(stacked[default], replace(params, centrality_noise=eps, seed=seed))
        for eps in preset.epsilons
    }
    seconds["engine"] = time.perf_counter() - start
    return SimData(
        tracks=stacked,
        labels={c: pl.concat(v, how="vertical_relaxed") for c, v in labels.items()},
        maneuvers={c: pl.concat(v, how="vertical_relaxed") for c, v in maneuvers.items()},
        results=results,
        noisy=noisy,
        index=index,
        seconds=seconds,
    )


# --------------------------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------------------------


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


def _overall_tde(result: EngineResult, maneuvers: pl.DataFrame) -> dict[str, Any]:
    from stylepredict.pipeline import maneuvers_as_annotations

    summary = tde_step_frames(result, maneuvers_as_annotations(maneuvers))["summary"]
    return dict(summary.filter(pl.col("style") == "overall").row(0, named=True))


def tde_step_frames(result: EngineResult, annotations: pl.DataFrame) -> dict[str, pl.DataFrame]:
    """TDE per maneuver and per style of an in-memory engine result (``pipeline.tde_step``'s twin).

    Args:
        result: the engine result (its ``styles`` and ``rates`` are used).
        annotations: reference intervals in the annotation schema.

    Returns:
        ``per_maneuver`` and ``summary`` (``metrics.tde_summary``).
    """
    from stylepredict.metrics import tde_per_maneuver, tde_summary, validate_annotations

    per = tde_per_maneuver(result.styles, validate_annotations(annotations), dict(result.rates))
    return {"per_maneuver": per, "summary": tde_summary(per)}


def table_ii(data: SimData, preset: Preset) -> pl.DataFrame:
    """Table II: mean TDE [s] over all styles by density, noise and lanes, paper beside.

    Returns:
        ``axis, value, setting, episodes, n_scored, tde_s, median_tde_s, paper_tde_s``.
    """
    rows = []
    default = (preset.default_vehicles, preset.default_lanes)

    def add(axis: str, value: float, cell: tuple[int, int], result: EngineResult) -> None:
        overall = _overall_tde(result, data.maneuvers[cell])
        rows.append(
            {
                "axis": axis,
                "value": float(value),
                "setting": f"N={cell[0]}, L={cell[1]}"
                + (f", ε={value:g}" if axis == "noise" else ""),
                "episodes": int(data.tracks[cell]["episode_id"].n_unique()),
                "n_scored": int(overall["n_scored"]),
                "tde_s": overall["mean_tde_s"],
                "median_tde_s": overall["median_tde_s"],
                "paper_tde_s": PAPER_TABLE_II[axis].get(value),
            }
        )

    for n in preset.densities:
        add("density", n, (n, preset.default_lanes), data.results[(n, preset.default_lanes)])
    for eps in preset.epsilons:
        add("noise", eps, default, data.noisy[float(eps)])
    for n_lanes in preset.lanes:
        cell = (preset.default_vehicles, n_lanes)
        add("lanes", n_lanes, cell, data.results[cell])
    return pl.DataFrame(
        rows,
        schema={
            "axis": pl.String(),
            "value": pl.Float64(),
            "setting": pl.String(),
            "episodes": pl.Int64(),
            "n_scored": pl.Int64(),
            "tde_s": pl.Float64(),
            "median_tde_s": pl.Float64(),
            "paper_tde_s": pl.Float64(),
        },
    )


def table_iii_rows(dataset: str, summary: pl.DataFrame) -> pl.DataFrame:
    """Table III rows of one dataset from a ``tde_summary``: TDE and share per style.

    Args:
        dataset: the dataset's name.
        summary: ``metrics.tde_summary`` output.

    Returns:
        ``dataset, style, abbreviation, share, n_scored, n_unscored, tde_s, median_tde_s`` and
        ``paper_<dataset>_tde_s`` for the paper's four real-world datasets; ``share`` is the
        style's fraction of the scored maneuvers.
    """
    per_style = summary.filter(pl.col("style") != "overall")
    total = int(per_style["n_scored"].sum())
    rows = []
    for row in per_style.iter_rows(named=True):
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
        **{f"paper_{k}_tde_s": pl.Float64() for k in PAPER_TABLE_III},
    }
    return pl.DataFrame(rows, schema=schema)


def table_iv_rows(
    dataset: str,
    result: EngineResult,
    tracks: pl.DataFrame,
    labels: pl.DataFrame,
    preset: Preset,
    seed: int,
) -> tuple[pl.DataFrame, dict[str, Any]]:
    """Table IV rows of one dataset: ``compare_models`` on the engine's features.

    Returns:
        The rows (``dataset, model, weighted_accuracy_pct, accuracy_pct, macro_f1,
        weighted_accuracy_std_pct, n, paper_argoverse_pct``) and the comparison's JSON
        (protocol, skipped models, class counts).

    Raises:
        ModelError: too few labelled agents, misaligned inputs.
    """
    from stylepredict.features import sequences_from_result
    from stylepredict.graph import accumulated_edges
    from stylepredict.models.evaluation import compare_models
    from stylepredict.models.labels import validate_labels

    cmp = compare_models(
        result.features,
        validate_labels(labels.select("episode_id", "agent_id", "behavior")),
        sequences=sequences_from_result(result),
        edges_df=(
            accumulated_edges(tracks, radius=result.params.radius)
            if "dane" in preset.models
            else None
        ),
        tracks=tracks,
        models=preset.models,
        n_splits=preset.folds,
        tune=preset.tune,
        permutation_rounds=preset.permutation_rounds,
        random_state=seed,
    )
    table = cmp.table
    rows = []
    for row in table.iter_rows(named=True):
        std = row.get("weighted_accuracy_std")
        rows.append(
            {
                "dataset": dataset,
                "model": row["model"],
                "weighted_accuracy_pct": 100.0 * row["weighted_accuracy"],
                "accuracy_pct": 100.0 * row["accuracy"],
                "macro_f1": row["macro_f1"],
                "weighted_accuracy_std_pct": None if std is None else 100.0 * std,
                "n": int(row["n"]),
                "paper_argoverse_pct": PAPER_TABLE_IV.get(row["model"]),
            }
        )
    for name, why in cmp.skipped.items():
        rows.append(
            {
                "dataset": dataset,
                "model": f"{name} (skipped: {why})",
                "weighted_accuracy_pct": None,
                "accuracy_pct": None,
                "macro_f1": None,
                "weighted_accuracy_std_pct": None,
                "n": 0,
                "paper_argoverse_pct": PAPER_TABLE_IV.get(name),
            }
        )
    frame = pl.DataFrame(
        rows,
        schema={
            "dataset": pl.String(),
            "model": pl.String(),
            "weighted_accuracy_pct": pl.Float64(),
            "accuracy_pct": pl.Float64(),
            "macro_f1": pl.Float64(),
            "weighted_accuracy_std_pct": pl.Float64(),
            "n": pl.Int64(),
            "paper_argoverse_pct": pl.Float64(),
        },
    )
    info = {"protocol": cmp.protocol, "skipped": cmp.skipped, "class_counts": cmp.class_counts}
    return frame, info


NAV_NOT_RUN = (
    "not run: the navigation grid trains 12 DQN policies (quick nav preset: tens of minutes on "
    "2 cores); run `stylepredict nav grid --preset quick --out NAV` and pass `--nav NAV`, or "
    "use `--preset full`"
)


def table_v_from(
    nav_dir: str | Path | None, run_preset: str | None, seed: int
) -> tuple[pl.DataFrame | None, str]:
    """Table V: read a finished grid, run one (resumable), or report that it was not run.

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

    if nav_dir is not None:
        done = Path(nav_dir) / "table_v.parquet"
        if done.is_file():
            return table_v(pl.read_parquet(done)), f"read from {done}"
    if run_preset is None or nav_dir is None:
        return None, NAV_NOT_RUN
    from stylepredict.nav.grid import run_table_v

    start = time.perf_counter()
    table = run_table_v(nav_dir, preset=run_preset, seed=seed, track=False)
    return table, f"nav preset {run_preset!r}, trained in {time.perf_counter() - start:.0f} s"


# --------------------------------------------------------------------------------------------
# The whole run
# --------------------------------------------------------------------------------------------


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
        for row in self.tables["table_ii"].iter_rows(named=True):
            if row["tde_s"] is not None:
                out[f"table_ii.{row['axis']}.{row['value']:g}.tde_s"] = row["tde_s"]
        for row in self.tables["table_iii"].iter_rows(named=True):
            if row["tde_s"] is not None:
                out[f"table_iii.{row['dataset']}.{row['abbreviation']}.tde_s"] = row["tde_s"]
        for row in self.tables["table_iv"].iter_rows(named=True):
            if row["weighted_accuracy_pct"] is not None:
                key = f"table_iv.{row['dataset']}.{row['model']}.weighted_accuracy_pct"
                out[key] = row["weighted_accuracy_pct"]
        for row in self.tables["table_i"].iter_rows(named=True):
            if row["auc"] is not None and row["class"] == "aggressive":
                out[f"table_i.{row['abbreviation']}.auc"] = row["auc"]
        for k, v in self.seconds.items():
            out[f"seconds.{k}"] = v
        return out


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
) -> TableSet:
    """Regenerate Tables I–V (see the module docstring).

    Args:
        out_dir: working folder (simulated logs under ``out_dir/sim``, the navigation grid
            under ``out_dir/nav`` when the preset runs it).
        preset: ``test``, ``quick`` or ``full`` (or a ``Preset``).
        seed: seed of the simulation, the engine's noise and the models.
        params: engine parameters.
        real_tracks: a tracks file (Parquet or generic CSV) of a real dataset.
        real_annotations: its annotation file (Table III).
        real_labels: its labels file (Table IV).
        real_name: the dataset's name in the tables (default: the tracks file's stem).
        nav_dir: a finished ``nav grid`` folder for Table V.
        progress: called with one-line messages.

    Returns:
        The ``TableSet``.

    Raises:
        ConfigError: unknown preset, annotations or labels without tracks.
        ReportError, IngestError, TracksError, MetricsError, ModelError: bad inputs.
    """
    from stylepredict.pipeline import maneuvers_as_annotations

    p = get_preset(preset) if isinstance(preset, str) else preset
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
    data = simulate_data(out, p, seed, params, progress=say)
    seconds = dict(data.seconds)
    notes: dict[str, str] = {}
    extra: dict[str, Any] = {}

    say("tables I–III")
    start = time.perf_counter()
    all_tracks = data.all_tracks()
    all_labels = data.all_labels()
    sim_result = run_engine(all_tracks, params)
    t1 = table_i(sim_result.features, all_labels)
    t2 = table_ii(data, p)
    sim_annotations = maneuvers_as_annotations(data.all_maneuvers())
    sim_tde = tde_step_frames(sim_result, sim_annotations)
    t3 = [table_iii_rows("simulation", sim_tde["summary"])]
    notes["table_i"] = (
        f"{all_labels.height} simulated agents over {data.index.height} episodes; AUC = "
        "P(SLE_max aggressive > conservative)"
    )
    notes["table_ii"] = (
        f"{p.episodes} episode(s) of {p.duration:g} s per setting; TDE over all styles "
        "against the simulator's ground-truth intervals"
    )
    real_tracks_df: pl.DataFrame | None = None
    real_result: EngineResult | None = None
    name = real_name or (Path(real_tracks).stem if real_tracks else "")
    if real_tracks:
        from stylepredict.tracks import read_tracks

        real_tracks_df, _ = read_tracks(real_tracks)
        real_result = run_engine(real_tracks_df, params)
    if real_result is not None and real_annotations:
        from stylepredict.metrics import read_annotations

        real_tde = tde_step_frames(real_result, read_annotations(real_annotations))
        t3.append(table_iii_rows(name, real_tde["summary"]))
    notes["table_iii"] = "simulation: all noise-free episodes" + (
        f"; {name}: {real_annotations}" if real_annotations else "; no real dataset given"
    )
    seconds["tables_i_iii"] = time.perf_counter() - start

    say("table IV (classifiers)")
    start = time.perf_counter()
    t4_sim, info = table_iv_rows("simulation", sim_result, all_tracks, all_labels, p, seed)
    t4 = [t4_sim]
    extra["table_iv.simulation"] = info
    if real_result is not None and real_tracks_df is not None and real_labels:
        from stylepredict.models.labels import read_labels

        t4_real, info_real = table_iv_rows(
            name, real_result, real_tracks_df, read_labels(real_labels), p, seed
        )
        t4.append(t4_real)
        extra[f"table_iv.{name}"] = info_real
    left_out = [m for m in PAPER_TABLE_IV if m not in p.models]
    notes["table_iv"] = (
        f"{info['protocol'].get('splitter', 'cross-validation')}, "
        f"{p.folds} folds, nested search {'on' if p.tune else 'off'}; paper: Argoverse"
        + (f"; not run in preset {p.name!r}: {', '.join(left_out)}" if left_out else "")
    )
    seconds["table_iv"] = time.perf_counter() - start

    tables = {
        "table_i": t1,
        "table_ii": t2,
        "table_iii": pl.concat(t3),
        "table_iv": pl.concat(t4),
    }
    start = time.perf_counter()
    nav_run_dir = nav_dir if nav_dir is not None else (out / "nav" if p.nav else None)
    t5, notes["table_v"] = table_v_from(nav_run_dir, p.nav, seed)
    if t5 is not None:
        tables["table_v"] = t5
    seconds["table_v"] = time.perf_counter() - start
    seconds["total"] = time.perf_counter() - started
    run_params = {
        "preset": asdict(p),
        "seed": seed,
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


# --------------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------------

TITLES: dict[str, str] = {
    "table_i": "Table I — styles, centrality, SLE/SIE, and measured separation",
    "table_ii": "Table II — simulation TDE [s] by density, noise and lanes",
    "table_iii": "Table III — TDE [s] per style, with each style's share",
    "table_iv": "Table IV — weighted accuracy [%] of the classifiers and baselines",
    "table_v": "Table V — behaviour-guided navigation (avg speed m/s, lane changes)",
}


def table_markdown(name: str, table: pl.DataFrame | None, note: str = "") -> str:
    """One table as a Markdown section: title, note, and the table (or the note alone)."""
    from flows.tracking import markdown_table

    lines = [f"## {TITLES.get(name, name)}", ""]
    if note:
        lines += [f"_{note}_", ""]
    if table is not None:
        lines.append(markdown_table(table, digits=3))
    return "\n".join(lines) + "\n"


def write_tables(result: TableSet, out_dir: str | Path) -> dict[str, Path]:
    """Write every table as CSV and Markdown, and ``tables.md`` with all of them.

    Returns:
        name → path (``<name>.csv``, ``<name>.md`` and ``tables`` for the combined file).

    Raises:
        ReportError: the folder cannot be written.
    """
    out = Path(out_dir)
    paths: dict[str, Path] = {}
    try:
        out.mkdir(parents=True, exist_ok=True)
        sections = []
        for name in TITLES:
            table = result.tables.get(name)
            md = table_markdown(name, table, result.notes.get(name, ""))
            sections.append(md)
            (out / f"{name}.md").write_text(md)
            paths[f"{name}.md"] = out / f"{name}.md"
            if table is not None:
                table.write_csv(out / f"{name}.csv")
                paths[f"{name}.csv"] = out / f"{name}.csv"
        combined = out / "tables.md"
        preset, seed = result.params["preset"]["name"], result.params["seed"]
        header = f"# Paper tables (preset {preset}, seed {seed})\n\n"
        combined.write_text(header + "\n".join(sections))
        paths["tables"] = combined
    except OSError as exc:
        raise ReportError(f"cannot write tables to {out}: {exc}") from exc
    return paths


def log_tables(
    result: TableSet, files: Mapping[str, str | Path] | None = None, run_name: str | None = None
) -> dict[str, str]:
    """Log the run to MLflow (experiment ``stylepredict-paper_tables``).

    Args:
        result: the tables.
        files: extra artifacts, artifact folder → path (figures, the page).
        run_name: the run name (default ``tables-<preset>-seed<seed>``).

    Returns:
        ``run_id``, ``experiment_id``, ``tracking_uri``.

    Raises:
        TrackingError: MLflow unreachable.
    """
    from flows.tracking import log_run

    name = run_name or f"tables-{result.params['preset']['name']}-seed{result.params['seed']}"
    return log_run(
        "paper_tables",
        name,
        result.params,
        result.metrics(),
        tables=result.tables,
        files=dict(files or {}),
        tags={"preset": str(result.params["preset"]["name"])},
    )


def frames_equal(a: Mapping[str, pl.DataFrame], b: Mapping[str, pl.DataFrame]) -> list[str]:
    """Names of the tables that differ between two runs (for the reproducibility check)."""
    names: Sequence[str] = sorted(set(a) | set(b))
    return [n for n in names if n not in a or n not in b or not a[n].equals(b[n])]
