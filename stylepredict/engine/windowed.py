"""The engine over sliding windows of frames: per-frame results a window at a time.

``run_engine`` holds every per-frame table of a tracks table at once (centrality, polynomials,
styles); a long log makes them large. ``WindowedEngine`` computes the same values in blocks of
``block_frames`` owned frames per episode, so what it holds at a time is a block plus a margin,
and the per-agent products (``summary``, ``features``) are combined from per-block partial
aggregates at the end.

Why a window with overlap gives the whole-log values:

- **closeness** reads one frame's graph only; the speed of an agent with missing velocity
  reads its neighbouring frames, so each block's graphs are built on one frame more either
  side, which is then discarded;
- **degree** counts the slower agents met for the first time up to a frame: a running count
  per agent and the pairs already met are carried from block to block (a pair is forgotten
  once one of its agents has left the episode for good: it can never meet again);
- **polynomials and styles** at a frame read the centrality series up to
  ``(window - 1) / 2`` frames either side (``window - 1`` behind in causal mode), the weaving
  detector ε·rate frames beyond the critical points and ``weave_window / 2`` beyond the marks
  (causal: ``weave_window`` behind the marks, and a history of ε + ``weave_window`` behind
  each mark); ``margin_frames`` covers all of them, so each block is fitted on its centrality
  extended by the margin on both sides and only its own frames are kept. A cut inside the
  margin changes only frames closer to the cut than the reach. (One exception: a critical
  point in the middle of a run of exactly zero ζ_c′ longer than the margin; there ζ_c is
  flat, its sharpness is 0 and the point is dropped either way.)

``tests/engine/test_windowed.py`` checks the equality against ``run_engine``. Noise
(``position_noise``, ``centrality_noise``) is drawn per row of the whole table and the GCV rule
for α reads every series: with those the blocks are not independent, and ``run_engine`` runs on
the whole table (one block per episode, memory as ``run_engine``'s).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np
import polars as pl

from stylepredict.engine.causal import causal_weaving_columns, fill_velocities_causal
from stylepredict.engine.centrality import CENTRALITY_SCHEMA
from stylepredict.engine.features import (
    FEATURE_COLUMNS,
    EngineParams,
    EngineResult,
    fit_polynomials,
    kinematic_summary,
)
from stylepredict.engine.graph import first_meetings, frame_layout, frame_pass
from stylepredict.engine.regression import choose_alpha
from stylepredict.engine.styles import STYLES, styles_from_polynomials
from stylepredict.tracks import conform_tracks, episode_rates

#: Owned frames per block (60 s at 10 Hz): large enough that the margin is a small overhead.
DEFAULT_BLOCK_FRAMES = 600
#: Frames added to the computed reach of the filters (rounding of ε·rate and window / 2).
MARGIN_SLACK_FRAMES = 2

KEYS = ["episode_id", "agent_id", "frame"]
#: Per-frame columns of a block (besides ``KEYS`` and ``t``).
FRAME_COLUMNS: tuple[str, ...] = (
    "closeness",
    "degree",
    "closeness_fit",
    "closeness_d1",
    "closeness_d2",
    "degree_fit",
    "degree_d1",
    "degree_d2",
    *(f"{kind}_{s}" for s in STYLES for kind in ("sle", "sie")),
)


def margin_frames(params: EngineParams, rate: float) -> int:
    """Frames either side of a block whose centrality the block's fits and styles read.

    Args:
        params: the engine parameters.
        rate: the episode's frame rate [Hz].

    Returns:
        The margin [frames].
    """
    weave = params.weaving()
    fit_reach = params.window - 1  # (window - 1) / 2 centred, window - 1 causal
    eps = max(1, round(weave.epsilon_s * rate))
    half = max(1, round(weave.window_s * rate / 2))
    # centred: marks within ± half, sharpness ± ε; causal: marks within 2·half behind, each
    # sharpness over a history of ε + 2·half + 1 frames behind its emission
    return int(fit_reach + eps + 4 * half + 1 + MARGIN_SLACK_FRAMES)


def windowable(params: EngineParams) -> bool:
    """Whether blocks give the whole-table values for these parameters (module docstring)."""
    return not (params.position_noise or params.centrality_noise or params.alpha_rule() == "gcv")


@dataclass
class _DegreeState:
    """What an episode's degree count carries from one block to the next."""

    base: dict[str, int] = field(default_factory=dict)  # agent -> degree so far
    met: set[tuple[str, str]] = field(default_factory=set)  # pairs (lo, hi) already joined


