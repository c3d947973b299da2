"""Table II alone at a preset's sizes: simulate its settings, ingest, run the engine, TDE.

Usage: python scripts/table_ii.py --preset full [--seed 0] -o OUT

The same simulation, engine and builder as ``stylepredict tables`` (``pipeline.sim_study.
simulate_data`` on the preset's local workers, then ``report.builders.table_ii`` with the same
seed), without the speed-matched cell, the detectors and Tables I, III–V, which take most of a
full run. Writes ``OUT/table_ii.csv`` and ``OUT/table_ii.md`` (the simulated logs go under
``OUT/sim``) and prints the wall time of each stage. docs/REPORT.md's full-preset Table II with
the paired noise columns was regenerated with it.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from stylepredict.pipeline.sim_study import simulate_data
from stylepredict.report.builders import table_ii, table_ii_note
from stylepredict.report.presets import get_preset
from stylepredict.report.render import table_markdown


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("-o", "--out", type=Path, required=True)
    args = ap.parse_args()
    preset = replace(get_preset(args.preset), speed_matched_episodes=0, nav=None)
    start = time.perf_counter()
    data = simulate_data(args.out, preset, args.seed, progress=print)
    print({k: round(v, 1) for k, v in data.seconds.items()}, flush=True)
    built = time.perf_counter()
    table = table_ii(data, preset, args.seed)
    print(f"table II: {time.perf_counter() - built:.1f} s", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    table.write_csv(args.out / "table_ii.csv")
    (args.out / "table_ii.md").write_text(table_markdown("table_ii", table, table_ii_note(preset)))
    print(f"total {time.perf_counter() - start:.1f} s; wrote {args.out / 'table_ii.md'}")


if __name__ == "__main__":
    main()
