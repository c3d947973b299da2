"""Robustness probe of `stylepredict detect`: the real dev set, written as a user might.

Usage: python scripts/input_probe.py [--list] [VARIANT_SUBSTRING ...]

Each variant (rotated, translated to UTM-like offsets, columns reordered or renamed, ids as big
integers or zero-padded, clocks offset, 25 Hz, rows shuffled, CRLF, BOM, a NaN row, repeated
rows, a lone vehicle, ...) is written as a file, run through the installed ``stylepredict
detect`` (default detector and ``--detector kinematic``), and its events compared with those
of the unmodified file (matched per episode, agent and style within 1 s). Inputs go to
``$STYLEPREDICT_PROBE_DIR/in`` (default ``/tmp/stylepredict-probe``), events to ``out/``, the
summary to ``report.txt`` (``report_partial.txt`` for a subset). The data file is
``$STYLEPREDICT_PROBE_DATA`` (default ``../shared/data/ngsim_arterial/tracks.csv`` beside
the repository). About 8 minutes on 2 cores. Results: docs/DETECTION.md, *Inputs as a user
writes them*.
"""

from __future__ import annotations

import argparse
import gzip
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

ROOT = Path(__file__).resolve().parents[1]
SRC = Path(
    os.environ.get(
        "STYLEPREDICT_PROBE_DATA", ROOT.parent / "shared" / "data" / "ngsim_arterial" / "tracks.csv"
    )
)
CLI = str(Path(sys.executable).parent / "stylepredict")
D = Path(os.environ.get("STYLEPREDICT_PROBE_DIR", "/tmp/stylepredict-probe"))
IN, OUT = D / "in", D / "out"
IN.mkdir(parents=True, exist_ok=True)
OUT.mkdir(parents=True, exist_ok=True)
DETECTORS = ["default", "kinematic"]
TOL = 1.0  # [s] matching window for "same event"

Builder = Callable[[], Path]  # writes a variant's input file, returns its path
Mapper = Callable[[pl.DataFrame], pl.DataFrame]  # variant events -> base frame
Key = tuple[Any, ...]  # (episode_id, agent_id, style)

base = pl.read_csv(SRC)
EPS = base.get_column("episode_id").unique(maintain_order=True).to_list()


def wcsv(df: pl.DataFrame, name: str) -> Path:
    p = IN / name
    df.write_csv(p)
    return p


# ---------------------------------------------------------------- variants
# each: name -> (path builder, extra CLI args, event mapper (var events -> base frame))
def ident(e: pl.DataFrame) -> pl.DataFrame:
    return e


def rotated(deg: float, dx: float = 0.0, dy: float = 0.0) -> Builder:
    def build() -> Path:
        a = math.radians(deg)
        c, s = math.cos(a), math.sin(a)
        df = base.with_columns(
            (c * pl.col("x") - s * pl.col("y") + dx).alias("x"),
            (s * pl.col("x") + c * pl.col("y") + dy).alias("y"),
            (c * pl.col("vx") - s * pl.col("vy")).alias("vx"),
            (s * pl.col("vx") + c * pl.col("vy")).alias("vy"),
        )
        return wcsv(df, f"rot{deg:g}_{dx:g}_{dy:g}.csv")

    return build


def b_reorder() -> Path:
    return wcsv(
        base.select("x", "agent_id", "vy", "t", "y", "episode_id", "vx", "frame"), "reorder.csv"
    )


def b_extra(lane: bool) -> Builder:
    def build() -> Path:
        df = base.with_columns(
            pl.arctan2("vy", "vx").alias("heading"),
            pl.lit(4.5).alias("length"),
            pl.lit(1.8).alias("width"),
            pl.lit("Car").alias("agent_type"),
            pl.lit("foo").alias("comment"),
        )
        if lane:
            df = df.with_columns(pl.lit(1).alias("lane_id"))
        return wcsv(df, f"extra_lane{int(lane)}.csv")

    return build


def b_case() -> Path:
    m = {
        "episode_id": "Episode_ID",
        "frame": "Frame",
        "t": "T",
        "agent_id": "Agent_ID",
        "x": "X",
        "y": "Y",
        "vx": "VX",
        "vy": "VY",
    }
    return wcsv(base.rename(m), "case.csv")