def block_centrality(
    ext: pl.DataFrame, lo: int, hi: int, radius: float, state: _DegreeState
) -> pl.DataFrame:
    """Closeness and degree of the rows of frames ``[lo, hi)`` of one episode.

    Args:
        ext: the episode's tracks of frames ``[lo - 1, hi + 1)`` (the outer frames only give
            the speed of agents whose velocity is missing).
        lo, hi: the block's frames.
        radius: the graph radius [m].
        state: the degree count carried from the previous blocks (updated).

    Returns:
        ``episode_id, frame, agent_id, closeness, degree`` for the block's rows.
    """
    layout = frame_layout(ext)
    n = layout.x.shape[0]
    table = layout.table
    if n == 0:
        return pl.DataFrame(schema=CENTRALITY_SCHEMA)
    closeness_sorted, rows_i, rows_j, candidate = frame_pass(layout, radius)
    frame_sorted = table["frame"].to_numpy()[layout.order].astype(np.int64)
    keep_edge = candidate & (frame_sorted[rows_i] >= lo) & (frame_sorted[rows_i] < hi)
    fi, fj = first_meetings(layout, rows_i[keep_edge], rows_j[keep_edge])
    agents_sorted = table["agent_id"].to_numpy()[layout.order]
    inc = np.zeros(n, dtype=np.int64)
    for i, j in zip(fi.tolist(), fj.tolist(), strict=True):
        a, b = str(agents_sorted[i]), str(agents_sorted[j])
        pair = (a, b) if a < b else (b, a)
        if pair in state.met:
            continue
        state.met.add(pair)
        si, sj = layout.speed[i], layout.speed[j]
        if si > sj:
            inc[i] += 1
        elif sj > si:
            inc[j] += 1
    in_block = (frame_sorted >= lo) & (frame_sorted < hi)
    # rows are in frame order: a running sum per agent, started at the carried count
    sorted_rows = pl.DataFrame(
        {
            "episode_id": table["episode_id"].gather(layout.order),
            "frame": pl.Series(frame_sorted, dtype=pl.Int32),
            "agent_id": pl.Series(agents_sorted, dtype=pl.String),
            "closeness": closeness_sorted,
            "_inc": inc,
            "_in": in_block,
        }
    ).filter(pl.col("_in"))
    base = pl.DataFrame(
        {"agent_id": list(state.base), "_base": list(state.base.values())},
        schema={"agent_id": pl.String, "_base": pl.Int64},
    )
    out = (
        sorted_rows.join(base, on="agent_id", how="left", maintain_order="left")
        .with_columns(
            (pl.col("_base").fill_null(0) + pl.col("_inc").cum_sum().over("agent_id"))
            .cast(pl.Int32)
            .alias("degree")
        )
        .select("episode_id", "frame", "agent_id", "closeness", "degree")
    )
    last = out.group_by("agent_id").agg(pl.col("degree").last())
    state.base.update(zip(last["agent_id"].to_list(), last["degree"].to_list(), strict=True))
    return out


def _forget(state: _DegreeState, gone: set[str]) -> None:
    """Drop the pairs and counts of agents that never appear again."""
    if gone:
        state.met = {p for p in state.met if p[0] not in gone and p[1] not in gone}
        for a in gone:
            state.base.pop(a, None)


