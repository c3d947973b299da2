"""The live lateral-shift cue on the NGSIM arterial development set (docs/LIVE.md, Measured).

Replays ``../shared/data/ngsim_arterial/tracks.csv`` frame by frame through a live session
with the lateral-shift detector and scores its events against ``lane_changes.csv``: recall of
the confirmed lane changes within ±1 s of the boundary crossing (beside a random frame of the
same track), and the share of events within ±1.5 s of any listed lane change.

Run: ``.venv/bin/python scripts/live_cue_ngsim.py [DATA_DIR]``.
"""

from __future__ import annotations

import sys

import numpy as np
import polars as pl

from stylepredict.live import Session
from stylepredict.live.detectors import LateralShift
from stylepredict.live.replay import tracks_frames
from stylepredict.tracks import read_tracks

D = (sys.argv[1] if len(sys.argv) > 1 else "/work/shared/data/ngsim_arterial").rstrip("/") + "/"
tracks, _ = read_tracks(D + "tracks.csv")
lc = pl.read_csv(D + "lane_changes.csv", schema_overrides={"agent_id": pl.String})
conf = lc.filter(pl.col("confirmed"))
s = Session(detectors=[LateralShift()])
ev: dict[tuple[str, str], list[float]] = {}
for f in tracks_frames(tracks):
    for b in s.push(f):
        for e in b.events:
            ev.setdefault((f.episode_id, e.agent_id), []).append(e.t)
n_ev = sum(len(v) for v in ev.values())


def hit(rows):
    return [
        any(abs(t - r["t_cross"]) <= 1.0 for t in ev.get((r["episode_id"], r["agent_id"]), []))
        for r in rows
    ]


rows = list(conf.iter_rows(named=True))
allrows = list(lc.iter_rows(named=True))
# chance: a random frame of the agent's own track
rng = np.random.default_rng(0)
span = {k: (g["t"].min(), g["t"].max()) for k, g in tracks.group_by(["episode_id", "agent_id"])}
ch = []
for r in rows:
    lo, hi = span[(r["episode_id"], r["agent_id"])]
    ch.append(np.mean(np.abs(rng.uniform(lo, hi, 10000) - r["t_cross"]) <= 1.0))
# precision: events within 1.5 s of any listed lane change (confirmed or not)
lcs = {}
for r in allrows:
    lcs.setdefault((r["episode_id"], r["agent_id"]), []).append(r["t_cross"])
prec = sum(any(abs(t - c) <= 1.5 for c in lcs.get(k, [])) for k, v in ev.items() for t in v)
recall = np.mean(hit(rows))
print(
    f"confirmed lane changes {len(rows)}: detected within ±1 s {sum(hit(rows))} "
    f"({100 * recall:.0f} %), random frame {100 * np.mean(ch):.0f} %"
)
print(
    f"all listed {len(allrows)}: within ±1 s {100 * np.mean(hit(allrows)):.0f} %; events "
    f"{n_ev}, within ±1.5 s of a listed lane change {prec} ({100 * prec / max(n_ev, 1):.0f} %)"
)
