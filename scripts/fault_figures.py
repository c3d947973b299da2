"""Figures of docs/RELIABILITY.md: cases tried, clean outcomes, silently wrong, per fault class.

Run from the repository root (every input is generated in a temporary folder):

    PYTHONPATH=.:tests python scripts/fault_figures.py [--flips 100] [--stamps 100] [--only stamps]

Each case ends in exactly one outcome: ``clean`` (refused with one line / exit 2, or the bad
part dropped with a warning, the rest correct), ``harmless`` (the fault changed nothing beyond
the noise allowance), or ``silently-wrong`` (exit 0 with wrong data, a traceback, a hang, or
the payload ran). The kill/signal class is measured by ``tests/reliability/test_processes.py``.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
import os
import tempfile
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np
import polars as pl
from reliability import faults
from reliability.helpers import road_tracks, tracks_csv

from stylepredict.cli import main
from stylepredict.errors import StylePredictError

Row = tuple[str, int, Counter[str]]


def _cli(*args: object) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main([str(a) for a in args])
        except Exception as exc:  # a traceback is a failure of the clean-error rule
            return 99, f"Traceback: {type(exc).__name__}"
    return code, err.getvalue()


def _one_line(code: int, err: str) -> bool:
    lines = [line for line in err.splitlines() if line.startswith("error: ")]
    return code == 2 and len(lines) == 1 and "Traceback" not in err


def outputs_over_inputs(tmp: Path) -> Row:
    from stylepredict.ingest.writer import write_tracks_mcap
    from stylepredict.tracks import write_tracks

    counts: Counter[str] = Counter()
    makers: list[Callable[[Path], tuple[Path, str]]] = [
        lambda d: (write_tracks_mcap(road_tracks(), d / "a.mcap"), "ingest"),
        lambda d: (tracks_csv(d / "a.csv"), "ingest"),
        lambda d: (write_tracks(road_tracks(), d / "a.parquet"), "features"),
        lambda d: (write_tracks(road_tracks(), d / "a.parquet"), "centrality"),
    ]
    for k, make in enumerate(makers):
        for alias in ("same", "symlink", "hardlink", "dotdot"):
            d = tmp / f"o{k}{alias}"
            (d / "sub").mkdir(parents=True)
            src, cmd = make(d)
            before = src.read_bytes()
            out = {
                "same": src,
                "symlink": d / "sub" / "link",
                "hardlink": d / "sub" / "hard",
                "dotdot": d / "sub" / ".." / src.name,
            }[alias]
            if alias == "symlink":
                out.symlink_to(src)
            elif alias == "hardlink":
                os.link(src, out)
            extra = ["-q"] if cmd == "features" else []
            code, err = _cli(cmd, src, "-o", out, *extra)
            ok = _one_line(code, err) and src.read_bytes() == before
            counts["clean" if ok else "silently-wrong"] += 1
    return "output resolving to an input", sum(counts.values()), counts


def os_errors(tmp: Path) -> Row:
    from stylepredict.tracks import write_tracks

    counts: Counter[str] = Counter()
    src = write_tracks(road_tracks(), tmp / "os.parquet")
    csv = tracks_csv(tmp / "os.csv")
    (tmp / "plain").write_text("x")
    (tmp / "folder.parquet").mkdir()
    outs = [
        tmp / ("n" * 300 + ".parquet"),
        tmp / "plain" / "o.parquet",
        tmp / "folder.parquet",
        Path("/proc/self/o.parquet"),
    ]
    for cmd in ("ingest", "features", "centrality"):
        for out in outs:
            extra = ["-q"] if cmd == "features" else []
            code, err = _cli(cmd, csv if cmd == "ingest" else src, "-o", out, *extra)
            partial = list(tmp.rglob("*.partial"))
            counts["clean" if _one_line(code, err) and not partial else "silently-wrong"] += 1
    return "unwritable / bad output path", sum(counts.values()), counts


def model_payloads(tmp: Path) -> Row:
    import torch
    from reliability.test_model_payloads import SKOPS_PAYLOADS, _blobs, _Evil, _skops_with_node

    from stylepredict.models import load_model, save_model
    from stylepredict.models.mlp import MLPClassifier
    from stylepredict.nav.policy import (
        WEIGHTS_FILE,
        NavPolicy,
        PolicySpec,
        build_q_policy,
        load_policy,
    )

    counts: Counter[str] = Counter()
    cases: list[tuple[Path, Callable[[], object]]] = []
    for name, node in SKOPS_PAYLOADS.items():
        marker = tmp / f"ran-{name}"
        folder = _skops_with_node(tmp / f"skops-{name}", node(marker))
        cases.append((marker, functools.partial(load_model, folder)))
    X, y = _blobs()
    for i, payload in enumerate(("dict", "bare")):
        marker = tmp / f"ran-torch-{i}"
        evil = {"w": _Evil(marker)} if payload == "dict" else _Evil(marker)
        model = MLPClassifier(epochs=1, min_updates=0).fit(X.astype(np.float32), y)
        folder = save_model(model, tmp / f"mlp{i}")
        torch.save(evil, folder / "weights.pt")
        cases.append((marker, functools.partial(load_model, folder)))
        spec = PolicySpec(policy="mlp", observed_vehicles=5, hidden=8)
        pol = NavPolicy(spec, build_q_policy(spec)).save(tmp / f"policy{i}")
        torch.save(evil, pol / WEIGHTS_FILE)
        cases.append((marker, functools.partial(load_policy, pol)))
    for marker, load in cases:
        try:
            load()
            refused = False
        except StylePredictError:
            refused = True
        counts["clean" if refused and not marker.exists() else "silently-wrong"] += 1
    return "malicious model / policy files", len(cases), counts


def bit_flips(tmp: Path, runs: int, bits: range, label: str) -> list[Row]:
    rows = []
    for name, writer in (
        ("ROS 1 bag", faults.write_ros1_bag),
        ("ROS 2 sqlite3 bag", faults.write_sqlite3_bag),
        ("MCAP without CRCs", faults.write_mcap_without_crc),
    ):
        folder = tmp / f"flip-{label.replace('/', '-').replace(' ', '_')}-{writer.__name__}"
        folder.mkdir()
        raw = faults.campaign(writer, folder, runs, seed=7, bits=bits)
        counts = Counter({k: v for k, v in raw.items() if ":" not in k})
        counts["clean"] = counts.pop("caught", 0) + counts.pop("clean-error", 0)
        rows.append((f"one bit flipped ({label}), {name}", runs, counts))
    return rows


def flips_without_checks(tmp: Path, runs: int) -> Row:
    from reliability.test_plausibility import CHECKS_OFF

    from stylepredict.tracks.plausibility import using_limits

    folder = tmp / "flip-control"
    folder.mkdir()
    with using_limits(CHECKS_OFF):
        raw = faults.campaign(faults.write_ros1_bag, folder, runs, seed=7)
    counts = Counter({k: v for k, v in raw.items() if ":" not in k})
    counts["clean"] = counts.pop("caught", 0) + counts.pop("clean-error", 0)
    return "control: same flips, ROS 1, checks off", runs, counts


def timestamp_faults(tmp: Path, runs: int) -> list[Row]:
    """Header stamps and log times flipped or swapped (``faults.stamp_campaign``)."""
    rows = []
    for fmt, name in (
        ("ros1", "ROS 1 bag"),
        ("sqlite3", "ROS 2 sqlite3 bag"),
        ("mcap", "MCAP without CRCs"),
    ):
        folder = tmp / f"stamps-{fmt}"
        folder.mkdir()
        raw = faults.stamp_campaign(fmt, folder, runs, seed=7)
        counts = Counter({k: v for k, v in raw.items() if ":" not in k})
        counts["clean"] = counts.pop("caught", 0) + counts.pop("clean-error", 0)
        rows.append((f"timestamp flipped or swapped (header, log time), {name}", runs, counts))
    return rows


def absurd_csv(tmp: Path) -> Row:
    rng = np.random.default_rng(5)
    base = road_tracks(n_frames=100).select("episode_id", "agent_id", "t", "x", "y", "vx", "vy")
    counts: Counter[str] = Counter()
    injections = [
        ("x", 1e308), ("x", -1e300), ("y", 8.7e21), ("vx", 7.7e39), ("vy", -1.1e11),
        ("x", 5000.0), ("y", 30.0), ("vx", -25.0), ("agent_id", None),
    ]  # fmt: skip
    n = 0
    for col, value in injections:
        for _rep in range(4):
            n += 1
            row = int(rng.integers(base.height))
            bad = base.with_columns(
                pl.when(pl.int_range(pl.len()) == row)
                .then(pl.lit(value, dtype=base.schema[col]))
                .otherwise(pl.col(col))
                .alias(col)
            )
            src = tmp / f"absurd{n}.csv"
            bad.write_csv(src)
            out = tmp / f"absurd{n}.parquet"
            code, err = _cli("features", src, "-o", out, "-q")
            if code == 0:
                feats = pl.read_parquet(out)
                ok = feats["agent_id"].null_count() == 0 and "implausible" in err
                counts["clean" if ok else "silently-wrong"] += 1
            else:
                counts["clean" if _one_line(code, err) else "silently-wrong"] += 1
    for unit, scale in (("ms", 1e3), ("us", 1e6), ("ns", 1e9)):
        n += 1
        src = tmp / f"time_{unit}.csv"
        base.with_columns((pl.col("t") * scale).cast(pl.Int64)).write_csv(src)
        code, err = _cli("features", src, "-o", tmp / f"t_{unit}.parquet", "-q")
        counts["clean" if _one_line(code, err) and "looks like" in err else "silently-wrong"] += 1
    return "absurd CSV values, null ids, time units", n, counts


def truncated_mcap(tmp: Path) -> Row:
    from stylepredict.ingest import TruncatedLogError, ingest_file
    from stylepredict.ingest.writer import write_tracks_mcap

    full = write_tracks_mcap(road_tracks(n_frames=200), tmp / "full.mcap").read_bytes()
    reference = ingest_file(tmp / "full.mcap").tracks
    counts: Counter[str] = Counter()
    cuts = np.linspace(9, len(full) - 2, 80).astype(int)
    for cut in cuts:
        path = tmp / "cut.mcap"
        path.write_bytes(full[:cut])
        try:
            got = ingest_file(path).tracks
            counts["harmless" if got.equals(reference) else "silently-wrong"] += 1
        except TruncatedLogError:
            counts["clean"] += 1
        except StylePredictError:
            counts["other-error"] += 1
    return "truncated MCAP (80 cut points)", len(cuts), counts


def fifo_and_traversal(tmp: Path) -> Row:
    import shutil

    from reliability.test_inputs import _point_metadata_at

    counts: Counter[str] = Counter()
    for name, argv in (("a.mcap", ["ingest"]), ("b.mcap", ["inspect"]), ("c.csv", ["features"])):
        fifo = tmp / name
        os.mkfifo(fifo)
        args = [*argv, fifo] + ([] if argv == ["inspect"] else ["-o", tmp / f"{name}.parquet"])
        code, err = _cli(*args)
        counts["clean" if _one_line(code, err) and "FIFO" in err else "silently-wrong"] += 1
    for how in ("dotdot", "absolute", "symlink"):
        folder = faults.write_sqlite3_bag(tmp / f"bag-{how}", faults.road_scene(n_frames=5))
        (db3,) = folder.glob("*.db3")
        outside = tmp / f"outside-{how}.db3"
        shutil.move(db3, outside)
        if how == "symlink":
            (folder / "in.db3").symlink_to(outside)
        target = {"dotdot": f"../{outside.name}", "absolute": str(outside), "symlink": "in.db3"}
        _point_metadata_at(folder, target[how])
        code, err = _cli("inspect", folder)
        counts["clean" if _one_line(code, err) and "outside" in err else "silently-wrong"] += 1
    return "FIFO inputs, bag paths outside the folder", 6, counts


def racing_claims(tmp: Path) -> Row:
    import subprocess
    import sys
    import time

    from reliability.test_claims import RACER

    n_keys, n_workers = 400, 4
    start = time.time() + 2.0
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", RACER, str(tmp), f"w{i}", str(n_keys), str(start)],
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        for i in range(n_workers)
    ]
    taken: Counter[int] = Counter()
    for p in procs:
        out, _ = p.communicate(timeout=300)
        taken.update(int(k) for k in out.strip().split(",") if k)
    counts: Counter[str] = Counter()
    for k in range(n_keys):
        counts["clean" if taken[k] == 1 else "silently-wrong"] += 1
    return f"one log, {n_workers} racing workers (claims)", n_keys, counts


def main_() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--flips", type=int, default=100, help="flips per format and bit range")
    parser.add_argument("--stamps", type=int, default=100, help="timestamp faults per format")
    parser.add_argument(
        "--only", default="", help="comma-separated step names to run (default: every step)"
    )
    args = parser.parse_args()
    rows: list[Row] = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        named: dict[str, Callable[[Path], list[Row] | Row]] = {
            "outputs": outputs_over_inputs,
            "os-errors": os_errors,
            "models": model_payloads,
            "flips": lambda t: bit_flips(t, args.flips, range(52, 64), "exponent/sign bits"),
            "flips-any": lambda t: bit_flips(t, args.flips, range(64), "any bit"),
            "flips-control": lambda t: flips_without_checks(t, args.flips),
            "stamps": lambda t: timestamp_faults(t, args.stamps),
            "csv": absurd_csv,
            "truncated": truncated_mcap,
            "fifo": fifo_and_traversal,
            "claims": racing_claims,
        }
        only = [n for n in args.only.split(",") if n]
        unknown = sorted(set(only) - set(named))
        if unknown:
            parser.error(f"unknown step(s) {unknown}; known: {', '.join(named)}")
        steps = [step for n, step in named.items() if not only or n in only]
        for k, step in enumerate(steps):
            sub = tmp / f"s{k}"
            sub.mkdir()
            out = step(sub)
            rows += out if isinstance(out, list) else [out]
    print("| fault class | cases | clean | harmless | silently wrong |")
    print("|---|---:|---:|---:|---:|")
    for name, n, c in rows:
        other = f" (+{c['other-error']} other one-line error)" if c.get("other-error") else ""
        print(
            f"| {name} | {n} | {c.get('clean', 0)}{other} | {c.get('harmless', 0)} | "
            f"{c.get('silently-wrong', 0)} |"
        )


if __name__ == "__main__":
    main_()
