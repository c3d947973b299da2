"""Time Deviation Error (SPEC §8), measured beside three chance references on the same windows.

For every maneuver (``annotations.group_maneuvers``) the reference time t_ref is the mean of
its event frames where the annotation has them (e.g. a lane-boundary crossing), otherwise
E[T] of its intervals. The analysis window is the maneuver's span [first start, last end]
padded by ±``pad_s`` seconds (default 2 s) and clipped to the agent's frames. The detector's
moment t_detect is the argmax of the style's series (SLE) over the window, and

- signed error = (t_detect − t_ref) / f, TDE = its absolute value [s];
- beside it, on the same window: (1) **random** — a frame drawn uniformly from the window's
  frames, scored by its exact expectation E|U − t_ref| / f (and the exact fraction within 1 s),
  not by one draw; (2) **centre** — the window's centre frame; (3) **peer** — the same
  detector's argmax, in the same window, for the agents of the same episode that have no
  annotation of this style (mean over those peers; null when there is none).

A maneuver is *unscored*, with its reason, when the agent is not in the tracks, no frame of
the agent lies in the window, the series is undefined there, or the series is **flat** in the
window (no peak to take: its argmax would be the window's first frame). A maneuver is
**censored** when its span starts within ``censor_s`` (2 s) of the agent's first frame or ends
within it of the last; summaries are given with and without the censored ones.

**Paired comparison** (``paired_tde_summary``): two runs of the detector on the same episodes
and annotations (e.g. noise-free and with centrality noise ε) do not score the same maneuvers.
A lone agent's centrality is exactly 0, so its noise-free SLE is flat and the maneuver is
unscored; any noise gives that series a peak, which falls where the noise happens to be
largest. The difference of the two runs' mean TDEs then mixes the effect of noise with a
change of population. The paired summary compares the runs on the maneuvers scored in both
(matched by episode, agent, style and span) and gives the mean difference with a 95 %
interval from resampling episodes (``evaluation.stats.mean_ci`` weighted by each episode's
paired maneuvers), beside the counts scored by one run only.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import polars as pl

from stylepredict.detection.chance import random_frame_expectation, window_centre_error
from stylepredict.evaluation.annotations import (
    DEFAULT_RATE_HZ,
    STYLE_ABBREVIATIONS,
    expected_annotation_time,
    group_maneuvers,
)
from stylepredict.evaluation.scores import MetricsError
from stylepredict.evaluation.stats import (
    DEFAULT_BOOTSTRAP,
    DEFAULT_LEVEL,
    MIN_PAIRED_EPISODES,
    mean_ci,
)

DEFAULT_PAD_S = 2.0  # [s] padding of a maneuver's reference span on each side (SPEC §8)
DEFAULT_CENSOR_S = 2.0  # [s] a span this close to a track's start or end is censored
WITHIN_S = (0.5, 1.0)  # [s] tolerances of the "within" fractions

REASON_NO_AGENT = "agent not in the tracks"
REASON_NO_FRAME = "no frame of the agent in the window"
REASON_UNDEFINED = "series undefined in the window"
REASON_FLAT = "series flat in the window (no peak)"

TDE_COLUMNS: dict[str, pl.DataType] = {
    "episode_id": pl.String(),
    "agent_id": pl.String(),
    "style": pl.String(),
    "n_annotators": pl.Int32(),
    "start_frame": pl.Int32(),
    "end_frame": pl.Int32(),
    "expected_frame": pl.Float64(),
    "reference": pl.String(),
    "reference_frame": pl.Float64(),
    "window_start": pl.Int32(),
    "window_end": pl.Int32(),
    "t_sle_frame": pl.Int32(),
    "signed_s": pl.Float64(),
    "tde_s": pl.Float64(),
    "random_s": pl.Float64(),
    "random_within_1s": pl.Float64(),
    "centre_s": pl.Float64(),
    "peer_s": pl.Float64(),
    "peer_within_1s": pl.Float64(),
    "n_peers": pl.Int32(),
    "censored": pl.Boolean(),
    "scored": pl.Boolean(),
    "reason": pl.String(),
}


def time_deviation_error(t_sle_frame: float, expected_frame: float, rate: float) -> float:
    """TDE = |t_SLE − E[T]| / f in seconds (both times in frames, f in Hz).

    Raises:
        MetricsError: a non-positive rate.
    """
    if not rate > 0:
        raise MetricsError(f"frame rate must be positive, got {rate}")
    return abs(float(t_sle_frame) - float(expected_frame)) / float(rate)


def _peak(values: np.ndarray) -> int | str:
    """Index of the maximum of a window's series, or the reason it has none."""
    finite = np.isfinite(values)
    if not finite.any():
        return REASON_UNDEFINED
    v = values[finite]
    if float(v.max()) == float(v.min()):
        return REASON_FLAT
    return int(np.argmax(np.where(finite, values, -np.inf)))


