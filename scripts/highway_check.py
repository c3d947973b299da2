"""Highway-scale check of the detectors (issue #14's held-out highway set), from the simulator.

Usage: python scripts/highway_check.py [--vehicles N] [--lanes L] [--lane-width W] [--duration S]
       [--episodes K] [--noise-corr TAU ...] [--scene-s L] [--stop-go T]
       [--seed0 S] [--angle DEG] [--window-x0 M] [--window-m M] [--radii R ...]
       [--scale-copies 1,2,5,10] [--slow K ...] [--no-road-paths] [--one-phase] [--memory]
       [--repeats N] [--skip-scores] [--windows-only] [--median M] [--two-way-only]
       [--json OUT]

Simulated highway traffic (vector engine, N vehicles, L lanes, S seconds, seeds S0…S0+K-1),
rotated by an arbitrary angle and translated, scored against the simulator's ground truth
(``detection.reference.simulator_references``) for ``lanes`` and ``kinematic``, lane changes and
overtakes, with the random-frame and window-centre references:

- ``separate``: each episode its own recording id;
- ``σ = 0.3 m``: the same with Gaussian position noise and no velocity columns;
- ``σ = 0.3 m, correlated over τ s``: the same with noise that wanders (an AR(1) process per
  track, ``--noise-corr``), as video-tracking and GNSS errors do;
- ``one recording``: all episodes in one recording id, one after another on the time axis (agent
  ids made unique), as a long real highway file.
- ``1 km window``: the rows on a fixed stretch of road (``--window-x0``, ``--window-m``), as a
  fixed camera records them, straight and bent to each of ``--radii``, positions only.
- ``1 km window, L s scenes``: the straight window cut into consecutive scenes of ``--scene-s``
  seconds, each its own episode (tracks trimmed to the scene; references whose span the scene
  shows), clean and noisy: the short scenes real highway benchmarks are cut into.
- ``two carriageways``: each episode with an oncoming one beside it (the episode of seed
  S + 1000, turned through 180° and moved across, so that its lanes lie ``--median`` m beyond
  the first's on their left, right-hand traffic as on a divided highway: highD records both
  carriageways in one file), in one recording id per pair, clean and noisy. The control is the
  same two episodes each in its own recording id (``apart``): the same agents and references,
  only the oncoming traffic within the neighbour radius differs.
- ``stop-and-go``: the separate episodes replayed on a warped clock whose pace falls to 2 % and
  back once per ``--stop-go`` seconds (all vehicles at once, positions only): the road stops
  and goes, paths in space unchanged, references moved to the new times; clean and noisy.
- ``slow, v0 × k``: the same seeds simulated with every driver's desired speed scaled by each
  of ``--slow`` (twice the spawn density): congested traffic at a few m/s, clean and with
  σ = 0.3 m noise (velocity columns dropped). The simulator's lane changes keep their lateral
  dynamics at low speed, so they run far off the flow there (30–50° at 4–6 m/s).

Then the detection time and peak memory (tracemalloc, numpy allocations) of ``lanes`` and
``kinematic`` on one recording holding 1, 2, 5, … copies of the first episode side by side
(each copy 20 km further down the rotated road, at the same times): 101, 202, 505, … agents at
once, against the episode's real time.

``--no-road-paths`` and ``--one-phase`` turn off the road-path check and the lattice phase
along the road (``LaneModelParams(phase_window_m=0)``), in the scores and the timings alike:
the controls that measure what each costs and gives.

``--lane-width W`` scales the simulator's 4 m lanes to W m (I-80 and US-101 have 3.7 m lanes)
in every scene. Recall and precision carry Wilson 95 % intervals that treat events as
independent (the lane changes of one vehicle are not, so they are too narrow).
"""

from __future__ import annotations

import argparse
import json
import math
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

import numpy as np
import polars as pl

from stylepredict.detection import detect
from stylepredict.detection.reference import simulator_references
from stylepredict.detection.scoring import EventScore, score_cells, score_events
from stylepredict.engine.noise import add_position_noise
from stylepredict.sim.vector_kernels import LANE_WIDTH

