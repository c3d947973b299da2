"""Choose the kinematic lane-change thresholds on augmented simulator episodes (never real data).

Usage: python scripts/tune_detector.py [--seeds 0-5,100-105] [--aug-seed 7] [--cache DIR] [--lanes]

The development scenes are ``stylepredict.detection.devset.augment_episode`` applied to simulated
episodes of the default scenario (tuning seeds 0–5 and 100–105; the reporting seeds 200–205 are
never used here). The parameters are searched stage by stage (``STAGES``, each grid
with the best values of the stages before), every combination scored by the event protocol
(``stylepredict.detection.scoring``) and ranked by ``objective``; the best five of each stage
and the chosen values are printed. ``--lanes`` instead searches ``LANE_GRID``, the learned lane
model's parameters of the ``lanes`` detector (``stylepredict.detection.lanes``), with the
kinematic thresholds at their defaults, over the full grid at once.
"""

from __future__ import annotations

import argparse
import itertools
from dataclasses import replace
from pathlib import Path

import numpy as np
import polars as pl

from stylepredict.detection.devset import augment_episode
from stylepredict.detection.lane_change import LaneChangeParams, lane_change_events
from stylepredict.detection.lanes import LaneModel, LaneModelParams, lane_model
from stylepredict.detection.reference import simulator_references
from stylepredict.detection.schema import events_frame
from stylepredict.detection.scoring import EventScore, score_events
from stylepredict.detection.signals import Signals, compute_signals


def parse_seeds(text: str) -> list[int]:
    """``"0-5,100-105"`` → [0, …, 5, 100, …, 105]."""
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out.extend(range(int(lo), int(hi or lo) + 1))
    return out


def devset(
    seeds: list[int], aug_seed: int, cache: Path | None
) -> tuple[pl.DataFrame, pl.DataFrame, pl.DataFrame]:
    """Augmented simulated scenes, their lane-change references and the ambiguous ones
    (cached as Parquet)."""
    name = f"devset-{'_'.join(map(str, seeds))}-aug{aug_seed}"
    parts = ("tracks", "refs", "ambiguous")
    if cache is not None and (cache / f"{name}.tracks.parquet").exists():
        a, b, c = (pl.read_parquet(cache / f"{name}.{part}.parquet") for part in parts)
        return a, b, c
    from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

    rng = np.random.default_rng(aug_seed)
    got: list[list[pl.DataFrame]] = [[], [], []]
    for seed in seeds:
        raw = cache / f"sim-{seed}.tracks.parquet" if cache is not None else None
        if raw is not None and raw.exists():
            sim = pl.read_parquet(raw)
            r = pl.read_parquet(raw.with_name(f"sim-{seed}.refs.parquet"))
        else:
            ep = simulate_episode(ScenarioConfig(), seed=seed)
            sim, r = ep.tracks, simulator_references(ep.tracks, ep.maneuvers)
            if raw is not None:
                raw.parent.mkdir(parents=True, exist_ok=True)
                sim.write_parquet(raw)
                r.write_parquet(raw.with_name(f"sim-{seed}.refs.parquet"))
        for store, table in zip(got, augment_episode(sim, r, rng), strict=True):
            store.append(table)
    tracks, refs, ambiguous = (pl.concat(g) for g in got)
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        for part, table in zip(parts, (tracks, refs, ambiguous), strict=True):
            table.write_parquet(cache / f"{name}.{part}.parquet")
    return tracks, refs, ambiguous


#: Stages of the coordinate search: each grid is searched with the best values found so far.
STAGES: tuple[dict[str, tuple[float, ...]], ...] = (
    {
        "v_on": (0.2, 0.25, 0.3, 0.35),
        "smooth_s": (0.3, 0.6),
        "min_displacement_m": (1.5, 1.8, 2.1, 2.4),
    },
    {"min_censored_displacement_m": (0.9, 1.2, 1.5), "min_censored_peak": (0.4, 0.5, 0.7)},
    {"peak_weight": (0.0, 0.25, 0.5, 0.75, 1.0), "censored_peak_weight": (0.5, 0.75, 1.0)},
)


