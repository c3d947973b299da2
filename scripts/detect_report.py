"""Reproduce the detection figures of docs/DETECTION.md (real NGSIM arterial set and simulator).

Usage: python scripts/detect_report.py [--data DIR] [--episodes N] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import polars as pl

from stylepredict.detect import detect
from stylepredict.detect.reference import crossing_references, simulator_references
from stylepredict.detect.scoring import EventScore, score_events
from stylepredict.noise import add_position_noise
from stylepredict.tracks import read_tracks

NOISE_SIGMA_M = 0.3  # [m] position noise of the robustness row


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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default="/work/shared/data/ngsim_arterial")
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    out: dict[str, list[dict[str, object]]] = {"real": [], "sim": []}
    data = Path(args.data)
    real, _ = read_tracks(data / "tracks.csv")
    confirmed, ambiguous = crossing_references(data / "lane_changes.csv")
    print("## Real: NGSIM arterial, lane changes against the boundary crossing\n")
    print(HEADER)
    for det in ("kinematic", "paper"):
        ev = detect(real, detector=det)
        s = score_events(ev, confirmed, real, "lane_change", ambiguous=ambiguous)
        print(_row(det, s))
        out["real"].append({"detector": det, **s.as_dict()})
    from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

    eps = [simulate_episode(ScenarioConfig(), seed=k) for k in range(args.episodes)]
    sim = pl.concat([e.tracks for e in eps])
    refs = simulator_references(sim, pl.concat([e.maneuvers for e in eps]))
    noisy = add_position_noise(sim, NOISE_SIGMA_M, seed=1).with_columns(
        pl.lit(None, dtype=pl.Float64).alias("vx"), pl.lit(None, dtype=pl.Float64).alias("vy")
    )
    print(f"\n## Simulator ({args.episodes} episodes, default scenario)\n")
    print(HEADER)
    for name, tracks, det in (
        ("kinematic", sim, "kinematic"),
        (f"kinematic, σ = {NOISE_SIGMA_M} m", noisy, "kinematic"),
        ("paper", sim, "paper"),
    ):
        ev = detect(tracks, detector=det)
        for style in ("lane_change", "overtaking"):
            s = score_events(ev, refs, tracks, style)
            print(_row(name, s))
            out["sim"].append({"detector": name, **s.as_dict()})
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
