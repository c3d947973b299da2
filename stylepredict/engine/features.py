"""Episode → per-agent features (SPEC §7), per-frame style series, and RNN sequences.

The one pure engine: tracks → traffic graphs → centrality → regularised polynomials →
SLE/SIE → features. No orchestration, no tracking: call it from a notebook.

``EngineParams`` holds every parameter; ``run_engine`` returns every intermediate product
(centrality, polynomials, style series, the α choice with its condition numbers) so flows can
store and track them; ``compute_features`` and ``agent_sequences`` are the short forms.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stylepredict.engine.causal import causal_weaving_columns, fill_velocities_causal
from stylepredict.engine.centrality import centrality as compute_centrality
from stylepredict.engine.graph import DEFAULT_RADIUS_M
from stylepredict.engine.noise import add_centrality_noise, add_position_noise
from stylepredict.engine.regression import (
    DEFAULT_DEGREE,
    DEFAULT_TARGET_KAPPA,
    DEFAULT_WINDOW,
    AlphaChoice,
    Basis,
    PolynomialFilter,
    choose_alpha,
)
from stylepredict.engine.styles import STYLES, WeavingParams, style_summary, styles_from_polynomials
from stylepredict.errors import ConfigError
from stylepredict.tracks import conform_tracks, episode_rates

FEATURES_METADATA_KEY = "stylepredict.engine.features"

#: Per-frame channels of the RNN sequences, in order.
SEQUENCE_COLUMNS: tuple[str, ...] = (
    "closeness_fit",
    "closeness_d1",
    "closeness_d2",
    "degree_rel",
    "degree_d1",
    "degree_d2",
)


@dataclass(frozen=True)
class EngineParams:
    """Every parameter of the engine; stored beside its outputs.

    Attributes:
        radius: graph radius r [m] (μ = r²).
        window: polynomial window T [frames], odd.
        degree: polynomial degree d.
        alpha: Tikhonov α — a number, or a rule: ``"auto"`` (= ``"condition"``) or ``"gcv"``.
        basis: ``"scaled"`` (time centred and scaled to [−1, 1]) or ``"raw"`` (paper).
        target_kappa: δ for the condition rule.
        sharpness_eps_s, sharpness_tol, weave_window_s: the weaving detector.
        centrality_noise: ε added to ζ_c and ζ_d before fitting (SPEC §6).
        position_noise: σ [m] added to x, y before building graphs.
        seed: seed of both noises.
        kinematic_features: also add speed/acceleration statistics (off: the paper's features
            are centrality-only).
        causal: use frames up to each frame only (``stylepredict.engine.causal``): what the live
            engine computes one frame at a time.
    """

    radius: float = DEFAULT_RADIUS_M
    window: int = DEFAULT_WINDOW
    degree: int = DEFAULT_DEGREE
    alpha: float | str = "auto"
    basis: Basis = "scaled"
    target_kappa: float = DEFAULT_TARGET_KAPPA
    sharpness_eps_s: float = 1.0
    sharpness_tol: float = 0.005
    weave_window_s: float = 4.0
    centrality_noise: float = 0.0
    position_noise: float = 0.0
    seed: int = 0
    kinematic_features: bool = False
    causal: bool = False

    def validate(self) -> EngineParams:
        """Check every parameter now (before any work is done).

        Returns:
            self.

        Raises:
            ConfigError: the first parameter out of range.
        """
        from stylepredict.engine.graph import check_radius

        check_radius(self.radius)
        PolynomialFilter(self.window, self.degree, 0.0, self.basis)
        if self.degree < 2:  # SLE reads the first derivative, SIE the second (SPEC §5)
            raise ConfigError(
                f"polynomial degree must be ≥ 2 for the styles (SIE reads the second "
                f"derivative), got {self.degree}"
            )
        if self.window < self.degree + 1:
            raise ConfigError(
                f"window must hold at least degree + 1 = {self.degree + 1} frames to fit the "
                f"polynomial, got {self.window}"
            )
        self.alpha_rule()
        if isinstance(self.alpha, int | float) and not (
            self.alpha >= 0 and np.isfinite(self.alpha)
        ):
            raise ConfigError(f"alpha must be a finite number ≥ 0, got {self.alpha}")
        if not self.target_kappa >= 1:
            raise ConfigError(f"target condition number must be ≥ 1, got {self.target_kappa}")
        self.weaving()
        for name in ("centrality_noise", "position_noise"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be a finite number ≥ 0, got {value}")
        return self

    def weaving(self) -> WeavingParams:
        return WeavingParams(self.sharpness_eps_s, self.sharpness_tol, self.weave_window_s)

    def alpha_rule(self) -> str | float:
        if isinstance(self.alpha, str):
            rule = {"auto": "condition"}.get(self.alpha, self.alpha)
            if rule not in ("condition", "gcv"):
                raise ConfigError(f"alpha must be a number, 'auto' or 'gcv', got {self.alpha!r}")
            return rule
        return float(self.alpha)


@dataclass
class EngineResult:
    """Everything the engine computed for one tracks table."""

    params: EngineParams
    centrality: pl.DataFrame
    polynomials: pl.DataFrame
    styles: pl.DataFrame
    summary: pl.DataFrame
    features: pl.DataFrame
    alpha: AlphaChoice
    rates: dict[str, float] = field(default_factory=dict)

    def metadata(self) -> dict[str, Any]:
        """Parameters and the α choice as JSON-ready data."""
        return {"params": asdict(self.params), "alpha": asdict(self.alpha), "rates": self.rates}


def _segments(df: pl.DataFrame) -> np.ndarray:
    """Segment id per row of a table sorted by (episode, agent, frame): contiguous runs."""
    n = df.height
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    ep = df["episode_id"].to_numpy()
    ag = df["agent_id"].to_numpy()
    fr = df["frame"].to_numpy().astype(np.int64)
    new = np.ones(n, dtype=bool)
    new[1:] = (ep[1:] != ep[:-1]) | (ag[1:] != ag[:-1]) | (fr[1:] != fr[:-1] + 1)
    return np.cumsum(new) - 1


def fit_polynomials(
    cent: pl.DataFrame,
    rates: dict[str, float],
    params: EngineParams,
) -> tuple[pl.DataFrame, AlphaChoice]:
    """Sliding-window Tikhonov fits of ζ_c and ζ_d for every agent's contiguous runs.

    Returns:
        The table sorted by (episode, agent, frame) with ``segment, closeness_fit,
        closeness_d1, closeness_d2, degree_fit, degree_d1, degree_d2`` (derivatives per second),
        and the α choice with its condition numbers.
    """
    df = cent.sort("episode_id", "agent_id", "frame")
    seg = _segments(df)
    df = df.with_columns(pl.Series("segment", seg))
    zc = df["closeness"].cast(pl.Float64).to_numpy()
    zd = df["degree"].cast(pl.Float64).to_numpy()
    rule = params.alpha_rule()
    series = None
    if rule == "gcv":
        bounds = np.flatnonzero(np.diff(seg)) + 1
        series = np.split(zc, bounds) + np.split(zd, bounds)
    choice = choose_alpha(
        params.window, params.degree, params.basis, rule, params.target_kappa, series
    )
    out = {k: np.zeros(df.height) for k in ("cf", "c1", "c2", "df", "d1", "d2")}
    if df.height:
        bounds = np.flatnonzero(np.diff(seg)) + 1
        starts = np.concatenate([[0], bounds])
        ends = np.concatenate([bounds, [df.height]])
        ep_of_start = df["episode_id"].gather(starts).to_list()
        filters: dict[float, PolynomialFilter] = {}
        for s, e, ep in zip(starts, ends, ep_of_start, strict=True):
            rate = rates[ep]
            filt = filters.get(rate)
            if filt is None:
                filt = PolynomialFilter(
                    params.window, params.degree, choice.alpha, params.basis, rate, params.causal
                )
                filters[rate] = filt
            out["cf"][s:e], out["c1"][s:e], out["c2"][s:e] = filt.apply(zc[s:e])
            out["df"][s:e], out["d1"][s:e], out["d2"][s:e] = filt.apply(zd[s:e])
    df = df.with_columns(
        pl.Series("closeness_fit", out["cf"]),
        pl.Series("closeness_d1", out["c1"]),
        pl.Series("closeness_d2", out["c2"]),
        pl.Series("degree_fit", out["df"]),
        pl.Series("degree_d1", out["d1"]),
        pl.Series("degree_d2", out["d2"]),
    )
    return df, choice


def _agent_features(
    poly: pl.DataFrame,
    styles: pl.DataFrame,
    summary: pl.DataFrame,
    tracks: pl.DataFrame,
    params: EngineParams,
) -> pl.DataFrame:
    keys = ["episode_id", "agent_id"]
    stats = poly.group_by(keys, maintain_order=True).agg(
        pl.len().alias("n_frames"),
        (pl.col("t").max() - pl.col("t").min()).alias("duration_s"),
        pl.col("closeness").mean().alias("closeness_mean"),
        pl.col("closeness").std(ddof=0).fill_null(0.0).alias("closeness_std"),
        pl.col("closeness").min().alias("closeness_min"),
        pl.col("closeness").max().alias("closeness_max"),
        pl.col("closeness_d1").abs().mean().alias("closeness_abs_d1_mean"),
        pl.col("closeness_d1").abs().max().alias("closeness_abs_d1_max"),
        pl.col("closeness_d2").abs().mean().alias("closeness_abs_d2_mean"),
        pl.col("closeness_d2").abs().max().alias("closeness_abs_d2_max"),
        (pl.col("degree").cast(pl.Float64).max() - pl.col("degree").cast(pl.Float64).min()).alias(
            "degree_gain"
        ),
        pl.col("degree_d1").mean().alias("degree_d1_mean"),
        pl.col("degree_d1").abs().max().alias("degree_abs_d1_max"),
        pl.col("degree_d2").abs().mean().alias("degree_abs_d2_mean"),
        pl.col("degree_d2").abs().max().alias("degree_abs_d2_max"),
    )
    stats = stats.with_columns(
        (pl.col("degree_gain") / pl.max_horizontal(pl.col("duration_s"), pl.lit(0.1))).alias(
            "degree_rate"
        )
    )
    wide = []
    for style in STYLES:
        s = summary.filter(pl.col("style") == style).select(
            *keys,
            pl.col("sle_max").alias(f"sle_max_{style}"),
            pl.col("sie_at_t_sle").alias(f"sie_at_t_sle_{style}"),
            pl.col("sie_max").alias(f"sie_max_{style}"),
            *(
                [pl.col("count").cast(pl.Float64).alias("weaving_count")]
                if style == "weaving"
                else []
            ),
        )
        wide.append(s)
    feats = stats
    for w in wide:
        feats = feats.join(w, on=keys, how="left", maintain_order="left")
    feats = feats.with_columns(
        (
            pl.col("weaving_count") / pl.max_horizontal(pl.col("duration_s"), pl.lit(0.1)) * 60.0
        ).alias("weaving_per_min")
    )
    if params.kinematic_features:
        feats = feats.join(kinematic_summary(tracks), on=keys, how="left", maintain_order="left")
    return feats.with_columns(pl.col(pl.Float64).fill_nan(0.0).fill_null(0.0))


FEATURE_COLUMNS: tuple[str, ...] = (
    "n_frames",
    "duration_s",
    "closeness_mean",
    "closeness_std",
    "closeness_min",
    "closeness_max",
    "closeness_abs_d1_mean",
    "closeness_abs_d1_max",
    "closeness_abs_d2_mean",
    "closeness_abs_d2_max",
    "degree_gain",
    "degree_d1_mean",
    "degree_abs_d1_max",
    "degree_abs_d2_mean",
    "degree_abs_d2_max",
    "degree_rate",
    *(f"{kind}_{s}" for s in STYLES for kind in ("sle_max", "sie_at_t_sle", "sie_max")),
    "weaving_count",
    "weaving_per_min",
)
KINEMATIC_COLUMNS: tuple[str, ...] = ("speed_mean", "speed_std", "speed_max", "accel_abs_max")
#: Columns that are functions of how long an agent was observed (its length, or counts and
#: ranges that grow with it). They stay in the feature table as bookkeeping but are never a
#: classifier input by default: on real data, observation length alone separates
#: lane-changers from lane-keepers (lane-changers are observed longer).
OBSERVATION_LENGTH_COLUMNS: tuple[str, ...] = (
    "n_frames",
    "duration_s",
    "degree_gain",
    "weaving_count",
    "lane_changes",
)
#: The "observation length only" reference input.
OBSERVATION_COLUMNS: tuple[str, ...] = ("n_frames", "duration_s")
#: The "speed only" reference input.
SPEED_COLUMNS: tuple[str, ...] = ("speed_mean", "speed_max")


def feature_columns(params: EngineParams | None = None) -> list[str]:
    """The numeric feature columns ``compute_features`` returns for these parameters."""
    cols = list(FEATURE_COLUMNS)
    if params is not None and params.kinematic_features:
        cols += list(KINEMATIC_COLUMNS)
    return cols


def model_feature_columns(columns: list[str] | tuple[str, ...]) -> tuple[list[str], list[str]]:
    """Split feature columns into classifier inputs and the observation-length ones dropped.

    Args:
        columns: candidate feature columns.

    Returns:
        (kept columns, dropped columns), both in the given order.
    """
    kept = [c for c in columns if c not in OBSERVATION_LENGTH_COLUMNS]
    return kept, [c for c in columns if c in OBSERVATION_LENGTH_COLUMNS]


def kinematic_summary(tracks: pl.DataFrame) -> pl.DataFrame:
    """Per agent: mean, standard deviation and maximum speed, and the largest |acceleration|.

    Args:
        tracks: the tracks table (``vx``, ``vy`` in m/s; missing velocities count as 0).

    Returns:
        ``episode_id, agent_id`` and ``KINEMATIC_COLUMNS``, in the order agents first appear
        after sorting by (episode_id, agent_id, frame).
    """
    return (
        tracks.sort("episode_id", "agent_id", "frame")
        .with_columns(
            (pl.col("vx").fill_null(0.0) ** 2 + pl.col("vy").fill_null(0.0) ** 2)
            .sqrt()
            .alias("_speed")
        )
        .group_by(["episode_id", "agent_id"], maintain_order=True)
        .agg(
            pl.col("_speed").mean().alias("speed_mean"),
            pl.col("_speed").std(ddof=0).fill_null(0.0).alias("speed_std"),
            pl.col("_speed").max().alias("speed_max"),
            (pl.col("_speed").diff() / pl.col("t").diff())
            .abs()
            .max()
            .fill_null(0.0)
            .alias("accel_abs_max"),
        )
        .with_columns(pl.col(pl.Float64).fill_nan(0.0).fill_null(0.0))
    )


def run_engine(
    tracks: pl.DataFrame, params: EngineParams | None = None, **overrides: Any
) -> EngineResult:
    """Run the whole engine on a tracks table.

    Args:
        tracks: a validated tracks table (``stylepredict.tracks``).
        params: the parameters (defaults: ``EngineParams()``); keyword overrides apply on top.

    Returns:
        An ``EngineResult`` with every intermediate table.

    Raises:
        ConfigError: bad parameters.
        TracksError: a table that breaks the tracks schema.
    """
    params = replace(params or EngineParams(), **overrides).validate()
    tracks = conform_tracks(tracks)
    rates = episode_rates(tracks)
    if params.position_noise:
        tracks = add_position_noise(tracks, params.position_noise, params.seed)
    if params.causal:
        tracks = fill_velocities_causal(tracks, rates)
    cent = compute_centrality(tracks, radius=params.radius)
    t_of = tracks.select("episode_id", "frame", "agent_id", "t")
    cent = cent.join(t_of, on=["episode_id", "frame", "agent_id"], how="left")
    if params.centrality_noise:
        cent = add_centrality_noise(cent, params.centrality_noise, params.seed + 1)
    poly, choice = fit_polynomials(cent, rates, params)
    styles = styles_from_polynomials(poly, rates, params.weaving())
    if params.causal:
        sle_w, sie_w = causal_weaving_columns(poly, rates, params.weaving())
        styles = styles.with_columns(
            pl.Series("sle_weaving", sle_w), pl.Series("sie_weaving", sie_w)
        )
    summary = style_summary(styles)
    feats = _agent_features(poly, styles, summary, tracks, params)
    return EngineResult(params, cent, poly, styles, summary, feats, choice, rates)


def style_series(tracks: pl.DataFrame, params: Any = None, **overrides: Any) -> pl.DataFrame:
    """Per-frame SLE/SIE of every style: ``episode_id, agent_id, frame, t, sle_<s>, sie_<s>``.

    Runs the engine (``run_engine``); ``params`` is an ``EngineParams`` and keyword arguments
    override its fields.
    """
    return run_engine(tracks, params, **overrides).styles


def compute_features(
    tracks: pl.DataFrame, params: EngineParams | None = None, **overrides: Any
) -> pl.DataFrame:
    """The per-agent feature table: ``episode_id, agent_id`` and ``feature_columns(params)``.

    Keyword arguments override ``EngineParams`` fields (``radius=``, ``window=``, ``alpha=`` …).
    """
    return run_engine(tracks, params, **overrides).features


def agent_sequences(
    tracks: pl.DataFrame, params: EngineParams | None = None, **overrides: Any
) -> tuple[pl.DataFrame, list[np.ndarray]]:
    """Per-agent per-frame centrality sequences for a recurrent model.

    Returns:
        ``keys`` (``episode_id, agent_id``, in the order of ``compute_features``) and one
        float32 array of shape (T_i, len(SEQUENCE_COLUMNS)) per agent.
    """
    return sequences_from_result(run_engine(tracks, params, **overrides))


def sequences_from_result(result: EngineResult) -> tuple[pl.DataFrame, list[np.ndarray]]:
    """``agent_sequences`` from an already computed ``EngineResult``."""
    return sequences_from_polynomials(
        result.polynomials, result.features.select("episode_id", "agent_id")
    )


def sequences_from_polynomials(
    polynomials: pl.DataFrame, keys: pl.DataFrame
) -> tuple[pl.DataFrame, list[np.ndarray]]:
    """Per-agent sequences (``SEQUENCE_COLUMNS``) from a polynomials table, in ``keys`` order."""
    poly = polynomials.sort("episode_id", "agent_id", "frame").with_columns(
        (pl.col("degree_fit") - pl.col("degree_fit").first().over("episode_id", "agent_id")).alias(
            "degree_rel"
        )
    )
    parts = poly.partition_by(["episode_id", "agent_id"], as_dict=True, maintain_order=True)
    seqs = []
    for ep, ag in keys.iter_rows():
        part = parts[(ep, ag)]
        seqs.append(part.select(SEQUENCE_COLUMNS).to_numpy().astype(np.float32))
    return keys, seqs


def write_features(
    result: EngineResult, path: str | Path, inputs: Iterable[str | Path] = ()
) -> Path:
    """Write the feature table as Parquet with the engine parameters and α choice in its footer.

    Written through ``stylepredict.safeio`` (never over one of ``inputs``, never half-written).
    """
    from stylepredict.safeio import write_parquet

    path = Path(path)
    write_parquet(
        result.features,
        path,
        inputs,
        metadata={FEATURES_METADATA_KEY: json.dumps(result.metadata())},
    )
    return path


def read_features_metadata(path: str | Path) -> dict[str, Any]:
    """The parameters stored by ``write_features`` ({} if none)."""
    raw = pl.read_parquet_metadata(path).get(FEATURES_METADATA_KEY)
    return json.loads(raw) if raw else {}
