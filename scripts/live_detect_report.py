"""The live (causal) kinematic detector through the detection protocol (docs/LIVE.md).

On the real NGSIM arterial development set (lane changes against the boundary crossing) and on
held-out simulator episodes (ground-truth maneuvers), for the causal detector replayed frame by
frame through ``stylepredict.live`` and for the offline (centred) detector: recall ±1 s
and precision ±1.5 s, each with its counts and Wilson 95 % interval
(``stylepredict.detection.scoring.wilson_interval``), median |dt| and the random-frame and
window-centre references
(``stylepredict.detection.scoring.score_events``); then the median signed lag of the causal
events behind the offline ones and the median delay from an event's moment to the frame that
decides it (``stylepredict.live.evaluate``). The live table is checked against the batch causal
detector on the same tracks.

Usage: python scripts/live_detect_report.py [--data DIR] [--episodes N] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stylepredict.detection import DetectParams, detect
from stylepredict.detection.overspeeding import OverspeedingParams
from stylepredict.detection.reference import (
    crossing_references,
    references_on_tracks_axis,
    simulator_references,
)
from stylepredict.detection.scoring import (
    EventScore,
    score_cells,
    score_counts,
    score_events,
    score_intervals,
)
from stylepredict.ingest import read_input
from stylepredict.live.evaluate import lag_summary, lag_table, replay_events
from stylepredict.live.kinematic import Kinematic, causal_params

SIM_SPEED_LIMIT = 30.0  # [m/s] the simulator's posted limit (its overspeeding ground truth)
SIM_STYLES = ("lane_change", "overtaking", "weaving", "overspeeding")
EQUAL_TOL = 1e-9  # [s] live vs batch causal event times

HEADER = (
    "| detector | style | refs | detections | recall ±1 s (k/n) [Wilson 95 %] | precision ±1.5 s "
    "(k/n) [Wilson 95 %] | median abs dt "
    "| median abs dt (matched) | random frame: recall / median | window centre: recall / "
    "median |\n|---|---|---|---|---|---|---|---|---|---|"
)


def _intervals(s: EventScore) -> dict[str, Any]:
    """The hit counts of recall and precision and their Wilson 95 % intervals."""
    return {**score_counts(s), **{k: list(v) for k, v in score_intervals(s).items()}}


def _row(name: str, s: EventScore) -> str:
    recall, precision = score_cells(s)
    return (
        f"| {name} | {s.style} | {s.n_reference} | {s.n_detected} | {recall} | {precision} | "
        f"{s.median_abs_dt:.2f} | {s.median_abs_dt_matched:.2f} | "
        f"{s.recall_random:.2f} / {s.median_abs_dt_random:.2f} | "
        f"{s.recall_centre:.2f} / {s.median_abs_dt_centre:.2f} |"
    )


def _check_equal(live: pl.DataFrame, tracks: pl.DataFrame, params: DetectParams) -> bool:
    batch = detect(tracks, detector="kinematic", params=causal_params(params))
    key = ["episode_id", "agent_id", "style", "t"]
    a, b = live.sort(key), batch.sort(key)
    return (
        a.height == b.height
        and a["style"].to_list() == b["style"].to_list()
        and a["agent_id"].to_list() == b["agent_id"].to_list()
        and bool(np.allclose(a["t"].to_numpy(), b["t"].to_numpy(), atol=EQUAL_TOL))
    )


def _section(
    title: str,
    tracks: pl.DataFrame,
    refs: pl.DataFrame,
    styles: tuple[str, ...],
    params: DetectParams,
    ambiguous: pl.DataFrame | None = None,
) -> dict[str, Any]:
    live = replay_events(tracks, lambda: [Kinematic(params)])
    offline = detect(tracks, detector="kinematic", params=params)
    equal = _check_equal(live, tracks, params)
    print(f"\n## {title}\n\nlive == batch causal detector on the same tracks: {equal}\n")
    print(HEADER)
    scores = []
    for name, ev in (("causal (live)", live), ("offline", offline)):
        for style in styles:
            s = score_events(ev, refs, tracks, style, ambiguous=ambiguous)
            ci = _intervals(s)
            print(_row(name, s))
            scores.append({"detector": name, **s.as_dict(), **ci})
    lags = lag_table(live, offline)
    summary = lag_summary(lags, live, offline, styles)
    print(
        "\n| style | causal events | offline events | pairs (±3 s) | median lag causal − "
        "offline [s] | median delay to decision [s] |\n|---|---|---|---|---|---|"
    )
    for r in summary:
        print(
            f"| {r['style']} | {r['causal']} | {r['offline']} | {r['pairs']} | "
            f"{r['median_lag_s']:+.2f} | {r['median_delay_s']:.2f} |"
        )
    return {"live_equals_batch_causal": equal, "scores": scores, "lags": summary}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default="/work/shared/data/ngsim_arterial")
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--seed0", type=int, default=200, help="first simulator seed (held out)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    data = Path(args.data)
    # the tracks as every command reads them; the lane changes are on the file's own clock
    read = read_input(data / "tracks.csv")
    real = read.tracks
    confirmed, ambiguous = (
        references_on_tracks_axis(refs, read.origins)
        for refs in crossing_references(data / "lane_changes.csv")
    )
    out = {
        "real": _section(
            "Real: NGSIM arterial, lane changes against the boundary crossing",
            real,
            confirmed,
            ("lane_change",),
            DetectParams(),
            ambiguous,
        )
    }
    from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

    seeds = range(args.seed0, args.seed0 + args.episodes)
    eps = [simulate_episode(ScenarioConfig(), seed=k) for k in seeds]
    sim = pl.concat([e.tracks for e in eps])
    refs = simulator_references(sim, pl.concat([e.maneuvers for e in eps]))
    limit = DetectParams(overspeeding=OverspeedingParams(speed_limit=SIM_SPEED_LIMIT))
    out["sim"] = _section(
        f"Simulator ({args.episodes} episodes, seeds {seeds[0]}–{seeds[-1]})",
        sim,
        refs,
        SIM_STYLES,
        limit,
    )
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
