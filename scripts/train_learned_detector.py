"""Train the learned lane-change detector on augmented simulator episodes (never real data).

Usage: python scripts/train_learned_detector.py [--out FILE] [--cache DIR]
(default FILE: stylepredict/detection/learned_lane_change.json)

Training scenes: simulated episodes of the default scenario, seeds 0–5, each augmented four
times (``stylepredict.detection.devset``, augmentation seeds 11, 12, 14, 15). The decision
threshold is then chosen on seeds 100–105 (augmentation seed 13) by ``recall + precision −
0.5 · median |dt| (matched)``. The reporting seeds 200–205 and the real data are not used.
Per frame the target is 1 within ± 0.4 s of a lane-boundary crossing, 0 beyond 1 s of every
crossing; frames in between, and frames within 3 s of a crossing cut off by the track's
trimming, are left out. Negatives are subsampled to 30 per positive (seeded). Deterministic:
the same inputs give the same weights.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import polars as pl
from sklearn.neural_network import MLPClassifier

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tune_detector import devset

from stylepredict.detection.learned import (
    POSITIVE_S,
    LearnedModel,
    lane_change_features,
    learned_events,
)
from stylepredict.detection.schema import events_frame
from stylepredict.detection.scoring import score_events
from stylepredict.detection.signals import compute_signals

TRAIN_SEEDS = list(range(0, 6))
TRAIN_AUG = (11, 12, 14, 15)
VALID_SEEDS = list(range(100, 106))
VALID_AUG = 13
IGNORE_S = 1.0  # [s] frames between POSITIVE_S and this from a crossing are left out
AMBIGUOUS_S = 3.0  # [s] frames this close to a cut-off crossing are left out
NEGATIVES_PER_POSITIVE = 30
HIDDEN = (24, 12)
THRESHOLDS = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95)


def _nearest(table: pl.DataFrame, refs: pl.DataFrame) -> np.ndarray:
    """Per row of ``table`` the distance [s] to the nearest reference of its agent (inf: none)."""
    out = np.full(table.height, np.inf)
    keys = table.select("episode_id", "agent_id").rows()
    t = table["t"].to_numpy()
    by: dict[tuple[str, str], list[float]] = {}
    for ep, ag, tr in refs.select("episode_id", "agent_id", "t_ref").iter_rows():
        by.setdefault((ep, ag), []).append(tr)
    for i, key in enumerate(keys):
        r = by.get(key)
        if r:
            out[i] = np.min(np.abs(np.asarray(r) - t[i]))
    return out


def training_rows(seeds: list[int], aug: int, cache: Path | None) -> tuple[np.ndarray, np.ndarray]:
    """Features and 0/1 targets of one augmented scene set."""
    tracks, refs, ambiguous = devset(seeds, aug, cache)
    signals = compute_signals(tracks)
    x, _ = lane_change_features(signals)
    near = _nearest(signals.table, refs)
    cut = _nearest(signals.table, ambiguous)
    keep = ((near <= POSITIVE_S) | (near > IGNORE_S)) & (cut > AMBIGUOUS_S)
    return x[keep], (near[keep] <= POSITIVE_S).astype(np.int64)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="stylepredict/detection/learned_lane_change.json")
    ap.add_argument("--cache", default=None)
    args = ap.parse_args()
    cache = Path(args.cache) if args.cache else None
    parts = [training_rows(TRAIN_SEEDS, aug, cache) for aug in TRAIN_AUG]
    x = np.concatenate([p[0] for p in parts])
    y = np.concatenate([p[1] for p in parts])
    rng = np.random.default_rng(0)
    pos = np.flatnonzero(y == 1)
    neg = np.flatnonzero(y == 0)
    neg = rng.choice(neg, size=min(neg.size, NEGATIVES_PER_POSITIVE * pos.size), replace=False)
    rows = np.sort(np.concatenate([pos, neg]))
    x, y = x[rows], y[rows]
    mean = x.mean(axis=0)
    scale = np.where(x.std(axis=0) > 1e-9, x.std(axis=0), 1.0)
    clf = MLPClassifier(hidden_layer_sizes=HIDDEN, alpha=1e-3, max_iter=400, random_state=0)
    clf.fit((x - mean) / scale, y)
    print(
        f"trained on {y.size} frames ({pos.size} positive), "
        f"train accuracy {clf.score((x - mean) / scale, y):.3f}"
    )
    described = (
        f"simulator seeds {TRAIN_SEEDS[0]}-{TRAIN_SEEDS[-1]}, augmentation seeds {TRAIN_AUG}; "
        f"threshold on seeds {VALID_SEEDS[0]}-{VALID_SEEDS[-1]} (augmentation seed {VALID_AUG})"
    )
    base = LearnedModel(
        mean=mean,
        scale=scale,
        weights=tuple(np.asarray(w) for w in clf.coefs_),
        biases=tuple(np.asarray(b) for b in clf.intercepts_),
        trained_on=described,
    )
    tracks, refs, ambiguous = devset(VALID_SEEDS, VALID_AUG, cache)
    signals = compute_signals(tracks)
    best = None
    for th in THRESHOLDS:
        model = LearnedModel(**{**vars(base), "threshold": th})
        ev = events_frame(learned_events(signals, model))
        s = score_events(ev, refs, tracks, "lane_change", ambiguous=ambiguous)
        med = s.median_abs_dt_matched if np.isfinite(s.median_abs_dt_matched) else 9.0
        j = s.recall + s.precision - 0.5 * med
        print(
            f"threshold {th}: recall {s.recall:.2f} precision {s.precision:.2f} "
            f"median {s.median_abs_dt:.2f} J {j:.3f}"
        )
        if best is None or j > best[0]:
            best = (j, model)
    assert best is not None
    data = best[1].to_json()
    Path(args.out).write_text(json.dumps(_round(data)) + "\n")
    print(f"threshold {best[1].threshold}; wrote {args.out}")


def _round(value: object) -> object:
    """Floats rounded to 6 significant digits, recursively (a smaller file, same decisions)."""
    if isinstance(value, float):
        return float(f"{value:.6g}")
    if isinstance(value, list):
        return [_round(v) for v in value]
    if isinstance(value, dict):
        return {k: _round(v) for k, v in value.items()}
    return value


if __name__ == "__main__":
    main()