def tde_per_maneuver(
    style_series: pl.DataFrame,
    annotations: pl.DataFrame,
    rate: float | Mapping[str, float] = DEFAULT_RATE_HZ,
    pad_s: float = DEFAULT_PAD_S,
    censor_s: float = DEFAULT_CENSOR_S,
) -> pl.DataFrame:
    """TDE and its chance references for every annotated maneuver (module docstring).

    Args:
        style_series: per (episode_id, agent_id, frame) the columns ``sle_<style>`` (the
            engine's ``styles.style_series``, or any detector's per-frame score).
        annotations: validated annotations (``validate_annotations``).
        rate: frame rate [Hz], one for all or one per episode.
        pad_s: padding [s] of each maneuver's span on both sides.
        censor_s: a span within this many seconds of the track's start or end is censored.

    Returns:
        One row per maneuver (``TDE_COLUMNS``); unscored maneuvers have null errors,
        ``scored = False`` and the reason.

    Raises:
        MetricsError: ``style_series`` lacks a needed column, or a rate or padding is invalid.
    """
    need = {"episode_id", "agent_id", "frame"}
    missing = need - set(style_series.columns)
    if missing:
        raise MetricsError(f"style series lacks column(s) {sorted(missing)}")
    if pad_s < 0 or censor_s < 0:
        raise MetricsError(f"pad_s and censor_s must be non-negative, got {pad_s}, {censor_s}")
    sle_columns = [c for c in style_series.columns if c.startswith("sle_")]
    series_by_agent: dict[tuple[str, str], tuple[np.ndarray, dict[str, np.ndarray]]] = {}
    for k, part in style_series.group_by(["episode_id", "agent_id"], maintain_order=True):
        part = part.sort("frame")
        by_column = {
            c: part[c].cast(pl.Float64).fill_null(float("nan")).to_numpy() for c in sle_columns
        }
        series_by_agent[(str(k[0]), str(k[1]))] = (part["frame"].to_numpy(), by_column)
    agents_by_episode: dict[str, list[str]] = {}
    for ep, agent in series_by_agent:
        agents_by_episode.setdefault(ep, []).append(agent)
    maneuvers = group_maneuvers(annotations)
    performers = {(m["episode_id"], m["agent_id"], m["style"]) for m in maneuvers}
    rows: list[dict[str, Any]] = []
    for m in maneuvers:
        ep, agent, style = m["episode_id"], m["agent_id"], m["style"]
        f = float(rate.get(ep, DEFAULT_RATE_HZ)) if isinstance(rate, Mapping) else float(rate)
        if not f > 0:
            raise MetricsError(f"episode {ep!r}: frame rate must be positive, got {f}")
        column = f"sle_{style}"
        if column not in style_series.columns:
            raise MetricsError(f"style series lacks column {column!r}")
        expected = expected_annotation_time(m["intervals"])
        events = m["event_frames"]
        ref = float(np.mean(events)) if events else expected
        start = min(s for s, _ in m["intervals"])
        end = max(e for _, e in m["intervals"])
        row: dict[str, Any] = {name: None for name in TDE_COLUMNS}
        row.update(
            episode_id=ep,
            agent_id=agent,
            style=style,
            n_annotators=len(set(m["annotators"])),
            start_frame=start,
            end_frame=end,
            expected_frame=expected,
            reference="event" if events else "expected_time",
            reference_frame=ref,
            scored=False,
        )
        agent_series = series_by_agent.get((ep, agent))
        if agent_series is None:
            row["reason"] = REASON_NO_AGENT
            rows.append(row)
            continue
        all_frames, values = agent_series
        censor = censor_s * f
        row["censored"] = bool(start - all_frames.min() < censor or all_frames.max() - end < censor)
        pad = round(pad_s * f)
        lo, hi = start - pad, end + pad
        a, b = np.searchsorted(all_frames, [lo, hi + 1])
        if b <= a:
            row["reason"] = REASON_NO_FRAME
            rows.append(row)
            continue
        frames: np.ndarray = all_frames[a:b]
        row["window_start"], row["window_end"] = int(frames.min()), int(frames.max())
        peak = _peak(values[column][a:b])
        if isinstance(peak, str):
            row["reason"] = peak
            rows.append(row)
            continue
        t_detect = int(frames[peak])
        row["t_sle_frame"] = t_detect
        row["signed_s"] = (t_detect - ref) / f
        row["tde_s"] = abs(t_detect - ref) / f
        row["random_s"], row["random_within_1s"] = random_frame_expectation(frames, ref, f)
        row["centre_s"] = window_centre_error(frames, ref, f)
        peer_errors: list[float] = []
        for other in agents_by_episode.get(ep, []):
            if other == agent or (ep, other, style) in performers:
                continue
            p_frames, p_values = series_by_agent[(ep, other)]
            pa, pb = np.searchsorted(p_frames, [lo, hi + 1])
            if pb <= pa:
                continue
            p_peak = _peak(p_values[column][pa:pb])
            if isinstance(p_peak, str):
                continue
            peer_errors.append(abs(float(p_frames[pa + p_peak]) - ref) / f)
        row["n_peers"] = len(peer_errors)
        if peer_errors:
            row["peer_s"] = float(np.mean(peer_errors))
            row["peer_within_1s"] = float(np.mean(np.asarray(peer_errors) <= 1.0 + 1e-9))
        row["scored"] = True
        rows.append(row)
    return pl.DataFrame(rows, schema=TDE_COLUMNS)