NOISE_SIGMA_M = 0.3  # [m]
STOP_GO_LOW = 0.02  # [-] the slowest pace of the stop-and-go replay (about 0.5 m/s)
SIM_LANE_WIDTH_M = LANE_WIDTH  # [m] highway-env's (and the vector engine's) lane width
COPY_SHIFT_M = 20_000.0  # [m] between side-by-side copies (far beyond any neighbour radius)
GAP_S = 10.0  # [s] between episodes laid end to end in one recording
ONCOMING_SEED = 1000  # the two-way scenes' oncoming episode of seed S is the one of S + this
DETECTORS = ("lanes", "kinematic")
STYLES = ("lane_change", "overtaking")
HEADER = (
    "| scene | detector | style | refs | detections | recall ±1 s [95 % CI] | "
    "precision ±1.5 s [95 % CI] | "
    "median abs dt [s] | median abs dt, matched [s] | random frame: recall / median [s] | "
    "window centre: recall / median [s] |\n|---|---|---|---|---|---|---|---|---|---|---|"
)


def _f(v: float) -> str:
    """A figure; NaN (nothing to give: no reference with a span for the centre) as a dash."""
    if np.isnan(v):
        return "–"
    return "inf" if not np.isfinite(v) else f"{v:.2f}"


def rotate(tracks: pl.DataFrame, angle_deg: float, dx: float, dy: float) -> pl.DataFrame:
    """The scene rotated by ``angle_deg`` about the origin, then moved by (dx, dy)."""
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    cols = [
        (c * pl.col("x") - s * pl.col("y") + dx).alias("x"),
        (s * pl.col("x") + c * pl.col("y") + dy).alias("y"),
        (c * pl.col("vx") - s * pl.col("vy")).alias("vx"),
        (s * pl.col("vx") + c * pl.col("vy")).alias("vy"),
    ]
    if "heading" in tracks.columns:
        cols.append((pl.col("heading") + a).alias("heading"))
    return tracks.with_columns(cols)