def b_alias() -> Path:
    m = {"episode_id": "scene", "frame": "frame_id", "t": "timestamp", "agent_id": "track_id"}
    return wcsv(base.rename(m), "alias.csv")


def b_alias2() -> Path:
    m = {
        "episode_id": "recording_id",
        "t": "time",
        "agent_id": "vehicle_id",
        "x": "local_x",
        "y": "local_y",
        "vx": "xVelocity",
        "vy": "yVelocity",
    }
    return wcsv(base.rename(m), "alias2.csv")


def b_novel() -> Path:
    return wcsv(base.drop("vx", "vy"), "novel.csv")


def b_emptyvel() -> Path:
    return wcsv(
        base.with_columns(
            pl.lit(None, pl.Float64).alias("vx"), pl.lit(None, pl.Float64).alias("vy")
        ),
        "emptyvel.csv",
    )


def b_frameonly() -> Path:
    return wcsv(base.drop("t"), "frameonly.csv")


def b_tonly() -> Path:
    return wcsv(base.drop("frame"), "tonly.csv")


def b_ids(kind: str) -> Builder:
    def build() -> Path:
        a = pl.col("agent_id")
        expr = {
            "big": (a + 10**15).cast(pl.String),
            "zeros": a.cast(pl.String).str.zfill(7),
            "huge": (pl.lit("9") + a.cast(pl.String).str.zfill(19)),
            "float": a.cast(pl.Float64).cast(pl.String).str.replace(r"^(\d+)$", "$1.0"),
        }[kind]
        return wcsv(base.with_columns(expr.alias("agent_id")), f"ids_{kind}.csv")

    return build


def map_ids(kind: str) -> Mapper:
    def m(e: pl.DataFrame) -> pl.DataFrame:
        a = pl.col("agent_id")
        f: Callable[[pl.Expr], pl.Expr] = {
            "big": lambda c: (c.cast(pl.Int64) - 10**15).cast(pl.String),
            "zeros": lambda c: c.str.strip_chars_start("0"),
            "huge": lambda c: c.str.slice(1).str.strip_chars_start("0"),
            "float": lambda c: c.cast(pl.Float64).cast(pl.Int64).cast(pl.String),
        }[kind]
        return e.with_columns(
            f(a).alias("agent_id"),
            pl.when(pl.col("other_agent_id").is_null())
            .then(None)
            .otherwise(f(pl.col("other_agent_id")))
            .alias("other_agent_id"),
        )

    return m


def offsets(kind: str) -> dict[str, float]:
    return {
        ep: {
            "1000": 1000.0,
            "perep": 1000.0 + 37.37 * i,
            "epoch": 1.7e9 + 100.0 * i,
            "frac": 1234.567,
        }[kind]
        for i, ep in enumerate(EPS)
    }


def b_toff(kind: str, shift_frame: bool) -> Builder:
    def build() -> Path:
        off = offsets(kind)
        df = base.with_columns((pl.col("t") + pl.col("episode_id").replace_strict(off)).alias("t"))
        if shift_frame:
            df = df.with_columns(
                (
                    pl.col("frame")
                    + (pl.col("episode_id").replace_strict(off) * 10).round().cast(pl.Int64)
                ).alias("frame")
            )
        return wcsv(df, f"toff_{kind}_{int(shift_frame)}.csv")

    return build


def map_toff(kind: str) -> Mapper:
    off = offsets(kind)
    return lambda e: e.with_columns(pl.col("t") - pl.col("episode_id").replace_strict(off))


def b_shuffle() -> Path:
    return wcsv(base.sample(fraction=1.0, shuffle=True, seed=1), "shuffle.csv")


def b_text(kind: str) -> Builder:
    def build() -> Path:
        txt = SRC.read_text()
        p = IN / f"{kind}.csv"
        if kind == "crlf":
            p.write_bytes(txt.replace("\n", "\r\n").encode())
        elif kind == "bom":
            p.write_bytes(b"\xef\xbb\xbf" + txt.encode())
        elif kind == "semicolon":
            p.write_text(txt.replace(",", ";"))
        elif kind == "gz":
            p = IN / "gz.csv.gz"
            p.write_bytes(gzip.compress(txt.encode()))
        elif kind == "quoted":
            base.write_csv(p, quote_style="always")
        elif kind == "trailing_blank":
            p.write_text(txt + "\n\n")
        return p

    return build