def _partials(block: pl.DataFrame, index: int) -> pl.DataFrame:
    """Per-agent partial aggregates of one block (combined by ``_combine``)."""
    keys = ["episode_id", "agent_id"]
    aggs: list[pl.Expr] = [
        pl.len().alias("n"),
        pl.col("t").min().alias("t_min"),
        pl.col("t").max().alias("t_max"),
        pl.col("closeness").sum().alias("c_sum"),
        pl.col("closeness").var(ddof=0).fill_null(0.0).alias("c_var"),
        pl.col("closeness").min().alias("c_min"),
        pl.col("closeness").max().alias("c_max"),
        pl.col("closeness_d1").abs().sum().alias("c1_sum"),
        pl.col("closeness_d1").abs().max().alias("c1_max"),
        pl.col("closeness_d2").abs().sum().alias("c2_sum"),
        pl.col("closeness_d2").abs().max().alias("c2_max"),
        pl.col("degree").cast(pl.Float64).min().alias("d_min"),
        pl.col("degree").cast(pl.Float64).max().alias("d_max"),
        pl.col("degree_d1").sum().alias("d1_sum"),
        pl.col("degree_d1").abs().max().alias("d1_max"),
        pl.col("degree_d2").abs().sum().alias("d2_sum"),
        pl.col("degree_d2").abs().max().alias("d2_max"),
    ]
    for s in STYLES:
        sle, sie = pl.col(f"sle_{s}"), pl.col(f"sie_{s}")
        aggs += [
            sle.max().alias(f"sle_max_{s}"),
            pl.col("frame").get(sle.arg_max()).alias(f"t_sle_frame_{s}"),
            pl.col("t").get(sle.arg_max()).alias(f"t_sle_s_{s}"),
            sie.get(sle.arg_max()).alias(f"sie_at_t_sle_{s}"),
            sie.max().alias(f"sie_max_{s}"),
            (sie > 0).sum().cast(pl.Int64).alias(f"count_{s}"),
        ]
    return (
        block.sort(KEYS)
        .group_by(keys, maintain_order=True)
        .agg(*aggs)
        .with_columns(pl.lit(index).alias("_block"))
    )


def _combine(partials: pl.DataFrame) -> pl.DataFrame:
    """Whole-track aggregates per agent from the blocks' partials (in block order)."""
    n = pl.col("n").sum()
    mean = pl.col("c_sum").sum() / n
    within = (pl.col("n") * pl.col("c_var")).sum()
    between = (pl.col("n") * (pl.col("c_sum") / pl.col("n") - mean) ** 2).sum()
    aggs: list[pl.Expr] = [
        n.alias("n_frames"),
        (pl.col("t_max").max() - pl.col("t_min").min()).alias("duration_s"),
        mean.alias("closeness_mean"),
        ((within + between) / n).sqrt().alias("closeness_std"),
        pl.col("c_min").min().alias("closeness_min"),
        pl.col("c_max").max().alias("closeness_max"),
        (pl.col("c1_sum").sum() / n).alias("closeness_abs_d1_mean"),
        pl.col("c1_max").max().alias("closeness_abs_d1_max"),
        (pl.col("c2_sum").sum() / n).alias("closeness_abs_d2_mean"),
        pl.col("c2_max").max().alias("closeness_abs_d2_max"),
        (pl.col("d_max").max() - pl.col("d_min").min()).alias("degree_gain"),
        (pl.col("d1_sum").sum() / n).alias("degree_d1_mean"),
        pl.col("d1_max").max().alias("degree_abs_d1_max"),
        (pl.col("d2_sum").sum() / n).alias("degree_abs_d2_mean"),
        pl.col("d2_max").max().alias("degree_abs_d2_max"),
    ]
    for s in STYLES:
        best = pl.col(f"sle_max_{s}").arg_max()  # the first block holding the maximum
        aggs += [
            pl.col(f"sle_max_{s}").max().alias(f"sle_max_{s}"),
            pl.col(f"t_sle_frame_{s}").get(best).alias(f"t_sle_frame_{s}"),
            pl.col(f"t_sle_s_{s}").get(best).alias(f"t_sle_s_{s}"),
            pl.col(f"sie_at_t_sle_{s}").get(best).alias(f"sie_at_t_sle_{s}"),
            pl.col(f"sie_max_{s}").max().alias(f"sie_max_{s}"),
            pl.col(f"count_{s}").sum().alias(f"count_{s}"),
        ]
    return (
        partials.sort("episode_id", "agent_id", "_block")
        .group_by("episode_id", "agent_id", maintain_order=True)
        .agg(*aggs)
    )