#: The lane model's grid (``--lanes``): confidence, smoothing of d, and the crossing rule.
LANE_GRID: dict[str, tuple[float, ...]] = {
    "min_resultant": (0.4, 0.5, 0.6, 0.7),
    "min_agents": (3.0, 5.0),
    "smooth_s": (0.3, 0.5),
    "settle_m": (0.2, 0.3, 0.5),
    "min_crossing_displacement_m": (0.4, 0.6, 0.9),
}
#: The parameters the lane model itself reads (the others only its use in the decision).
MODEL_KEYS = ("min_resultant", "min_agents", "smooth_s")


def objective(s: EventScore) -> float:
    """recall + precision − 0.5 · median |dt| of the matched references [s]."""
    med = s.median_abs_dt_matched if np.isfinite(s.median_abs_dt_matched) else 9.0
    return s.recall + s.precision - 0.5 * med


def search_lanes(
    signals: Signals, tracks: pl.DataFrame, refs: pl.DataFrame, ambiguous: pl.DataFrame
) -> None:
    """Score every combination of ``LANE_GRID`` with the ``lanes`` decision; print the best."""
    models: dict[tuple[float, ...], LaneModel] = {}
    results = []
    for values in itertools.product(*LANE_GRID.values()):
        kw = dict(zip(LANE_GRID, values, strict=True))
        params = LaneModelParams(**kw)
        key = tuple(kw[k] for k in MODEL_KEYS)
        if key not in models:
            models[key] = lane_model(signals, params)
        model = replace(models[key], params=params)
        ev = events_frame(lane_change_events(signals, None, "lanes", model))
        s = score_events(ev, refs, tracks, "lane_change", ambiguous=ambiguous)
        results.append((objective(s), kw, s))
    results.sort(key=lambda r: -r[0])
    for j, kw, s in results[:10]:
        print(
            f"{j:.3f} {kw} recall {s.recall:.3f} precision {s.precision:.3f} "
            f"median {s.median_abs_dt:.3f} matched {s.median_abs_dt_matched:.3f}",
            flush=True,
        )
    print(f"best: {results[0][1]}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0-5,100-105")
    ap.add_argument("--aug-seed", type=int, default=7)
    ap.add_argument("--cache", default=None)
    ap.add_argument("--lanes", action="store_true", help="search the lane model's LANE_GRID")
    args = ap.parse_args()
    tracks, refs, ambiguous = devset(
        parse_seeds(args.seeds), args.aug_seed, Path(args.cache) if args.cache else None
    )
    print(f"{tracks['episode_id'].n_unique()} scenes, {refs.height} lane changes")
    signals = compute_signals(tracks)
    if args.lanes:
        search_lanes(signals, tracks, refs, ambiguous)
        return
    best: dict[str, float] = {}
    for stage in STAGES:
        results = []
        names = list(stage)
        for values in itertools.product(*stage.values()):
            params = LaneChangeParams(**{**best, **dict(zip(names, values, strict=True))})
            ev = events_frame(lane_change_events(signals, params))
            s = score_events(ev, refs, tracks, "lane_change", ambiguous=ambiguous)
            results.append((objective(s), values, s))
        results.sort(key=lambda r: -r[0])
        for j, values, s in results[:5]:
            print(
                f"{j:.3f} {dict(zip(names, values, strict=True))} recall {s.recall:.2f} "
                f"precision {s.precision:.2f} median {s.median_abs_dt:.2f} "
                f"matched {s.median_abs_dt_matched:.2f} "
                f"(random {s.recall_random:.2f}/{s.median_abs_dt_random:.2f})",
                flush=True,
            )
        best.update(dict(zip(names, results[0][1], strict=True)))
    print(f"chosen: {best}")


if __name__ == "__main__":
    main()
