"""The running-SLE rule of ``annotate``: causal per-frame style scores and p_aggressive.

For style s, r_s(t) = max_{u ≤ t} SLE_s(u) / q_s, with q_s the ``RULE_QUANTILE`` quantile of the
per-agent SLE_max_s over the log's agents (``rule_scales``), capped at ``RULE_CAP``; p_aggressive
is a logistic of the largest r_s (slope ``RULE_GAIN`` at 1). See ``stylepredict.report.annotate``.
"""

from __future__ import annotations

import math

import numpy as np
import polars as pl

from stylepredict.engine.features import (
    EngineResult,
)
from stylepredict.engine.styles import STYLE_ABBREVIATIONS, STYLES

RULE_NAME = "rule:running-sle-v1"


RULE_QUANTILE = 0.75  # per-agent SLE_max quantile that scores 1


RULE_CAP = 3.0  # cap of a style's normalised score


RULE_GAIN = 4.0  # slope of the logistic at score 1


def rule_scales(features: pl.DataFrame) -> dict[str, float]:
    """The running-SLE rule's q_s per style: the ``RULE_QUANTILE`` quantile of SLE_max_s.

    Returns:
        q_s per style (``inf`` where the quantile is not a positive number: that style then
        scores 0).
    """
    scales = {}
    for style in STYLES:
        q = features[f"sle_max_{style}"].quantile(RULE_QUANTILE)
        scales[style] = float(q) if q is not None and math.isfinite(q) and q > 0 else math.inf
    return scales


def rule_block(
    styles: pl.DataFrame, scales: dict[str, float], carry: pl.DataFrame | None = None
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """The running-SLE rule (module docstring) on consecutive frames of the agents' tracks.

    Args:
        styles: per-frame ``sle_<style>`` with ``episode_id, agent_id, frame``: a whole log,
            or one block of frames after the blocks before it.
        scales: ``rule_scales`` of the whole log's features.
        carry: the running maxima after the previous blocks (the second value this returned
            for them); ``None`` for the first block.

    Returns:
        ``episode_id, agent_id, frame, p_aggressive, dominant_style`` sorted by agent and
        frame, and the running maxima to carry into the next block.
    """
    keys = ["episode_id", "agent_id"]
    maxima = [f"_m_{style}" for style in STYLES]
    out = styles.sort(*keys, "frame").select(
        *keys,
        "frame",
        *(
            pl.col(f"sle_{style}").fill_nan(0.0).fill_null(0.0).cum_max().over(keys).alias(m)
            for style, m in zip(STYLES, maxima, strict=True)
        ),
    )
    if carry is not None and carry.height:
        out = out.join(carry, on=keys, how="left", suffix="_c", maintain_order="left")
        out = out.with_columns(pl.max_horizontal(m, f"{m}_c").alias(m) for m in maxima).drop(
            f"{m}_c" for m in maxima
        )
    last = out.group_by(keys, maintain_order=True).agg(pl.col(m).last() for m in maxima)
    if carry is not None and carry.height:
        last = pl.concat([carry.join(last, on=keys, how="anti"), last])
    ratios = [
        (pl.col(m) / scales[style]).clip(upper_bound=RULE_CAP)
        for style, m in zip(STYLES, maxima, strict=True)
    ]
    r = out.select(ratios).to_numpy()
    score = r.max(axis=1) if r.size else np.zeros(0)
    best = np.argmax(r, axis=1) if r.size else np.zeros(0, dtype=np.int64)
    abbrev = np.array([STYLE_ABBREVIATIONS[s] for s in STYLES])
    dominant = np.where(score > 0, abbrev[best], "")
    p = 1.0 / (1.0 + np.exp(-RULE_GAIN * (score - 1.0)))
    preds = out.select(*keys, "frame").with_columns(
        pl.Series("p_aggressive", p, dtype=pl.Float64),
        pl.Series("dominant_style", dominant, dtype=pl.String),
    )
    return preds, last


def rule_predictions(result: EngineResult) -> pl.DataFrame:
    """The running-SLE rule (module docstring) per frame of a whole engine result.

    Returns:
        ``episode_id, agent_id, frame, p_aggressive, dominant_style``.
    """
    return rule_block(result.styles, rule_scales(result.features))[0]