SUMMARY_SCHEMA: dict[str, pl.DataType] = {
    "style": pl.String(),
    "abbreviation": pl.String(),
    "n_scored": pl.Int64(),
    "n_unscored": pl.Int64(),
    "unscored_reasons": pl.String(),
    "n_censored": pl.Int64(),
    "mean_tde_s": pl.Float64(),
    "median_tde_s": pl.Float64(),
    "mean_signed_s": pl.Float64(),
    "within_0_5s": pl.Float64(),
    "within_1s": pl.Float64(),
    "chance_random_s": pl.Float64(),
    "within_1s_random": pl.Float64(),
    "chance_centre_s": pl.Float64(),
    "chance_peer_s": pl.Float64(),
    "within_1s_peer": pl.Float64(),
    "n_peer_scored": pl.Int64(),
    "mean_tde_uncensored_s": pl.Float64(),
    "n_uncensored": pl.Int64(),
}


def _mean(values: np.ndarray) -> float | None:
    return float(values.mean()) if values.size else None


def _summary_row(style: str, sub: pl.DataFrame) -> dict[str, Any]:
    scored = sub.filter(pl.col("scored"))
    unscored = sub.filter(~pl.col("scored"))
    err = scored["tde_s"].to_numpy()
    reasons = unscored.group_by("reason").len().sort("reason")
    peers = scored.filter(pl.col("peer_s").is_not_null())
    clean = scored.filter(~pl.col("censored"))
    return {
        "style": style,
        "abbreviation": STYLE_ABBREVIATIONS.get(style, "all"),
        "n_scored": scored.height,
        "n_unscored": unscored.height,
        "unscored_reasons": "; ".join(f"{r}: {n}" for r, n in reasons.iter_rows()),
        "n_censored": int(sub["censored"].fill_null(False).sum()),
        "mean_tde_s": _mean(err),
        "median_tde_s": float(np.median(err)) if err.size else None,
        "mean_signed_s": _mean(scored["signed_s"].to_numpy()),
        "within_0_5s": _mean((err <= WITHIN_S[0] + 1e-9).astype(float)),
        "within_1s": _mean((err <= WITHIN_S[1] + 1e-9).astype(float)),
        "chance_random_s": _mean(scored["random_s"].to_numpy()),
        "within_1s_random": _mean(scored["random_within_1s"].to_numpy()),
        "chance_centre_s": _mean(scored["centre_s"].to_numpy()),
        "chance_peer_s": _mean(peers["peer_s"].to_numpy()),
        "within_1s_peer": _mean(peers["peer_within_1s"].to_numpy()),
        "n_peer_scored": peers.height,
        "mean_tde_uncensored_s": _mean(clean["tde_s"].to_numpy()),
        "n_uncensored": clean.height,
    }