# concatenation into one long recording
def _concat_plan() -> tuple[dict[str, float], dict[str, int]]:
    cols = base.group_by("episode_id").agg(pl.col("t").max()).to_dict(as_series=False)
    dur: dict[str, float] = dict(zip(cols["episode_id"], cols["t"], strict=False))
    off: dict[str, float]
    off, cur = {}, 0.0
    for ep in EPS:
        off[ep] = cur
        cur = round(cur + dur[ep] + 5.0, 1)
    idx = {ep: i + 1 for i, ep in enumerate(EPS)}
    return off, idx


def b_concat() -> Path:
    off, idx = _concat_plan()
    df = base.with_columns(
        (pl.col("t") + pl.col("episode_id").replace_strict(off)).alias("t"),
        (pl.col("episode_id").replace_strict(idx) * 100000 + pl.col("agent_id")).alias("agent_id"),
    ).with_columns(
        (pl.col("t") * 10).round().cast(pl.Int64).alias("frame"),
        pl.lit("long_recording").alias("episode_id"),
    )
    return wcsv(df, "concat.csv")


def map_concat(e: pl.DataFrame) -> pl.DataFrame:
    off, idx = _concat_plan()
    inv = {v: k for k, v in idx.items()}
    ep = (pl.col("agent_id").cast(pl.Int64) // 100000).replace_strict(inv, return_dtype=pl.String)
    e = e.with_columns(ep.alias("episode_id"))
    return e.with_columns(
        (pl.col("t") - pl.col("episode_id").replace_strict(off)).alias("t"),
        (pl.col("agent_id").cast(pl.Int64) % 100000).cast(pl.String).alias("agent_id"),
        pl.when(pl.col("other_agent_id").is_null())
        .then(None)
        .otherwise((pl.col("other_agent_id").cast(pl.Int64) % 100000).cast(pl.String))
        .alias("other_agent_id"),
    )


def b_concat_sep(dx: float = 10000.0) -> Path:
    off, idx = _concat_plan()
    df = base.with_columns(
        (pl.col("t") + pl.col("episode_id").replace_strict(off)).alias("t"),
        (pl.col("x") + pl.col("episode_id").replace_strict(idx) * dx).alias("x"),
        (pl.col("episode_id").replace_strict(idx) * 100000 + pl.col("agent_id")).alias("agent_id"),
    ).with_columns(
        (pl.col("t") * 10).round().cast(pl.Int64).alias("frame"),
        pl.lit("long_recording").alias("episode_id"),
    )
    return wcsv(df, "concat_sep.csv")


def b_repeat3() -> Path:
    dur = dict(base.group_by("episode_id").agg(pl.col("t").max()).iter_rows())
    parts: list[pl.DataFrame] = []
    for k in range(3):
        parts.append(
            base.with_columns(
                (pl.col("t") + k * (pl.col("episode_id").replace_strict(dur) + 5.0).round(1)).alias(
                    "t"
                ),
                (pl.col("agent_id") + k * 100000).alias("agent_id"),
            )
        )
    df = pl.concat(parts).with_columns((pl.col("t") * 10).round().cast(pl.Int64).alias("frame"))
    return wcsv(df, "repeat3.csv")


def map_repeat3(e: pl.DataFrame) -> pl.DataFrame:
    dur = dict(base.group_by("episode_id").agg(pl.col("t").max()).iter_rows())
    k = pl.col("agent_id").cast(pl.Int64) // 100000
    return e.with_columns(
        (pl.col("t") - k * (pl.col("episode_id").replace_strict(dur) + 5.0).round(1)).alias("t"),
        (pl.col("agent_id").cast(pl.Int64) % 100000).cast(pl.String).alias("agent_id"),
        (pl.col("other_agent_id").cast(pl.Int64) % 100000).cast(pl.String).alias("other_agent_id"),
    )


def b_sub() -> Path:
    return wcsv(
        base.filter(pl.col("episode_id").str.starts_with("USA_Lanker-2")), "sub_lanker2.csv"
    )


def b_mirror() -> Path:
    return wcsv(base.with_columns(-pl.col("y"), -pl.col("vy")), "mirror_y.csv")


def map_mirror(e: pl.DataFrame) -> pl.DataFrame:
    return e.with_columns(pl.col("direction").replace({"left": "right", "right": "left"}))


def b_tms() -> Path:
    return wcsv(base.with_columns(pl.col("t") * 1000), "t_ms.csv")


def map_tms(e: pl.DataFrame) -> pl.DataFrame:
    return e.with_columns(pl.col("t") / 1000)


def b_nanrow() -> Path:
    df = (
        base.with_row_index()
        .with_columns(pl.when(pl.col("index") == 5000).then(None).otherwise(pl.col("x")).alias("x"))
        .drop("index")
    )
    return wcsv(df, "nan_row.csv")


def b_dups() -> Path:
    return wcsv(pl.concat([base, base.head(2000)]), "dup_rows.csv")


def b_jitter() -> Path:
    rng = np.random.default_rng(0)
    return wcsv(
        base.with_columns(pl.col("t") + rng.normal(0, 0.003, base.height)).drop("frame"),
        "jitter.csv",
    )


def b_lonely() -> Path:
    one = base.filter(
        (pl.col("episode_id") == EPS[0]) & (pl.col("agent_id") == base["agent_id"][0])
    )
    return wcsv(
        pl.concat([base, one.with_columns(pl.lit("lonely_ep").alias("episode_id"))]),
        "lonely_ep.csv",
    )


def b_onerow() -> Path:
    one = base.head(1).with_columns(pl.lit(999999, pl.Int64).alias("agent_id"))
    return wcsv(pl.concat([base, one]), "one_row_agent.csv")


def b_25hz(with_frame: bool) -> Builder:
    def build() -> Path:
        parts: list[pl.DataFrame] = []
        for (ep, ag), g in base.sort("t").group_by(["episode_id", "agent_id"], maintain_order=True):
            t = g["t"].to_numpy()
            k = np.arange(math.ceil(t[0] * 25 - 1e-6), math.floor(t[-1] * 25 + 1e-6) + 1)
            tn = k / 25.0
            d: dict[str, Any] = {
                "episode_id": [ep] * len(k),
                "frame": k,
                "t": tn,
                "agent_id": [ag] * len(k),
            }
            for c in ("x", "y", "vx", "vy"):
                d[c] = np.interp(tn, t, g[c].to_numpy())
            parts.append(pl.DataFrame(d))
        df = pl.concat(parts)
        if not with_frame:
            df = df.drop("frame")
        return wcsv(df, f"hz25_{int(with_frame)}.csv")

    return build


def b_parquet() -> Path:
    p = IN / "copy.parquet"
    pl.read_csv(SRC).write_parquet(p)
    return p


def b_parquet_noframe() -> Path:
    p = IN / "copy_noframe.parquet"
    pl.read_csv(SRC).drop("frame").write_parquet(p)
    return p


def b_subset_agents_str() -> Path:
    # agent ids as strings like "veh_12"
    return wcsv(
        base.with_columns(("veh_" + pl.col("agent_id").cast(pl.String)).alias("agent_id")),
        "ids_prefix.csv",
    )


def b_base() -> Path:
    return SRC


VARIANTS: dict[str, tuple[Builder, list[str], Mapper]] = {
    "baseline_rerun": (b_base, [], ident),
    "rot37": (rotated(37), [], ident),
    "rot90": (rotated(90), [], ident),
    "rot180": (rotated(180), [], ident),
    "rot-117": (rotated(-117), [], ident),
    "trans+5e5": (rotated(0, 5e5, 5e5), [], ident),
    "trans-3e6": (rotated(0, -3e6, -3e6), [], ident),
    "utm_rot37+(5e5,4.2e6)": (rotated(37, 5e5, 4.2e6), [], ident),
    "utm_rot-117+(-3e6,5e5)": (rotated(-117, -3e6, 5e5), [], ident),
    "reorder": (b_reorder, [], ident),
    "extra_cols": (b_extra(False), [], ident),
    "extra_cols+lane_id=1": (b_extra(True), [], ident),
    "case_names": (b_case, [], ident),
    "alias_scene/track_id/timestamp/frame_id": (b_alias, [], ident),
    "alias_recording_id/vehicle_id/time/local_x/xVelocity": (b_alias2, [], ident),
    "no_vx_vy": (b_novel, [], ident),
    "empty_vx_vy": (b_emptyvel, [], ident),
    "frame_only": (b_frameonly, [], ident),
    "t_only": (b_tonly, [], ident),
    "ids_big_int": (b_ids("big"), [], map_ids("big")),
    "ids_leading_zeros": (b_ids("zeros"), [], map_ids("zeros")),
    "ids_float": (b_ids("float"), [], map_ids("float")),
    "ids_huge_20digit": (b_ids("huge"), [], map_ids("huge")),
    "ids_prefixed_str": (
        b_subset_agents_str,
        [],
        lambda e: e.with_columns(
            pl.col("agent_id").str.strip_prefix("veh_"),
            pl.col("other_agent_id").str.strip_prefix("veh_"),
        ),
    ),
    "t+1000 (frame kept)": (b_toff("1000", False), [], map_toff("1000")),
    "t+1000 & frame+10000": (b_toff("1000", True), [], map_toff("1000")),
    "t+1000+37.37*i per ep": (b_toff("perep", False), [], map_toff("perep")),
    "t+1234.567 (off-grid)": (b_toff("frac", False), [], map_toff("frac")),
    "t unix epoch 1.7e9": (b_toff("epoch", False), [], map_toff("epoch")),
    "shuffled rows": (b_shuffle, [], ident),
    "mirrored y (y down)": (b_mirror, [], map_mirror),
    "t in ms (no frame col)": (
        lambda: wcsv(base.with_columns(pl.col("t") * 1000).drop("frame"), "t_ms.csv"),
        [],
        map_tms,
    ),
    "one row with empty x": (b_nanrow, [], ident),
    "one row with empty x, --drop-invalid": (b_nanrow, ["--drop-invalid"], ident),
    "2000 duplicated rows": (b_dups, [], ident),
    "t jitter sd 3 ms": (b_jitter, [], ident),
    "extra episode with 1 agent": (b_lonely, [], ident),
    "extra agent with 1 row": (b_onerow, [], ident),
    "CRLF": (b_text("crlf"), [], ident),
    "UTF-8 BOM": (b_text("bom"), [], ident),
    "all fields quoted": (b_text("quoted"), [], ident),
    "trailing blank lines": (b_text("trailing_blank"), [], ident),
    "semicolon": (b_text("semicolon"), [], ident),
    "gzip .csv.gz": (b_text("gz"), [], ident),
    "concat one episode": (b_concat, [], map_concat),
    "concat one episode, eps 10 km apart": (b_concat_sep, [], map_concat),
    "each episode repeated 3x in time": (b_repeat3, [], map_repeat3),
    "subset Lanker-2 only": (b_sub, [], ident),
    "25Hz t+frame, --rate 10": (b_25hz(True), [], ident),
    "25Hz t+frame, --rate 25": (b_25hz(True), ["--rate", "25"], ident),
    "25Hz t only, --rate 10": (b_25hz(False), [], ident),
    "25Hz t only, --rate 25": (b_25hz(False), ["--rate", "25"], ident),
    "parquet copy": (b_parquet, [], ident),
    "parquet copy, no frame": (b_parquet_noframe, [], ident),
}


# ---------------------------------------------------------------- compare
def match(
    b: pl.DataFrame, v: pl.DataFrame
) -> tuple[list[float], list[tuple[Key, float]], list[tuple[Key, float]], int, int, int]:
    """Greedy nearest-time matching per (episode, agent, style)."""
    key = ["episode_id", "agent_id", "style"]
    bd: dict[Key, list[dict[str, Any]]]
    vd: dict[Key, list[dict[str, Any]]]
    bd, vd = {}, {}
    for r in b.iter_rows(named=True):
        bd.setdefault(tuple(r[k] for k in key), []).append(r)
    for r in v.iter_rows(named=True):
        vd.setdefault(tuple(r[k] for k in key), []).append(r)
    dts: list[float]
    only_b: list[tuple[Key, float]]
    only_v: list[tuple[Key, float]]
    dts, only_b, only_v, dir_mis, other_mis = [], [], [], 0, 0
    for k in set(bd) | set(vd):
        bl, vl = list(bd.get(k, [])), list(vd.get(k, []))
        pairs = sorted(
            ((abs(x["t"] - y["t"]), i, j) for i, x in enumerate(bl) for j, y in enumerate(vl))
        )
        ub: set[int]
        uv: set[int]
        ub, uv = set(), set()
        for dt, i, j in pairs:
            if dt > TOL or i in ub or j in uv:
                continue
            ub.add(i)
            uv.add(j)
            dts.append(dt)
            dir_mis += bl[i]["direction"] != vl[j]["direction"]
            other_mis += bl[i]["other_agent_id"] != vl[j]["other_agent_id"]
        only_b += [(k, round(bl[i]["t"], 2)) for i in range(len(bl)) if i not in ub]
        only_v += [(k, round(vl[j]["t"], 2)) for j in range(len(vl)) if j not in uv]

    def exact(e: pl.DataFrame) -> set[tuple[Any, ...]]:
        return set(e.select("episode_id", "agent_id", "style", pl.col("t").round(2)).iter_rows())

    n_exact_diff = len(exact(b) ^ exact(v))
    return dts, only_b, only_v, dir_mis, other_mis, n_exact_diff


def run(
    path: Path, args: list[str], det: str, out: Path
) -> tuple[subprocess.CompletedProcess[str], float]:
    cmd = [CLI, "detect", str(path), "-o", str(out), *args]
    if det != "default":
        cmd += ["--detector", det]
    t0 = time.time()
    p = subprocess.run(cmd, capture_output=True, text=True)
    return p, time.time() - t0


def main() -> None:
    ap = argparse.ArgumentParser(
        description="Run `stylepredict detect` on the dev set written in many forms a user "
        "might give, and compare each with the plain file (see the module docstring)."
    )
    ap.add_argument(
        "variants", nargs="*", metavar="VARIANT_SUBSTRING", help="only the variants so named"
    )
    ap.add_argument("--list", action="store_true", help="print the variants' names and stop")
    opts = ap.parse_args()
    if opts.list:
        print("\n".join(VARIANTS))
        return
    sel = opts.variants
    head = subprocess.run(
        ["git", "-C", str(ROOT), "log", "-1", "--format=%h %ad"], capture_output=True, text=True
    ).stdout.strip()
    lines = [f"{ROOT.name} at {head}"]
    baselines: dict[str, pl.DataFrame] = {}
    for det in DETECTORS:
        out = OUT / f"BASE_{det}.parquet"
        p, wt = run(SRC, [], det, out)
        assert p.returncode == 0, p.stderr
        baselines[det] = pl.read_parquet(out)
        lines.append(f"BASELINE {det}: {baselines[det].height} events, {wt:.1f}s")
    for name, (build, args, mapper) in VARIANTS.items():
        if sel and not any(s in name for s in sel):
            continue
        try:
            path = build()
        except Exception as exc:
            lines.append(f"{name}: BUILD FAILED {exc!r}")
            continue
        for det in DETECTORS:
            out = OUT / f"{''.join(c if c.isalnum() else '_' for c in name)}_{det}.parquet"
            out.unlink(missing_ok=True)
            p, wt = run(path, args, det, out)
            tag = f"{name} [{det}] ({wt:.1f}s)"
            if p.returncode != 0:
                err = (p.stderr.strip().splitlines() or ["<no stderr>"])[-1]
                lines.append(f"{tag}: ERROR rc={p.returncode}: {err}")
                continue
            ev = mapper(pl.read_parquet(out))
            b = baselines[det]
            if name.startswith("subset"):
                b = b.filter(pl.col("episode_id").str.starts_with("USA_Lanker-2"))
            dts, ob, ov, dm, om, nx = match(b, ev)
            mx = max(dts) if dts else float("nan")
            status = "ok" if not ob and not ov and dm == 0 and mx < 0.05 else "DIFFERS"
            lines.append(
                f"{tag}: {status} n={ev.height} vs {b.height}; matched={len(dts)} "
                f"only_base={len(ob)} only_var={len(ov)} max|dt|={mx:.2g} "
                f"dir_mis={dm} other_mis={om} exact_key_symdiff={nx}"
            )
            if ob or ov:
                lines.append(f"    only_base: {ob[:6]}")
                lines.append(f"    only_var : {ov[:6]}")
            warn = [ln for ln in p.stderr.strip().splitlines() if ln and "wrote" not in ln]
            if warn:
                lines.append(f"    stderr: {warn[-1][:200]}")
        print("\n".join(lines[-2:]), flush=True)
    txt = "\n".join(lines)
    (D / ("report.txt" if not sel else "report_partial.txt")).write_text(txt + "\n")
    print("=" * 60)
    print(txt)


if __name__ == "__main__":
    main()
