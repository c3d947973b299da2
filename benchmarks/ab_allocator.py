"""A/B of the CLI's malloc settings (``stylepredict._allocator``) against glibc's defaults.

Run: ``.venv/bin/python benchmarks/ab_allocator.py [--rounds 4] [--repeat 8]``. malloc's
settings hold for a whole process, so each side is a fresh child process (``STYLEPREDICT_MALLOC
=default`` for glibc's defaults), the two alternating ``--rounds`` times so that the shared
machine's drift falls on both alike. Each child writes nothing and times, best of
``--repeat``, after one untimed call each:

- the reference of the topic-selection benchmark (``bench_ingest``): decoding every message
  of the uncompressed lidar log with mcap_ros2;
- the selected ingest of that log (``ingest_file(topic="/objects", verify_crc=False)``);

and prints them with its peak resident memory. The log is written once, to a temporary
folder. Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import gc, json, resource, sys, time
from stylepredict._allocator import tune_allocator
said = tune_allocator()
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from stylepredict.ingest import ingest_file
path, repeat = sys.argv[1], int(sys.argv[2])
def reference():
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        return sum(1 for _ in reader.iter_decoded_messages(log_time_order=False))
def selected():
    return ingest_file(path, topic="/objects", verify_crc=False)
def best(f):
    f()
    times = []
    for _ in range(repeat):
        gc.collect()
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return min(times), sorted(times)[len(times) // 2]
ref, sel = best(reference), best(selected)
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"said": said, "ref": ref, "sel": sel, "rss_mb": rss}))
"""


def main(rounds: int, repeat: int) -> None:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_ingest import write_lidar_log

    with tempfile.TemporaryDirectory() as tmp:
        path = write_lidar_log(Path(tmp) / "lidar.mcap", 300, 250, 2_000_000, "")
        env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
        sides = {"glibc defaults": {**env, "STYLEPREDICT_MALLOC": "default"}, "tuned": env}
        results: dict[str, list[dict[str, object]]] = {name: [] for name in sides}
        for _ in range(rounds):
            for name, side_env in sides.items():
                out = subprocess.run(
                    [sys.executable, "-c", CHILD, str(path), str(repeat)],
                    capture_output=True,
                    text=True,
                    check=True,
                    env=side_env,
                    cwd=ROOT,
                ).stdout
                results[name].append(json.loads(out.splitlines()[-1]))
    print(
        f"selected ingest of the uncompressed lidar log, {rounds} processes each, best of {repeat}"
    )
    for name, runs in results.items():
        ref = min(float(r["ref"][0]) for r in runs)  # type: ignore[index]
        sel = min(float(r["sel"][0]) for r in runs)  # type: ignore[index]
        med = sorted(float(r["sel"][1]) for r in runs)[len(runs) // 2]  # type: ignore[index]
        rss = max(float(r["rss_mb"]) for r in runs)  # type: ignore[arg-type]
        print(
            f"  {name:15s} reference {1e3 * ref:7.1f} ms  selected best {1e3 * sel:5.1f} ms "
            f"(median {1e3 * med:5.1f})  {100 * sel / ref:4.1f} %  peak RSS {rss:.0f} MB  "
            f"[{runs[0]['said']}]"
        )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--repeat", type=int, default=8)
    args = parser.parse_args()
    main(args.rounds, args.repeat)
