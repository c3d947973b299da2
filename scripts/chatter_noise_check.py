"""Why does the kinematic detector's recall rise under correlated position noise?

Usage: python scripts/chatter_noise_check.py [--seed 300]

One highway-check episode (vector simulator, 101 vehicles, 5 lanes, 180 s) scored four ways:
clean, σ = 0.3 m white, and σ = 0.3 m correlated over 1 s and 3 s (velocity columns
dropped, as ``scripts/highway_check.py`` does). The simulator's lane changes are split by the
gap to the vehicle's nearest other lane change: *isolated* (none within 4 s) and *chatter*
(another within 1.5 s: swings across a boundary and back). For each, the kinematic
detector's recall within 1 s with a Wilson 95 % interval; then the displacement score
(``score``, |D| [m]) of the chatter changes found under τ = 1 s noise but not clean, against
those found clean. Results in docs/DETECTION.md, *Highway-scale check*.
"""

from __future__ import annotations

import argparse

import numpy as np
import polars as pl
from highway_check import positions_only  # scripts/ is on sys.path when this script runs

from stylepredict.detection import detect
from stylepredict.detection.reference import simulator_references
from stylepredict.detection.scoring import wilson_interval
from stylepredict.sim.recorder import ScenarioConfig, simulate_episode


def nearest_other(refs: pl.DataFrame) -> pl.DataFrame:
    """Every lane change with the gap to the same vehicle's nearest other one [s]."""
    rows = []
    for (ep, ag), g in refs.group_by(["episode_id", "agent_id"], maintain_order=True):
        t = np.sort(g["t_ref"].to_numpy())
        for k, tk in enumerate(t):
            others = np.delete(t, k)
            gap = float(np.min(np.abs(others - tk))) if others.size else np.inf
            rows.append((ep, ag, float(tk), gap))
    return pl.DataFrame(rows, schema=["episode_id", "agent_id", "t_ref", "gap"], orient="row")


def hits(tracks: pl.DataFrame, refs: pl.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Per reference, whether a kinematic lane change lies within 1 s, and that one's score."""
    ev = detect(tracks, detector="kinematic", styles=("lane_change",))
    by: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for ep, ag, t, score in ev.select("episode_id", "agent_id", "t", "score").iter_rows():
        by.setdefault((ep, ag), []).append((t, score))
    found, scores = [], []
    for ep, ag, t_ref, _gap in refs.iter_rows():
        near = [(abs(t - t_ref), s) for t, s in by.get((ep, ag), []) if abs(t - t_ref) <= 1.0]
        found.append(bool(near))
        scores.append(min(near)[1] if near else np.nan)
    return np.asarray(found), np.asarray(scores)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=300)
    args = ap.parse_args()
    config = ScenarioConfig(vehicles=100, lanes=5, duration=180.0, name="highway")
    episode = simulate_episode(config, seed=args.seed, engine="vector")
    refs = simulator_references(episode.tracks, episode.maneuvers)
    refs = nearest_other(refs.filter(pl.col("style") == "lane_change"))
    gap = refs["gap"].to_numpy()
    parts = {"isolated (none within 4 s)": gap > 4.0, "chatter (another within 1.5 s)": gap < 1.5}
    scenes = {
        "clean": episode.tracks,
        "σ = 0.3 m, white": positions_only(episode.tracks),
        "σ = 0.3 m, over 1 s": positions_only(episode.tracks, 1.0),
        "σ = 0.3 m, over 3 s": positions_only(episode.tracks, 3.0),
    }
    print(f"seed {args.seed}: {refs.height} lane changes\n")
    print("| scene | " + " | ".join(parts) + " |\n|---|" + "---|" * len(parts))
    found: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, tracks in scenes.items():
        found[name] = hits(tracks, refs)
        cells = []
        for mask in parts.values():
            k, n = int(found[name][0][mask].sum()), int(mask.sum())
            lo, hi = wilson_interval(k, n)
            cells.append(f"{k / n:.3f} ({k}/{n}) [{lo:.3f}, {hi:.3f}]")
        print(f"| {name} | " + " | ".join(cells) + " |")
    chatter = parts["chatter (another within 1.5 s)"]
    clean_hit, clean_score = found["clean"]
    noisy_hit, noisy_score = found["σ = 0.3 m, over 1 s"]
    new = chatter & noisy_hit & ~clean_hit
    q = np.quantile(noisy_score[new], [0.1, 0.5, 0.9])
    old = np.quantile(clean_score[chatter & clean_hit], [0.1, 0.5, 0.9])
    print(
        f"\nchatter changes found at τ = 1 s but not clean: {int(new.sum())}, displacement "
        f"score 10/50/90 %: {q[0]:.2f} / {q[1]:.2f} / {q[2]:.2f} m; chatter changes found "
        f"clean: {old[0]:.2f} / {old[1]:.2f} / {old[2]:.2f} m"
    )


if __name__ == "__main__":
    main()
