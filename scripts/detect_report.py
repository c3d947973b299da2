"""Reproduce the detection figures of docs/DETECTION.md (real NGSIM arterial set and simulator).

Usage: python scripts/detect_report.py [--data DIR] [--episodes N] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import polars as pl

from stylepredict.detection import DetectParams, detect
from stylepredict.detection.lane_change import LaneChangeParams
from stylepredict.detection.overspeeding import OverspeedingParams
from stylepredict.detection.paper import paper_window_events
from stylepredict.detection.reference import crossing_references, simulator_references
from stylepredict.detection.schema import events_frame
from stylepredict.detection.scoring import EventScore, score_events
from stylepredict.engine.noise import add_position_noise
from stylepredict.tracks import read_tracks

NOISE_SIGMA_M = 0.3  # [m] position noise of the robustness row
SIM_SPEED_LIMIT = 30.0  # [m/s] the simulator's posted limit (its overspeeding ground truth)


def _row(name: str, s: EventScore) -> str:
    return (
        f"| {name} | {s.style} | {s.n_reference} | {s.n_detected} | {s.recall:.2f} | "
        f"{s.precision:.2f} | {s.median_abs_dt:.2f} | {s.median_abs_dt_matched:.2f} | "
        f"{s.recall_random:.2f} / {s.median_abs_dt_random:.2f} | "
        f"{s.recall_centre:.2f} / {s.median_abs_dt_centre:.2f} | {s.precision_random:.2f} |"
    )


HEADER = (
    "| detector | style | refs | detections | recall ±1 s | precision ±1.5 s | median abs dt "
    "| median abs dt (matched) | random frame: recall / median | window centre: recall / "
    "median | random precision |\n|---|---|---|---|---|---|---|---|---|---|---|"
)


PERMUTATIONS = 2000  # label permutations of the rule's p-value (resolution 0.0005)


def _label_rule(events: pl.DataFrame, tracks: pl.DataFrame, data: Path) -> dict[str, object]:
    """Event features as a classifier: lane-changer iff the agent has a lane-change event."""
    import numpy as np

    from stylepredict.detection.features import event_features

    labels = pl.read_csv(data / "labels_lanechange.csv", schema_overrides={"agent_id": pl.String})
    feats = event_features(events, tracks).join(labels, on=["episode_id", "agent_id"])
    y = (feats["behavior"] == "aggressive").to_numpy()
    pred = feats["lane_change_count"].to_numpy() > 0

    def balanced(truth: np.ndarray) -> float:
        return 0.5 * (pred[truth].mean() + (~pred[~truth]).mean())

    score = balanced(y)
    rng = np.random.default_rng(0)
    null = np.array([balanced(rng.permutation(y)) for _ in range(PERMUTATIONS)])
    p = (1 + int(np.sum(null >= score))) / (1 + PERMUTATIONS)
    tp, fn = int((pred & y).sum()), int((~pred & y).sum())
    fp, tn = int((pred & ~y).sum()), int((~pred & ~y).sum())
    print(
        f"\nLane-changer vs keeper from events ({y.sum()} / {(~y).sum()} labelled agents; "
        f"rule: any lane_change event): balanced accuracy {score:.3f} "
        f"(TP {tp}, FN {fn}, FP {fp}, TN {tn}), label-permutation p = {p:.4f} "
        f"({PERMUTATIONS} permutations)"
    )
    return {"balanced_accuracy": score, "tp": tp, "fn": fn, "fp": fp, "tn": tn, "p_value": p}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default="/work/shared/data/ngsim_arterial")
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--seed0", type=int, default=200, help="first simulator seed (held out)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    out: dict[str, list[dict[str, object]]] = {"real": [], "sim": [], "labels": []}
    data = Path(args.data)
    real, _ = read_tracks(data / "tracks.csv")
    confirmed, ambiguous = crossing_references(data / "lane_changes.csv")
    print("## Real: NGSIM arterial, lane changes against the boundary crossing\n")
    print(HEADER)
    labels = pl.read_csv(
        data / "labels_lanechange.csv", schema_overrides={"agent_id": pl.String}
    ).filter(pl.col("behavior") == "conservative")
    keepers = real.join(labels.select("episode_id", "agent_id"), on=["episode_id", "agent_id"])
    keeper_minutes = keepers.height / 10.0 / 60.0
    runs = [
        ("kinematic", detect(real)),
        ("paper", detect(real, detector="paper")),
        (
            "paper, argmax in each window",
            events_frame(paper_window_events(real, confirmed, radius=20.0)),
        ),
        (
            "kinematic, 1.5 m threshold (sensitivity, not the default)",
            detect(real, params=DetectParams(lane_change=LaneChangeParams(min_displacement_m=1.5))),
        ),
    ]
    keeper_rows = []
    for name, ev in runs:
        s = score_events(ev, confirmed, real, "lane_change", ambiguous=ambiguous)
        print(_row(name, s))
        on_keepers = ev.filter(pl.col("style") == "lane_change").join(
            labels.select("episode_id", "agent_id"), on=["episode_id", "agent_id"]
        )
        keeper_rows.append((name, on_keepers.height))
        out["real"].append({"detector": name, **s.as_dict(), "on_keepers": on_keepers.height})
    print(
        f"\nLane-change detections on the {labels.height} labelled lane keepers "
        f"({keeper_minutes:.1f} min observed):"
    )
    for name, k in keeper_rows:
        print(f"- {name}: {k} ({k / keeper_minutes:.2f} per minute)")
    out["labels"] = [_label_rule(runs[0][1], real, data)]
    from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

    seeds = range(args.seed0, args.seed0 + args.episodes)
    eps = [simulate_episode(ScenarioConfig(), seed=k) for k in seeds]
    sim = pl.concat([e.tracks for e in eps])
    refs = simulator_references(sim, pl.concat([e.maneuvers for e in eps]))
    noisy = add_position_noise(sim, NOISE_SIGMA_M, seed=1).with_columns(
        pl.lit(None, dtype=pl.Float64).alias("vx"), pl.lit(None, dtype=pl.Float64).alias("vy")
    )
    print(f"\n## Simulator ({args.episodes} episodes, seeds {seeds[0]}–{seeds[-1]})\n")
    limit = DetectParams(overspeeding=OverspeedingParams(speed_limit=SIM_SPEED_LIMIT))
    print(HEADER)
    for name, tracks, det in (
        ("kinematic", sim, "kinematic"),
        (f"kinematic, σ = {NOISE_SIGMA_M} m", noisy, "kinematic"),
        ("paper", sim, "paper"),
    ):
        ev = detect(tracks, detector=det, params=limit if det == "kinematic" else None)
        for style in ("lane_change", "overtaking", "weaving", "overspeeding"):
            s = score_events(ev, refs, tracks, style)
            print(_row(name, s))
            out["sim"].append({"detector": name, **s.as_dict()})
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