def one_recording(
    parts: list[tuple[pl.DataFrame, pl.DataFrame]], duration: float
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """Episodes laid end to end in one recording id ``highway`` (agent ids ``k-id``)."""
    tracks, refs = [], []
    for k, (tr, rf) in enumerate(parts):
        dt = k * (duration + GAP_S)
        tracks.append(
            tr.with_columns(
                pl.lit("highway").alias("episode_id"),
                (pl.lit(f"{k}-") + pl.col("agent_id")).alias("agent_id"),
                (pl.col("t") + dt).alias("t"),
                (pl.col("frame") + round(dt * 10)).cast(pl.Int32).alias("frame"),
            )
        )
        refs.append(
            rf.with_columns(
                pl.lit("highway").alias("episode_id"),
                (pl.lit(f"{k}-") + pl.col("agent_id")).alias("agent_id"),
                pl.col("t_ref") + dt,
                pl.col("t_start") + dt,
                pl.col("t_end") + dt,
            )
        )
    return pl.concat(tracks), pl.concat(refs)


def road_window(
    tracks: pl.DataFrame,
    refs: pl.DataFrame,
    x0: float,
    length: float,
    radius: float | None,
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """A fixed stretch of road ``[x0, x0 + length]`` (simulator frame), as a fixed camera sees it.

    The stretch is bent into an arc of ``radius`` (None: straight; the lateral offset kept
    across the arc), the velocity and heading columns dropped (positions only). References
    count where their span lies inside the agent's visible part."""
    win = tracks.filter((pl.col("x") >= x0) & (pl.col("x") <= x0 + length))
    x = win["x"].to_numpy() - x0
    y = win["y"].to_numpy()
    if radius is not None:
        r = radius - y
        x, y = r * np.sin(x / radius), radius - r * np.cos(x / radius)
    win = win.with_columns(
        pl.Series("x", x),
        pl.Series("y", y),
        pl.lit(None, dtype=pl.Float64).alias("vx"),
        pl.lit(None, dtype=pl.Float64).alias("vy"),
        pl.lit(None, dtype=pl.Float64).alias("heading"),
    )
    return win, visible_refs(win, refs)


def visible_refs(tracks: pl.DataFrame, refs: pl.DataFrame) -> pl.DataFrame:
    """The references whose span lies inside their agent's visible part of ``tracks`` (per
    episode)."""
    return (
        _seen(tracks, refs)
        .filter((pl.col("t_start") >= pl.col("t0")) & (pl.col("t_end") <= pl.col("t1")))
        .select(refs.columns)
    )


def cut_refs(tracks: pl.DataFrame, refs: pl.DataFrame) -> pl.DataFrame:
    """The references whose moment is visible but whose span the visible part cuts: a lane
    change the trimmed track shows only in part. They are *ambiguous* for the scoring (a
    detection near one is neither true nor false), as the real set's unconfirmed switches."""
    return (
        _seen(tracks, refs)
        .filter(
            (pl.col("t_ref") >= pl.col("t0"))
            & (pl.col("t_ref") <= pl.col("t1"))
            & ((pl.col("t_start") < pl.col("t0")) | (pl.col("t_end") > pl.col("t1")))
        )
        .select(refs.columns)
    )


def _seen(tracks: pl.DataFrame, refs: pl.DataFrame) -> pl.DataFrame:
    seen = tracks.group_by("episode_id", "agent_id").agg(
        pl.col("t").min().alias("t0"), pl.col("t").max().alias("t1")
    )
    return refs.join(seen, on=["episode_id", "agent_id"])


def short_scenes(
    tracks: pl.DataFrame, refs: pl.DataFrame, length_s: float
) -> tuple[pl.DataFrame, pl.DataFrame, pl.DataFrame]:
    """The recording cut into consecutive scenes of ``length_s`` seconds, each its own episode
    (``<episode>#k``), as benchmark scenes of real highway data are cut: every track is trimmed
    to the scene, and a reference counts in the scene that shows its whole span (and is
    ambiguous in a scene that shows only part of it)."""
    k = (pl.col("t") // length_s).cast(pl.Int64)
    cut = tracks.with_columns(
        (pl.col("episode_id") + pl.lit("#") + k.cast(pl.String)).alias("episode_id")
    )
    n_scenes = int(np.nanmax(tracks["t"].to_numpy()) // length_s) + 1
    scene_refs = pl.concat(
        [
            refs.with_columns((pl.col("episode_id") + pl.lit(f"#{j}")).alias("episode_id"))
            for j in range(n_scenes)
        ]
    )
    return cut, visible_refs(cut, scene_refs), cut_refs(cut, scene_refs)


def side_by_side(tracks: pl.DataFrame, copies: int, angle_deg: float) -> pl.DataFrame:
    """``copies`` copies of one episode at the same times, each further down the road."""
    a = math.radians(angle_deg)
    out = []
    for k in range(copies):
        out.append(
            tracks.with_columns(
                pl.lit("highway").alias("episode_id"),
                (pl.lit(f"{k}-") + pl.col("agent_id")).alias("agent_id"),
                pl.col("x") + k * COPY_SHIFT_M * math.cos(a),
                pl.col("y") + k * COPY_SHIFT_M * math.sin(a),
            )
        )
    return pl.concat(out)


def positions_only(
    tracks: pl.DataFrame, correlation_s: float = 0.0, sigma: float = NOISE_SIGMA_M
) -> pl.DataFrame:
    """The tracks with Gaussian position noise of ``sigma`` m and no velocity columns (white,
    or correlated over ``correlation_s`` seconds)."""
    noisy = add_position_noise(tracks, sigma, seed=1, correlation_s=correlation_s)
    return noisy.with_columns(
        pl.lit(None, dtype=pl.Float64).alias("vx"),
        pl.lit(None, dtype=pl.Float64).alias("vy"),
    )


def lane_width(tracks: pl.DataFrame, width: float) -> pl.DataFrame:
    """The simulator's straight-road tracks with lanes of ``width`` m instead of its 4 m (y and
    vy scaled about the first lane's centre, before any rotation; times are unchanged, so the
    references still hold)."""
    k = width / SIM_LANE_WIDTH_M
    if k == 1.0:
        return tracks
    cols = [pl.col("y") * k, pl.col("vy") * k]
    if "heading" in tracks.columns:  # tan(heading) scales with y
        h = pl.col("heading")
        cols.append(pl.arctan2(h.sin() * k, h.cos()).alias("heading"))
    return tracks.with_columns(cols)


def two_carriageways(
    forward: pl.DataFrame, oncoming: pl.DataFrame, lanes: int, width: float, median_m: float
) -> pl.DataFrame:
    """``oncoming`` (another straight-road episode, lanes along +x at y = k · ``width``) turned
    through 180° and moved across, so that it drives toward −x with its lanes ``median_m``
    beyond ``forward``'s outermost left lane edge and over the same stretch of road; agent ids
    ``o…``, in ``forward``'s episode id."""
    top = width * (lanes - 1)  # the left lane's centre
    across = 2 * top + width + median_m  # y' = across − y: lane k at top + width + median + …
    x = forward["x"].to_numpy()
    along = float(np.nanmin(x) + np.nanmax(x))  # x' = along − x: the same stretch
    cols = [
        pl.lit(forward["episode_id"][0]).alias("episode_id"),
        (pl.lit("o") + pl.col("agent_id")).alias("agent_id"),
        (along - pl.col("x")).alias("x"),
        (across - pl.col("y")).alias("y"),
        (-pl.col("vx")).alias("vx"),
        (-pl.col("vy")).alias("vy"),
    ]
    if "heading" in oncoming.columns:  # the direction of (−vx, −vy): the heading turned by π
        cols.append((pl.col("heading") + math.pi).alias("heading"))
    return pl.concat([forward, oncoming.with_columns(cols).select(forward.columns)])


def two_way_scenes(
    raw: list[tuple[pl.DataFrame, pl.DataFrame]],
    oncoming: list[tuple[pl.DataFrame, pl.DataFrame]],
    args: argparse.Namespace,
) -> list[tuple[str, pl.DataFrame, pl.DataFrame, pl.DataFrame | None]]:
    """The two-carriageway scenes (module docstring): each episode with its oncoming one, in
    one recording id (``two carriageways``) and, the control, each in its own (``apart``);
    rotated as the other scenes, clean and with position noise."""
    together, apart, refs_together, refs_apart = [], [], [], []
    for (tr, rf), (on_tr, on_rf) in zip(raw, oncoming, strict=True):
        both = two_carriageways(tr, on_tr, args.lanes, args.lane_width, args.median)
        ep = tr["episode_id"][0]
        together.append(both)
        apart.append(
            both.with_columns(
                pl.when(pl.col("agent_id").str.starts_with("o"))
                .then(pl.lit(f"{ep}/oncoming"))
                .otherwise(pl.col("episode_id"))
                .alias("episode_id")
            )
        )
        on_rf = on_rf.with_columns((pl.lit("o") + pl.col("agent_id")).alias("agent_id"))
        refs_together += [rf, on_rf.with_columns(pl.lit(ep).alias("episode_id"))]
        refs_apart += [rf, on_rf.with_columns(pl.lit(f"{ep}/oncoming").alias("episode_id"))]
    scenes: list[tuple[str, pl.DataFrame, pl.DataFrame, pl.DataFrame | None]] = []
    for name, parts, refs in (
        ("apart", apart, refs_apart),
        (f"{args.median:g} m median", together, refs_together),
    ):
        tracks = rotate(pl.concat(parts), args.angle, 3_000.0, -1_500.0)
        ref = pl.concat(refs)
        label = f"two carriageways, {name}"
        scenes += [
            (label, tracks, ref, None),
            (f"{label}, σ = {args.sigma:g} m", positions_only(tracks, sigma=args.sigma), ref, None),
        ]
    return scenes


def stop_and_go(
    tracks: pl.DataFrame, refs: pl.DataFrame, period_s: float, low: float
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """The traffic replayed with a time warp: every vehicle's progress slows to ``low`` of its
    pace and back once per ``period_s`` (all at once), so the whole road stops and goes.

    Paths in space are unchanged (a lane change keeps its shape and its angle to the road,
    and takes longer); positions are read at 10 Hz of the new clock, velocities dropped, and the
    references moved to the new times. Pace f(t) = low + (1 − low)(1 + cos 2πt / T) / 2, the
    replayed time τ(t) = ∫ f."""
    t_end = float(np.nanmax(tracks["t"].to_numpy()))
    mean_pace = 0.5 * (1.0 + low)
    grid = np.arange(0.0, t_end / mean_pace + period_s, 0.1)
    pace = low + (1.0 - low) * 0.5 * (1.0 + np.cos(2 * np.pi * grid / period_s))
    tau = np.concatenate([[0.0], np.cumsum(0.5 * (pace[1:] + pace[:-1]) * 0.1)])
    out = []
    for (ep, ag), g in tracks.sort("t").group_by("episode_id", "agent_id", maintain_order=True):
        tt = g["t"].to_numpy()
        keep = (tau >= tt[0]) & (tau <= tt[-1])
        if keep.sum() < 2:
            continue
        frames = np.flatnonzero(keep)
        out.append(
            pl.DataFrame(
                {
                    "episode_id": ep,
                    "frame": frames.astype(np.int32),
                    "t": grid[frames],
                    "agent_id": ag,
                    "x": np.interp(tau[frames], tt, g["x"].to_numpy()),
                    "y": np.interp(tau[frames], tt, g["y"].to_numpy()),
                }
            )
        )
    warped = pl.concat(out).with_columns(
        pl.lit(None, dtype=pl.Float64).alias("vx"), pl.lit(None, dtype=pl.Float64).alias("vy")
    )

    def new_time(col: str) -> pl.Expr:
        return pl.col(col).map_batches(
            lambda c: pl.Series(np.interp(c.to_numpy(), tau, grid)), return_dtype=pl.Float64
        )

    return warped, refs.with_columns(new_time("t_ref"), new_time("t_start"), new_time("t_end"))


def slow_scenes(args: argparse.Namespace) -> list[tuple[str, pl.DataFrame, pl.DataFrame]]:
    """The episodes again with every driver's desired speed scaled by each of ``args.slow``."""
    from stylepredict.sim.drivers import AggressiveDriver, ConservativeDriver
    from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

    out = []
    for scale in args.slow:
        params = {
            cls.BEHAVIOR: replace(
                cls.default_params(), desired_speed=cls.default_params().desired_speed * scale
            )
            for cls in (AggressiveDriver, ConservativeDriver)
        }
        config = ScenarioConfig(
            vehicles=args.vehicles,
            lanes=args.lanes,
            duration=args.duration,
            name=f"slow{scale:g}",
            driver_params=params,
            vehicles_density=2.0,
        )
        tracks, refs = [], []
        for seed in range(args.seed0, args.seed0 + args.episodes):
            e = simulate_episode(config, seed=seed, engine="vector")
            refs.append(simulator_references(e.tracks, e.maneuvers))
            tracks.append(rotate(lane_width(e.tracks, args.lane_width), args.angle, 3e3, -1.5e3))
        clean, rf = pl.concat(tracks), pl.concat(refs)
        speed = np.hypot(clean["vx"].to_numpy(), clean["vy"].to_numpy())
        name = f"slow, v0 × {scale:g} (median {np.median(speed):.1f} m/s)"
        noisy = positions_only(clean, sigma=args.sigma)
        out += [(name, clean, rf), (f"{name}, σ = {args.sigma:g} m", noisy, rf)]
    return out


def _row(scene: str, det: str, s: EventScore) -> str:
    recall, precision = score_cells(s)
    return (
        f"| {scene} | {det} | {s.style} | {s.n_reference} | {s.n_detected} | {recall} | "
        f"{precision} | {_f(s.median_abs_dt)} | {_f(s.median_abs_dt_matched)} | "
        f"{_f(s.recall_random)} / {_f(s.median_abs_dt_random)} | "
        f"{_f(s.recall_centre)} / {_f(s.median_abs_dt_centre)} |"
    )


def summary_table(scores: list[tuple[str, str, EventScore, EventScore]]) -> str:
    """One row per scene and detector: lane changes with intervals, then overtakes (the table
    of docs/DETECTION.md, *Highway-scale check*)."""
    lines = [
        "| scene | detector | lane changes: refs / detections | recall ±1 s [95 % CI] | "
        "precision ±1.5 s [95 % CI] | median abs dt [s] | overtakes: refs / recall / "
        "precision / median [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for scene, det, lc, ov in scores:
        recall, precision = score_cells(lc)
        lines.append(
            f"| {scene} | {det} | {lc.n_reference} / {lc.n_detected} | {recall} | {precision} | "
            f"{_f(lc.median_abs_dt)} | {ov.n_reference} / {_f(ov.recall)} / {_f(ov.precision)} "
            f"/ {_f(ov.median_abs_dt)} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--vehicles", type=int, default=100)
    ap.add_argument("--lanes", type=int, default=5)
    ap.add_argument("--duration", type=float, default=180.0)
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--seed0", type=int, default=300)
    ap.add_argument("--angle", type=float, default=-117.0, help="rotation [deg]")
    ap.add_argument("--scale-copies", default="1,2,5,10")
    ap.add_argument("--repeats", type=int, default=1, help="timings: best of this many runs")
    ap.add_argument("--window-x0", type=float, default=2_000.0, help="road window start [m]")
    ap.add_argument("--window-m", type=float, default=1_000.0, help="road window length [m]")
    ap.add_argument(
        "--radii", type=float, nargs="*", default=[1_000.0, 2_000.0], help="window arcs [m]"
    )
    ap.add_argument(
        "--slow", type=float, nargs="*", default=[0.4, 0.25], help="desired-speed scales"
    )
    ap.add_argument(
        "--lane-width", type=float, default=SIM_LANE_WIDTH_M, help="lane width [m] (y scaled)"
    )
    ap.add_argument(
        "--sigma",
        type=float,
        default=NOISE_SIGMA_M,
        help="position noise of the noisy scenes [m] (per coordinate)",
    )
    ap.add_argument(
        "--noise-corr",
        type=float,
        nargs="*",
        default=[1.0, 3.0],
        help="correlation times of the correlated-noise scenes [s]",
    )
    ap.add_argument(
        "--scene-s",
        type=float,
        default=8.0,
        help="cut the straight road window into scenes of this many seconds (0: none)",
    )
    ap.add_argument(
        "--stop-go",
        type=float,
        default=60.0,
        help="period of the stop-and-go time warp [s] (0: none)",
    )
    ap.add_argument(
        "--no-road-paths",
        action="store_true",
        help="turn the road-path check off (RoadPathParams(share=0)): the control",
    )
    ap.add_argument(
        "--one-phase",
        action="store_true",
        help="one lattice phase per road (LaneModelParams(phase_window_m=0)): the control",
    )
    ap.add_argument(
        "--no-crawl",
        action="store_true",
        help="no crawls below the minimum speed (crawl_course_deg=0): the control",
    )
    ap.add_argument(
        "--heading-origin",
        action="store_true",
        help="neighbours' headings measured from the own heading (chord_origin=False): the control",
    )
    ap.add_argument(
        "--median",
        type=float,
        default=3.0,
        help="gap between the two carriageways' lane edges in the two-way scenes [m] (<0: none)",
    )
    ap.add_argument(
        "--two-way-only",
        action="store_true",
        help="score the separate episodes and the two-way scenes only",
    )
    ap.add_argument("--skip-scores", action="store_true")
    ap.add_argument("--windows-only", action="store_true", help="score the road windows only")
    ap.add_argument("--memory", action="store_true", help="also trace peak numpy memory")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    if not args.lane_width > 0:
        ap.error(f"--lane-width must be > 0, got {args.lane_width}")
    if args.two_way_only and (args.median < 0 or args.skip_scores or args.windows_only):
        ap.error(
            "--two-way-only scores the two-way scenes: not with --median < 0, --skip-scores "
            "or --windows-only"
        )
    for flag, value in (("--scene-s", args.scene_s), ("--stop-go", args.stop_go)):
        if not value >= 0:
            ap.error(f"{flag} must be ≥ 0 (0: none), got {value}")
    if args.repeats < 1:
        ap.error(f"--repeats must be ≥ 1, got {args.repeats}")
    if not args.sigma > 0:
        ap.error(f"--sigma must be > 0, got {args.sigma}")
    if not all(tau > 0 for tau in args.noise_corr):
        ap.error(f"--noise-corr times must be > 0, got {args.noise_corr}")

    from stylepredict.detection.api import DetectParams
    from stylepredict.detection.flow import FlowParams
    from stylepredict.detection.lane_change import LaneChangeParams
    from stylepredict.detection.lanes import LaneModelParams
    from stylepredict.detection.road_paths import RoadPathParams
    from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

    params = DetectParams(
        flow=FlowParams(chord_origin=not args.heading_origin),
        lane_change=LaneChangeParams(crawl_course_deg=0.0) if args.no_crawl else LaneChangeParams(),
        road_paths=RoadPathParams(share=0.0) if args.no_road_paths else RoadPathParams(),
        lanes=LaneModelParams(phase_window_m=0.0) if args.one_phase else LaneModelParams(),
    )
    config = ScenarioConfig(
        vehicles=args.vehicles, lanes=args.lanes, duration=args.duration, name="highway"
    )
    parts: list[tuple[pl.DataFrame, pl.DataFrame]] = []
    raw: list[tuple[pl.DataFrame, pl.DataFrame]] = []
    oncoming: list[tuple[pl.DataFrame, pl.DataFrame]] = []
    two_way = args.median >= 0 and not args.skip_scores and not args.windows_only
    t0 = time.perf_counter()
    for seed in range(args.seed0, args.seed0 + args.episodes):
        e = simulate_episode(config, seed=seed, engine="vector")
        refs = simulator_references(e.tracks, e.maneuvers)
        road = lane_width(e.tracks, args.lane_width)
        parts.append((rotate(road, args.angle, 3_000.0, -1_500.0), refs))
        raw.append((road, refs))
        if two_way:
            e = simulate_episode(config, seed=seed + ONCOMING_SEED, engine="vector")
            oncoming.append(
                (lane_width(e.tracks, args.lane_width), simulator_references(e.tracks, e.maneuvers))
            )
    print(
        f"Simulated {args.episodes} episodes ({args.vehicles + 1} vehicles, {args.lanes} lanes, "
        f"{args.duration:.0f} s, seeds {args.seed0}–{args.seed0 + args.episodes - 1}, lanes of "
        f"{args.lane_width:g} m{', each with an oncoming episode' if two_way else ''}) in "
        f"{time.perf_counter() - t0:.1f} s; rotated by {args.angle}°\n"
    )
    out: dict[str, list[dict[str, object]]] = {"scores": [], "timing": []}
    if not args.skip_scores:
        sep = pl.concat([p[0] for p in parts])
        sep_refs = pl.concat([p[1] for p in parts])
        noisy = positions_only(sep, sigma=args.sigma)
        one, one_refs = one_recording(parts, args.duration)
        scenes: list[tuple[str, pl.DataFrame, pl.DataFrame, pl.DataFrame | None]] = [
            ("separate", sep, sep_refs, None),
            (f"σ = {args.sigma:g} m", noisy, sep_refs, None),
            *(
                (
                    f"σ = {args.sigma:g} m, correlated over {tau:g} s",
                    positions_only(sep, tau, args.sigma),
                    sep_refs,
                    None,
                )
                for tau in args.noise_corr
            ),
            ("one recording", one, one_refs, None),
        ]
        if args.windows_only:
            scenes = []
        elif args.two_way_only:
            scenes = scenes[:2]
        windows = {}
        for radius in (None, *args.radii) if not args.two_way_only else ():
            cut = [road_window(tr, rf, args.window_x0, args.window_m, radius) for tr, rf in raw]
            name = f"{args.window_m / 1000:g} km window, " + (
                "straight" if radius is None else f"R = {radius / 1000:g} km"
            )
            tracks = rotate(pl.concat([c[0] for c in cut]), args.angle, 3_000.0, -1_500.0)
            windows[radius] = tracks
            scenes.append((name, tracks, pl.concat([c[1] for c in cut]), None))
        if args.scene_s and not args.two_way_only:
            win = windows[None]
            all_refs = pl.concat([rf for _, rf in raw])
            short, short_refs, short_cut = short_scenes(win, all_refs, args.scene_s)
            name = f"{args.window_m / 1000:g} km window, {args.scene_s:g} s scenes"
            scenes += [
                (name, short, short_refs, short_cut),
                (
                    f"{name}, σ = {args.sigma:g} m",
                    positions_only(short, sigma=args.sigma),
                    short_refs,
                    short_cut,
                ),
            ]
        if two_way:
            scenes += two_way_scenes(raw, oncoming, args)
        if not (args.windows_only or args.two_way_only):
            scenes += [(*scene, None) for scene in slow_scenes(args)]
        if args.stop_go and not (args.windows_only or args.two_way_only):
            sg, sg_refs = stop_and_go(sep, sep_refs, args.stop_go, STOP_GO_LOW)
            name = f"stop-and-go ({args.stop_go:g} s waves, pace down to {STOP_GO_LOW:g})"
            scenes += [
                (name, sg, sg_refs, None),
                (
                    f"{name}, σ = {args.sigma:g} m",
                    positions_only(sg, sigma=args.sigma),
                    sg_refs,
                    None,
                ),
            ]
        print(HEADER)
        summary = []
        for scene, tracks, refs, ambiguous in scenes:
            for det in DETECTORS:
                ev = detect(tracks, detector=det, styles=STYLES, params=params)
                by_style = {}
                for style in STYLES:
                    s = score_events(ev, refs, tracks, style, ambiguous=ambiguous)
                    by_style[style] = s
                    print(_row(scene, det, s))
                    out["scores"].append({"scene": scene, "detector": det, **s.as_dict()})
                summary.append((scene, det, by_style["lane_change"], by_style["overtaking"]))
        print("\n" + summary_table(summary))
    print(
        "\n| agents at once | rows | detector | detect [s] | × real time | × real time per 100 "
        "agents | µs per row | peak numpy memory [MB] |\n|---|---|---|---|---|---|---|---|"
    )
    base = parts[0][0]
    for det in DETECTORS:  # warm-up (numba compilation, caches) outside the timings
        detect(base.filter(pl.col("t") < 20.0), detector=det, params=params)
    for copies in (int(c) for c in args.scale_copies.split(",")):
        tracks = side_by_side(base, copies, args.angle)
        n_agents = tracks["agent_id"].n_unique()
        for det in DETECTORS:
            wall = math.inf
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                detect(tracks, detector=det, params=params)  # the scenes' parameters (controls)
                wall = min(wall, time.perf_counter() - t0)
            peak = math.nan
            if args.memory:  # a second, traced run (tracing slows it down)
                tracemalloc.start()
                detect(tracks, detector=det, params=params)
                _, peak = tracemalloc.get_traced_memory()
                tracemalloc.stop()
            ratio = args.duration / wall
            print(
                f"| {n_agents} | {tracks.height} | {det} | {wall:.2f} | {ratio:.0f} | "
                f"{ratio * n_agents / 100:.0f} | {wall / tracks.height * 1e6:.1f} | "
                f"{peak / 1e6:.0f} |"
            )
            out["timing"].append(
                {
                    "agents": n_agents,
                    "rows": tracks.height,
                    "detector": det,
                    "wall_s": wall,
                    "real_time_ratio": ratio,
                    "peak_numpy_mb": peak / 1e6,
                }
            )
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
