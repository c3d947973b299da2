"""Style likelihood and intensity (SLE, SIE) from the centrality polynomials (SPEC §5, Table I).

| style | centrality | SLE(t) | SIE(t) |
|---|---|---|---|
| overspeeding | degree ζ_d | abs ζ_d′ | abs ζ_d″ |
| overtaking | closeness ζ_c | abs ζ_c′ | abs ζ_c″ |
| sudden lane change | closeness ζ_c | abs ζ_c′ | abs ζ_c″ |
| weaving | closeness ζ_c | sharp critical points | ε-sharpness at each |

Conservative driving (driving slowly, no lane change) is the low end of the same series (abs
first derivative ≈ 0, abs second derivative low); classifiers read it from the features.

**Weaving.** Critical points are zero crossings of the fitted ζ_c′ (local extrema of ζ_c). The
ε-sharpness at t_c is ``max_{|s − t_c| ≤ ε} |ζ_c(s) − ζ_c(t_c)| / (1 + |ζ_c(t_c)|)`` on the
fitted ζ_c (ε in seconds, default 1 s); points whose sharpness does not exceed ``tol`` (default
0.005) are dropped as flat stretches. Per frame, ``sie_weaving`` is the sharpness at a kept
point (0 elsewhere) and **Decision:** ``sle_weaving`` is the number of kept points within
± ``weave_window / 2`` (default 4 s) — so SLE_max is the densest count of sharp extrema and its
argmax t_SLE falls in the middle of a weaving stretch; the total count over the period is
reported as ``weaving_count``.

SLE_max is the maximum over the analysis period and t_SLE its argmax (the first on ties).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import polars as pl

from stylepredict.errors import ConfigError

STYLES: tuple[str, ...] = ("overspeeding", "overtaking", "sudden_lane_change", "weaving")
STYLE_ABBREVIATIONS: dict[str, str] = {
    "overspeeding": "OS",
    "overtaking": "OT",
    "sudden_lane_change": "SLC",
    "weaving": "W",
}
#: Table I: which centrality each style reads.
STYLE_CENTRALITY: dict[str, str] = {
    "overspeeding": "degree",
    "overtaking": "closeness",
    "sudden_lane_change": "closeness",
    "weaving": "closeness",
}
DEFAULT_SHARPNESS_EPS_S = 1.0  # [s] ε of the ε-sharpness
DEFAULT_SHARPNESS_TOL = 0.005  # sharpness at or below this is a flat stretch
DEFAULT_WEAVE_WINDOW_S = 4.0  # [s] span over which sharp extrema are counted per frame


@dataclass(frozen=True)
class WeavingParams:
    """Parameters of the weaving detector (see the module docstring)."""

    epsilon_s: float = DEFAULT_SHARPNESS_EPS_S
    tol: float = DEFAULT_SHARPNESS_TOL
    window_s: float = DEFAULT_WEAVE_WINDOW_S

    def __post_init__(self) -> None:
        if not self.epsilon_s > 0:
            raise ConfigError(f"sharpness epsilon must be positive seconds, got {self.epsilon_s}")
        if not self.tol >= 0:
            raise ConfigError(f"sharpness tolerance must be ≥ 0, got {self.tol}")
        if not self.window_s > 0:
            raise ConfigError(f"weave window must be positive seconds, got {self.window_s}")


def critical_points(d1: np.ndarray) -> np.ndarray:
    """Indices where the first derivative crosses zero (the frame nearer zero of each crossing).

    A run of exact zeros counts once, at its middle, and only if the sign differs either side.
    """
    n = len(d1)
    if n < 3:
        return np.zeros(0, dtype=np.int64)
    sign = np.sign(d1)
    out: list[int] = []
    k = 0
    last_sign = 0.0
    last_idx = -1
    while k < n:
        s = sign[k]
        if s == 0:
            j = k
            while j < n and sign[j] == 0:
                j += 1
            if last_sign != 0 and j < n and sign[j] == -last_sign:
                out.append((k + j - 1) // 2)
            if j < n:
                last_sign, last_idx = sign[j], j
            k = j + 1
            continue
        if last_sign != 0 and s == -last_sign and last_idx == k - 1:
            out.append(k if abs(d1[k]) < abs(d1[k - 1]) else k - 1)
        last_sign, last_idx = s, k
        k += 1
    return np.asarray(out, dtype=np.int64)


def sharpness(values: np.ndarray, points: np.ndarray, half_frames: int) -> np.ndarray:
    """ε-sharpness of ``values`` at each index in ``points`` (window of ± ``half_frames``)."""
    out = np.zeros(len(points))
    n = len(values)
    for k, c in enumerate(points):
        lo, hi = max(0, c - half_frames), min(n, c + half_frames + 1)
        out[k] = np.max(np.abs(values[lo:hi] - values[c])) / (1.0 + abs(values[c]))
    return out


def weaving_series(
    closeness_fit: np.ndarray, closeness_d1: np.ndarray, rate: float, params: WeavingParams
) -> tuple[np.ndarray, np.ndarray, int]:
    """Per-frame SLE and SIE of weaving for one contiguous series, and its kept-point count."""
    n = len(closeness_fit)
    sle = np.zeros(n)
    sie = np.zeros(n)
    points = critical_points(closeness_d1)
    if len(points) == 0:
        return sle, sie, 0
    sharp = sharpness(closeness_fit, points, max(1, round(params.epsilon_s * rate)))
    keep = sharp > params.tol
    kept, kept_sharp = points[keep], sharp[keep]
    sie[kept] = kept_sharp
    if len(kept):
        half = max(1, round(params.window_s * rate / 2))
        marks = np.zeros(n)
        marks[kept] = 1.0
        csum = np.concatenate([[0.0], np.cumsum(marks)])
        idx = np.arange(n)
        sle = csum[np.minimum(n, idx + half + 1)] - csum[np.maximum(0, idx - half)]
    return sle, sie, int(keep.sum())


def style_columns() -> list[str]:
    """The per-frame SLE/SIE column names, in ``STYLES`` order."""
    return [f"{kind}_{style}" for style in STYLES for kind in ("sle", "sie")]


def styles_from_polynomials(
    poly: pl.DataFrame, rates: dict[str, float], params: WeavingParams | None = None
) -> pl.DataFrame:
    """Per-frame SLE/SIE of every style from fitted centrality polynomials.

    Args:
        poly: ``episode_id, agent_id, frame, t, segment`` and ``closeness_fit, closeness_d1,
            closeness_d2, degree_d1, degree_d2`` (see ``stylepredict.engine.features``), sorted by
            episode, agent, frame.
        rates: frame rate [Hz] per episode.
        params: weaving detector parameters.

    Returns:
        ``poly``'s key columns with ``sle_<style>, sie_<style>`` for every style.
    """
    params = params or WeavingParams()
    n = poly.height
    sle_w = np.zeros(n)
    sie_w = np.zeros(n)
    fit = poly["closeness_fit"].to_numpy()
    d1 = poly["closeness_d1"].to_numpy()
    seg = poly["segment"].to_numpy()
    eps = poly["episode_id"].to_numpy()
    if n:
        bounds = np.flatnonzero(np.diff(seg)) + 1
        starts = np.concatenate([[0], bounds])
        ends = np.concatenate([bounds, [n]])
        for s, e in zip(starts, ends, strict=True):
            a, b, _ = weaving_series(fit[s:e], d1[s:e], rates[eps[s]], params)
            sle_w[s:e], sie_w[s:e] = a, b
    abs_ = pl.col
    return poly.select(
        "episode_id",
        "agent_id",
        "frame",
        "t",
        abs_("degree_d1").abs().alias("sle_overspeeding"),
        abs_("degree_d2").abs().alias("sie_overspeeding"),
        abs_("closeness_d1").abs().alias("sle_overtaking"),
        abs_("closeness_d2").abs().alias("sie_overtaking"),
        abs_("closeness_d1").abs().alias("sle_sudden_lane_change"),
        abs_("closeness_d2").abs().alias("sie_sudden_lane_change"),
        pl.Series("sle_weaving", sle_w),
        pl.Series("sie_weaving", sie_w),
    )


def style_summary(series: pl.DataFrame) -> pl.DataFrame:
    """SLE_max, t_SLE and the intensity per agent and style over each agent's whole track.

    Args:
        series: per-frame SLE/SIE (``styles_from_polynomials`` or ``style_series``).

    Returns:
        ``episode_id, agent_id, style, sle_max, t_sle_frame, t_sle_s, sie_at_t_sle, sie_max``;
        for weaving ``sle_max`` is the densest count and ``count`` (all styles: number of
        frames with a non-zero SIE for weaving, else null) the total of kept points.
    """
    frames = []
    for style in STYLES:
        sle, sie = f"sle_{style}", f"sie_{style}"
        agg = (
            series.sort("episode_id", "agent_id", "frame")
            .group_by("episode_id", "agent_id", maintain_order=True)
            .agg(
                pl.col(sle).max().alias("sle_max"),
                pl.col("frame").get(pl.col(sle).arg_max()).alias("t_sle_frame"),
                pl.col("t").get(pl.col(sle).arg_max()).alias("t_sle_s"),
                pl.col(sie).get(pl.col(sle).arg_max()).alias("sie_at_t_sle"),
                pl.col(sie).max().alias("sie_max"),
                ((pl.col(sie) > 0).sum() if style == "weaving" else pl.lit(None))
                .cast(pl.Int64)
                .alias("count"),
            )
            .with_columns(pl.lit(style).alias("style"))
        )
        frames.append(agg)
    return pl.concat(frames).select(
        "episode_id",
        "agent_id",
        "style",
        "sle_max",
        "t_sle_frame",
        "t_sle_s",
        "sie_at_t_sle",
        "sie_max",
        "count",
    )