@dataclass
class WindowedEngine:
    """The engine a block of frames at a time (module docstring).

    Iterate ``blocks()`` once; then ``summary()``, ``features()`` and ``result()`` give the
    per-agent tables ``run_engine`` would give for the whole table.

    Attributes:
        tracks: the tracks table (held whole: the per-frame engine tables are not).
        params: the engine parameters.
        block_frames: owned frames per block (at least the margin).
    """

    tracks: pl.DataFrame
    params: EngineParams = field(default_factory=EngineParams)
    block_frames: int = DEFAULT_BLOCK_FRAMES
    largest_block_rows: int = 0
    _partials: list[pl.DataFrame] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.params = replace(self.params).validate()
        self.tracks = conform_tracks(self.tracks)
        self.rates = episode_rates(self.tracks)
        self._whole: EngineResult | None = None
        self.alpha = None
        if windowable(self.params):
            if self.params.causal:
                self.tracks = fill_velocities_causal(self.tracks, self.rates)
            self.alpha = choose_alpha(
                self.params.window,
                self.params.degree,
                self.params.basis,
                self.params.alpha_rule(),
                self.params.target_kappa,
            )

    def episodes(self) -> list[str]:
        """The episode ids, sorted."""
        return sorted(self.tracks["episode_id"].unique().to_list())

    def blocks(self, episode: str | None = None) -> Iterator[pl.DataFrame]:
        """Per-frame results, a block of frames at a time, in frame order.

        Args:
            episode: one episode's blocks only (default: every episode, in ``episodes()``
                order). Each episode's blocks must be read once, in full.

        Yields:
            ``episode_id, agent_id, frame, t`` and ``FRAME_COLUMNS`` for each row of the
            tracks in the block's frames, sorted by (agent, frame).
        """
        for ep in [episode] if episode is not None else self.episodes():
            if windowable(self.params):
                yield from self._episode_blocks(ep)
                continue
            if self._whole is None:  # noise or GCV: the whole table at once, as run_engine
                from stylepredict.engine.features import run_engine

                self._whole = run_engine(self.tracks, self.params)
            mine = pl.col("episode_id") == ep
            block = self._frame_table(
                self._whole.polynomials.filter(mine), self._whole.styles.filter(mine)
            )
            self._keep(block)
            yield block

    def _episode_blocks(self, ep: str) -> Iterator[pl.DataFrame]:
        tracks = self.tracks.filter(pl.col("episode_id") == ep)
        margin = margin_frames(self.params, self.rates[ep])
        size = max(self.block_frames, margin)
        f0 = int(tracks["frame"].min())  # type: ignore[arg-type]
        f1 = int(tracks["frame"].max()) + 1  # type: ignore[arg-type]
        last_frame = dict(tracks.group_by("agent_id").agg(pl.col("frame").max()).iter_rows())
        state = _DegreeState()
        cent: list[tuple[int, int, pl.DataFrame]] = []  # (lo, hi, centrality) per block
        starts = list(range(f0, f1, size))

        def next_centrality() -> None:
            lo = starts[len(cent)]
            hi = min(lo + size, f1)
            ext = tracks.filter(pl.col("frame").is_between(lo - 1, hi, closed="both"))
            block = block_centrality(ext, lo, hi, self.params.radius, state)
            _forget(state, {a for a, f in last_frame.items() if f < hi and a in state.base})
            cent.append((lo, hi, block))

        for k in range(len(starts)):
            while len(cent) < min(k + 2, len(starts)):  # the next block gives the look-ahead
                next_centrality()
            lo, hi, _ = cent[k]
            span = pl.col("frame").is_between(lo - margin, hi + margin, closed="left")
            around = pl.concat([b.filter(span) for _l, _h, b in cent[max(0, k - 1) : k + 2]])
            if k >= 1:  # no later block reads it
                cent[k - 1] = (cent[k - 1][0], cent[k - 1][1], cent[k - 1][2].clear())
            times = tracks.filter(span).select("episode_id", "frame", "agent_id", "t")
            block = self._fit(around, times, lo, hi)
            self._keep(block)
            yield block

    def _fit(self, cent: pl.DataFrame, times: pl.DataFrame, lo: int, hi: int) -> pl.DataFrame:
        """Polynomials and styles of a block's centrality with its margins; the block's rows."""
        cent = cent.join(times, on=["episode_id", "frame", "agent_id"], how="left")
        poly, _choice = fit_polynomials(cent, self.rates, self.params)
        styles = styles_from_polynomials(poly, self.rates, self.params.weaving())
        if self.params.causal:
            sle_w, sie_w = causal_weaving_columns(poly, self.rates, self.params.weaving())
            styles = styles.with_columns(
                pl.Series("sle_weaving", sle_w), pl.Series("sie_weaving", sie_w)
            )
        keep = pl.col("frame").is_between(lo, hi, closed="left")
        return self._frame_table(poly.filter(keep), styles.filter(keep))

    @staticmethod
    def _frame_table(poly: pl.DataFrame, styles: pl.DataFrame) -> pl.DataFrame:
        return (
            poly.select(
                *KEYS,
                "t",
                "closeness",
                "degree",
                "closeness_fit",
                "closeness_d1",
                "closeness_d2",
                "degree_fit",
                "degree_d1",
                "degree_d2",
            )
            .join(styles.drop("t"), on=KEYS, how="left", maintain_order="left")
            .sort(KEYS)
        )

    def _keep(self, block: pl.DataFrame) -> None:
        self.largest_block_rows = max(self.largest_block_rows, block.height)
        self._partials.append(_partials(block, len(self._partials)))

    def _combined(self) -> pl.DataFrame:
        if not self._partials:
            raise ValueError("no block was computed: iterate blocks() first")
        return _combine(pl.concat(self._partials))

    def summary(self) -> pl.DataFrame:
        """``style_summary`` of the whole table, from the blocks read."""
        agg = self._combined()
        parts = []
        for s in STYLES:
            parts.append(
                agg.select(
                    "episode_id",
                    "agent_id",
                    pl.lit(s).alias("style"),
                    pl.col(f"sle_max_{s}").alias("sle_max"),
                    pl.col(f"t_sle_frame_{s}").alias("t_sle_frame"),
                    pl.col(f"t_sle_s_{s}").alias("t_sle_s"),
                    pl.col(f"sie_at_t_sle_{s}").alias("sie_at_t_sle"),
                    pl.col(f"sie_max_{s}").alias("sie_max"),
                    (pl.col(f"count_{s}") if s == "weaving" else pl.lit(None))
                    .cast(pl.Int64)
                    .alias("count"),
                )
            )
        return pl.concat(parts)

    def features(self) -> pl.DataFrame:
        """``compute_features`` of the whole table, from the blocks read."""
        agg = self._combined()
        floor = pl.max_horizontal(pl.col("duration_s"), pl.lit(0.1))
        feats = agg.with_columns(
            (pl.col("degree_gain") / floor).alias("degree_rate"),
            pl.col("count_weaving").cast(pl.Float64).alias("weaving_count"),
        ).with_columns((pl.col("weaving_count") / floor * 60.0).alias("weaving_per_min"))
        feats = feats.select("episode_id", "agent_id", *FEATURE_COLUMNS)
        if self.params.kinematic_features:
            feats = feats.join(
                kinematic_summary(self.tracks),
                on=["episode_id", "agent_id"],
                how="left",
                maintain_order="left",
            )
        return feats.with_columns(pl.col(pl.Float64).fill_nan(0.0).fill_null(0.0))

    def result(self) -> EngineResult:
        """An ``EngineResult`` with the per-agent tables; its per-frame tables are empty."""
        empty = pl.DataFrame(schema={k: pl.String for k in ("episode_id", "agent_id")})
        alpha = self._whole.alpha if self._whole is not None else self.alpha
        if alpha is None:
            raise ValueError("no block was computed: iterate blocks() first")
        return EngineResult(
            self.params, empty, empty, empty, self.summary(), self.features(), alpha, self.rates
        )