def tde_summary(per_maneuver: pl.DataFrame) -> pl.DataFrame:
    """TDE and its chance references per style (OS, OT, SLC, W, in that order) and pooled.

    Args:
        per_maneuver: the output of ``tde_per_maneuver``.

    Returns:
        ``SUMMARY_SCHEMA`` rows; a style with no scored maneuver has null errors. The last row
        is ``overall`` (all scored maneuvers pooled). ``mean_tde_s``/``median_tde_s`` are the
        mean/median absolute error; every ``chance_*`` column is averaged over the same scored
        maneuvers (``chance_peer_s`` over those that have peers).
    """
    rows = [_summary_row(s, per_maneuver.filter(pl.col("style") == s)) for s in STYLE_ABBREVIATIONS]
    rows.append(_summary_row("overall", per_maneuver))
    return pl.DataFrame(rows, schema=SUMMARY_SCHEMA)


#: What identifies a maneuver in ``tde_per_maneuver`` output (two runs on the same annotations
#: give the same maneuvers; equal keys, if any, are told apart by their order).
MANEUVER_KEY = ("episode_id", "agent_id", "style", "start_frame", "end_frame")

PAIRED_SCHEMA: dict[str, pl.DataType] = {
    "style": pl.String(),
    "abbreviation": pl.String(),
    "n_paired": pl.Int64(),
    "n_noisy_only": pl.Int64(),
    "n_clean_only": pl.Int64(),
    "n_paired_episodes": pl.Int64(),
    "tde_paired_s": pl.Float64(),
    "tde_paired_clean_s": pl.Float64(),
    "delta_tde_s": pl.Float64(),
    "delta_tde_ci_low_s": pl.Float64(),
    "delta_tde_ci_high_s": pl.Float64(),
}
#: The columns ``paired_tde_summary`` adds beside a summary's (all but the style's names).
PAIRED_COLUMNS = tuple(c for c in PAIRED_SCHEMA if c not in ("style", "abbreviation"))


def _keyed(per_maneuver: pl.DataFrame) -> pl.DataFrame:
    """The key columns, the occurrence among equal keys, ``scored`` and ``tde_s``."""
    missing = {*MANEUVER_KEY, "scored", "tde_s"} - set(per_maneuver.columns)
    if missing:
        raise MetricsError(f"per-maneuver TDE table lacks column(s) {sorted(missing)}")
    return per_maneuver.select(*MANEUVER_KEY, "scored", "tde_s").with_columns(
        pl.int_range(pl.len()).over(list(MANEUVER_KEY)).alias("_occurrence"),
        pl.col("scored").fill_null(False),
    )


def paired_maneuvers(clean: pl.DataFrame, noisy: pl.DataFrame) -> pl.DataFrame:
    """The maneuvers scored in both runs, with both errors.

    Args:
        clean: ``tde_per_maneuver`` of the reference run (e.g. noise-free).
        noisy: ``tde_per_maneuver`` of the other run, on the same annotations.

    Returns:
        ``MANEUVER_KEY`` columns, ``tde_clean_s`` and ``tde_s`` (the other run's), one row per
        maneuver scored in both, in the order of ``clean``.

    Raises:
        MetricsError: a table lacks a needed column.
    """
    key = [*MANEUVER_KEY, "_occurrence"]
    a = _keyed(clean).filter(pl.col("scored")).drop("scored").rename({"tde_s": "tde_clean_s"})
    b = _keyed(noisy).filter(pl.col("scored")).drop("scored")
    return a.join(b, on=key, how="inner", maintain_order="left").drop("_occurrence")


def _only_in(first: pl.DataFrame, second: pl.DataFrame) -> pl.DataFrame:
    """Maneuvers scored in ``first`` and not in ``second`` (keys and style)."""
    key = [*MANEUVER_KEY, "_occurrence"]
    a = _keyed(first).filter(pl.col("scored"))
    b = _keyed(second).filter(pl.col("scored"))
    return a.join(b, on=key, how="anti")


