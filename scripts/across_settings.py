"""Across traffic settings, over several seed pairs: which feature set carries a model fitted
on one traffic setting to another?

Usage: python scripts/across_settings.py [--out DIR] [--pairs 120:520 140:540 ...]
       [--conditions matched simulated] [--permutations 100]

For every pair (training seed S, test seed T) and condition, through the CLI a user types
(docs/MODELS.md, *Across traffic settings*): ``simulate -n 20 -l 4 -k 12 --seed S`` (the
default cell) and ``simulate -n 60 -l 5 -k 4 --seed T --duration 40`` (denser traffic on a
wider road), both with ``--speed-matched`` in the ``matched`` condition; ``ingest`` each; then
``evaluate --tracks train --test-tracks test --models lr,svm --no-references --no-mlflow`` once
per feature set (``paper``, ``events``, ``paper+events``), and with ``--kinematic`` also with
the kinematic summaries (speed and acceleration statistics) beside each set, as the pipeline's
models read them (``pipeline.run.CLASSIFIER_DEFAULTS``). Outputs are kept under ``--out`` and
reused on a second run. Prints the weighted (balanced) accuracy per pair, and per condition
and model the mean over the pairs and each feature set's paired difference to ``paper``.
The default pairs avoid the seeds the detectors were tuned and reported on (0–5, 100–105,
200–205, 300–302).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np

FEATURE_SETS = ("paper", "events", "paper+events")
MODELS = ("lr", "svm")
DEFAULT_PAIRS = ("120:520", "140:540", "160:560", "180:580", "220:620", "240:640", "260:660")


def _cli() -> list[str]:
    exe = shutil.which("stylepredict")
    if exe is None:
        raise SystemExit("stylepredict is not on PATH (activate .venv)")
    return [exe]


def _run(args: list[str], log: Path) -> None:
    with open(log, "a") as fh:
        done = subprocess.run([*_cli(), *args], stdout=fh, stderr=subprocess.STDOUT, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed (exit {done.returncode}); see {log}")


def _variants(fs: str, kinematic: bool) -> list[tuple[str, list[str]]]:
    """(file suffix, extra evaluate options) of the runs of feature set ``fs`` (``evaluate
    --kinematic`` adds the kinematic summaries to the centrality features: the events set
    alone has none to add them to)."""
    return [("", [])] + ([("_kin", ["--kinematic"])] if kinematic and fs != "events" else [])


def run_pair(
    out: Path, condition: str, train: int, test: int, permutations: int, kinematic: bool = False
) -> Path:
    """Simulate, ingest and evaluate one pair (what exists already is kept)."""
    d = out / f"{condition}-{train}-{test}"
    d.mkdir(parents=True, exist_ok=True)
    log = d / "log.txt"
    flag = ["--speed-matched"] if condition == "matched" else []
    if not (d / "test.parquet").exists():
        _run(["simulate", "-n", "20", "-l", "4", "-k", "12", "--seed", str(train), *flag,
              "-o", str(d / "train")], log)  # fmt: skip
        _run(["simulate", "-n", "60", "-l", "5", "-k", "4", "--seed", str(test), "--duration",
              "40", *flag, "-o", str(d / "test")], log)  # fmt: skip
        for part in ("train", "test"):
            logs = sorted(str(p) for p in (d / part).glob("*.mcap"))
            _run(["ingest", *logs, "-o", str(d / f"{part}.parquet")], log)
    for fs in FEATURE_SETS:
        for suffix, extra in _variants(fs, kinematic):
            if not (d / f"eval_{fs}{suffix}.json").exists():
                _run(["evaluate", "--tracks", str(d / "train.parquet"), "--labels",
                      str(d / "train"), "--test-tracks", str(d / "test.parquet"),
                      "--test-labels", str(d / "test"), "--models", ",".join(MODELS),
                      "--permutations", str(permutations), "--no-references", "--feature-set",
                      fs, *extra, "--no-mlflow", "--json", str(d / f"eval_{fs}{suffix}.json")],
                     log)  # fmt: skip
    return d


def accuracies(d: Path, kinematic: bool = False) -> dict[tuple[str, str], float]:
    """(feature set, model) → weighted accuracy [%] of one pair's evaluations (a set with
    kinematics is named ``<set>+kin``)."""
    acc = {}
    for fs in FEATURE_SETS:
        for suffix, _ in _variants(fs, kinematic):
            name = fs + ("+kin" if suffix else "")
            for row in json.loads((d / f"eval_{fs}{suffix}.json").read_text())["models"]:
                if row["model"] in MODELS:
                    acc[name, row["model"]] = 100.0 * float(row["weighted_accuracy"])
    return acc


def _mean_interval(diff: np.ndarray) -> str:
    """``; 95 % interval of the mean [lo, hi]`` over the pairs (Student's t; the pairs are
    independent draws of both settings), or nothing for a single pair."""
    if diff.size < 2:
        return ""
    from scipy import stats

    half = stats.t.ppf(0.975, diff.size - 1) * diff.std(ddof=1) / np.sqrt(diff.size)
    return f"; 95 % interval of the mean [{diff.mean() - half:+.1f}, {diff.mean() + half:+.1f}]"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path("across-settings"))
    ap.add_argument("--pairs", nargs="*", default=list(DEFAULT_PAIRS), help="TRAIN:TEST seeds")
    ap.add_argument(
        "--conditions",
        nargs="*",
        default=["matched", "simulated"],
        choices=["matched", "simulated"],
    )
    ap.add_argument("--permutations", type=int, default=100)
    ap.add_argument(
        "--kinematic",
        action="store_true",
        help="also each set with the kinematic summaries beside it (the pipeline's models)",
    )
    args = ap.parse_args()
    if not args.pairs:
        ap.error("--pairs: give at least one TRAIN:TEST pair")
    if args.permutations < 0:
        ap.error(f"--permutations must be ≥ 0, got {args.permutations}")
    pairs = []
    for p in args.pairs:
        train, _, test = p.partition(":")
        if not (train.isdigit() and test.isdigit()):
            ap.error(f"--pairs: {p!r} is not TRAIN:TEST")
        pairs.append((int(train), int(test)))
    sets = [
        fs + ("+kin" if suffix else "")
        for fs in FEATURE_SETS
        for suffix, _ in _variants(fs, args.kinematic)
    ]
    cols = [f"{fs} {m}" for fs in sets for m in MODELS]
    for condition in args.conditions:
        print(f"\n### {condition}: weighted accuracy % on the test setting (majority class: 50)\n")
        print("| pair | " + " | ".join(cols) + " |")
        print("|---|" + "---|" * len(cols))
        table = []
        for train, test in pairs:
            d = run_pair(args.out, condition, train, test, args.permutations, args.kinematic)
            acc = accuracies(d, args.kinematic)
            table.append(acc)
            cells = [f"{acc[fs, m]:.1f}" for fs in sets for m in MODELS]
            print(f"| {train}→{test} | " + " | ".join(cells) + " |")
        means = [np.mean([a[fs, m] for a in table]) for fs in sets for m in MODELS]
        print("| mean | " + " | ".join(f"{v:.1f}" for v in means) + " |")
        for fs in sets:
            base = "paper+kin" if fs.endswith("+kin") else "paper"
            if fs == base:
                continue
            for m in MODELS:
                diff = np.array([a[fs, m] - a[base, m] for a in table])
                print(
                    f"- {fs} − {base}, {m}: mean {diff.mean():+.1f} points, "
                    f"higher in {(diff > 0).sum()} of {diff.size} pairs "
                    f"(range {diff.min():+.1f} … {diff.max():+.1f}){_mean_interval(diff)}"
                )


if __name__ == "__main__":
    main()