def _paired_row(
    style: str,
    pairs: pl.DataFrame,
    noisy_only: int,
    clean_only: int,
    n_resamples: int,
    level: float,
    seed: int,
) -> dict[str, Any]:
    row: dict[str, Any] = {name: None for name in PAIRED_SCHEMA}
    row.update(
        style=style,
        abbreviation=STYLE_ABBREVIATIONS.get(style, "all"),
        n_paired=pairs.height,
        n_noisy_only=noisy_only,
        n_clean_only=clean_only,
    )
    per_episode = (
        pairs.group_by("episode_id")
        .agg(pl.len().alias("n"), (pl.col("tde_s") - pl.col("tde_clean_s")).mean().alias("d"))
        .sort("episode_id")
    )
    row["n_paired_episodes"] = per_episode.height
    if pairs.height == 0:
        return row
    noisy = pairs["tde_s"].to_numpy()
    clean = pairs["tde_clean_s"].to_numpy()
    row["tde_paired_s"] = float(noisy.mean())
    row["tde_paired_clean_s"] = float(clean.mean())
    row["delta_tde_s"] = float((noisy - clean).mean())
    if n_resamples > 0 and per_episode.height >= MIN_PAIRED_EPISODES:
        row["delta_tde_ci_low_s"], row["delta_tde_ci_high_s"] = mean_ci(
            per_episode["d"].to_numpy(),
            n_resamples=n_resamples,
            level=level,
            seed=seed,
            weights=per_episode["n"].cast(pl.Float64).to_numpy(),
        )
    return row


def paired_tde_summary(
    clean: pl.DataFrame,
    noisy: pl.DataFrame,
    n_resamples: int = DEFAULT_BOOTSTRAP,
    level: float = DEFAULT_LEVEL,
    seed: int = 0,
) -> pl.DataFrame:
    """Two runs' TDE on the maneuvers both scored, per style and pooled (module docstring).

    Args:
        clean: ``tde_per_maneuver`` of the reference run (e.g. noise-free).
        noisy: ``tde_per_maneuver`` of the other run (e.g. with noise ε), on the same
            episodes and annotations.
        n_resamples: episode-bootstrap resamples of the difference's interval (0: none).
        level: the interval's coverage.
        seed: resampling seed.

    Returns:
        ``PAIRED_SCHEMA`` rows, one per style (OS, OT, SLC, W) and ``overall``: ``n_paired``
        maneuvers scored in both; ``n_noisy_only`` / ``n_clean_only`` scored by one run only;
        ``n_paired_episodes`` the episodes holding the paired ones; ``tde_paired_s`` and
        ``tde_paired_clean_s`` the two runs' mean TDE on the paired ones; ``delta_tde_s`` their
        difference (other − reference) with its percentile interval over episode resamples
        (null with fewer than ``MIN_PAIRED_EPISODES`` episodes or no resamples).

    Raises:
        MetricsError: a table lacks a needed column.
    """
    pairs = paired_maneuvers(clean, noisy)
    noisy_only = _only_in(noisy, clean)
    clean_only = _only_in(clean, noisy)
    rows = []
    for style in (*STYLE_ABBREVIATIONS, "overall"):
        if style == "overall":
            p, n_o, c_o = pairs, noisy_only.height, clean_only.height
        else:
            p = pairs.filter(pl.col("style") == style)
            n_o = noisy_only.filter(pl.col("style") == style).height
            c_o = clean_only.filter(pl.col("style") == style).height
        rows.append(_paired_row(style, p, n_o, c_o, n_resamples, level, seed))
    return pl.DataFrame(rows, schema=PAIRED_SCHEMA)


def tde_json(summary: pl.DataFrame) -> list[dict[str, Any]]:
    """The ``evaluate --json`` form of a summary: one entry per style with at least one maneuver.

    Returns:
        Dicts with ``style, n_scored, n_unscored, mean_abs_s, median_abs_s, mean_signed_s,
        within_1s, chance_random_s, chance_centre_s, chance_peer_s, within_1s_random`` and the
        other summary columns.
    """
    out = []
    for r in summary.iter_rows(named=True):
        if r["style"] != "overall" and r["n_scored"] + r["n_unscored"] == 0:
            continue
        entry = dict(r)
        entry["mean_abs_s"] = entry.pop("mean_tde_s")
        entry["median_abs_s"] = entry.pop("median_tde_s")
        out.append(entry)
    return out
