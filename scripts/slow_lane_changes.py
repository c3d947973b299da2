"""How well is a slow lane change timed under position noise that wanders?

Usage: python scripts/slow_lane_changes.py [--seeds 30] [--cut] [--speed 25]

A hand-built straight road of three 3.7 m lanes (nine keepers at 25 m/s, each up to 0.2 m off
its lane's centre) and one vehicle that moves from lane 0's centre to lane 1's as a
half-cosine of 3, 6 or 9 s: peak lateral speeds 1.94, 0.97 and 0.65 m/s, crossing the
boundary at the move's middle. The scene is rotated by −2 rad. Position noise of σ = 0.3 m per
coordinate, white or correlated over 1 s (``add_position_noise``), one draw per seed; velocity
columns are left empty. For each case, ``lanes``: how often the lane change is found, the
median and 90th percentile of |t_detect − t_cross|, the share within 1 s (Wilson 95 %
interval over the draws), and any other lane-change event; beside them the random frame of
the scoring window (the move ± 2 s, ``scoring.DEFAULT_PAD_S``): its expected |dt| and its
chance of landing within 1 s. The crossing moves by about e / v_lat where the noise shifts
the vehicle by e near it. Results in docs/DETECTION.md, *Highway-scale check*.

``--cut``: the lane changer's track is also trimmed, per draw, to a window about the crossing
of ``CUT_S`` (0.8–4 s, uniform) on each side, as the short scenes of a highway benchmark cut a
slow lane change (the real references keep a cut move when the vehicle is seen 0.5 m on each
side of the boundary, which a half-cosine of 9 s reaches 0.8 s from its crossing); the random
frame is then drawn from the visible part of the window (its figures the draws' mean).

``--speed``: everyone's speed along the road [m/s] (default 25); at 2–5 m/s, congested
traffic, the same lateral moves cross the flow at 15–40°.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import polars as pl

from stylepredict.detection import detect
from stylepredict.detection.chance import random_frame_expectation
from stylepredict.detection.scoring import DEFAULT_PAD_S, wilson_interval
from stylepredict.engine.noise import add_position_noise

RATE_HZ = 10.0
LANE_M = 3.7  # [m] lane width (I-80 and US-101 have 12 ft lanes)
SPEED = 25.0  # [m/s] everyone's speed along the road
DURATION_S = 20.0  # [s] the scene
MOVE_START_S = 6.0  # [s] when the lane change begins
ANGLE = -2.0  # [rad] the road's heading
CUT_S = (0.8, 4.0)  # [s] --cut: how much of the track is seen before and after the crossing


def road_scene(move_s: float, speed: float = SPEED) -> tuple[pl.DataFrame, float]:
    """The scene's tracks and the boundary crossing's time, everyone at ``speed``."""
    t = np.arange(round(DURATION_S * RATE_HZ) + 1) / RATE_HZ
    u = np.clip((t - MOVE_START_S) / move_s, 0.0, 1.0)
    agents: dict[str, tuple[float, np.ndarray]] = {
        f"k{lane}{j}": (-30.0 + 22.0 * j + 7.0 * lane, np.full(t.size, lane * LANE_M + off))
        for lane in range(3)
        for j, off in enumerate((-0.2, 0.0, 0.2))
    }
    agents["lc"] = (5.0, LANE_M * 0.5 * (1.0 - np.cos(np.pi * u)))
    c, s = math.cos(ANGLE), math.sin(ANGLE)
    parts = []
    for name, (s0, d) in agents.items():
        along = s0 + speed * t
        parts.append(
            pl.DataFrame(
                {
                    "episode_id": "road",
                    "agent_id": name,
                    "frame": np.arange(t.size, dtype=np.int32),
                    "t": t,
                    "x": c * along - s * d,
                    "y": s * along + c * d,
                    "vx": None,
                    "vy": None,
                },
                schema_overrides={"vx": pl.Float64, "vy": pl.Float64},
            )
        )
    return pl.concat(parts), MOVE_START_S + move_s / 2


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument(
        "--cut",
        action="store_true",
        help="trim the lane changer's track to a random window about its crossing, per draw",
    )
    ap.add_argument("--speed", type=float, default=SPEED, help="speed along the road [m/s]")
    args = ap.parse_args()
    print(
        "| noise | move [s] | peak lateral speed [m/s] | found | median abs dt [s] | "
        "90 % abs dt [s] | within 1 s [95 % CI] | other events | random frame: E abs dt [s] / "
        "within 1 s |\n|---|---|---|---|---|---|---|---|---|"
    )
    for tau in (0.0, 1.0):
        for move_s in (3.0, 6.0, 9.0):
            tracks, t_cross = road_scene(move_s, args.speed)
            dts: list[float] = []
            other = 0
            frames = np.unique(tracks["t"].to_numpy())
            window = frames[
                (frames >= MOVE_START_S - DEFAULT_PAD_S)
                & (frames <= MOVE_START_S + move_s + DEFAULT_PAD_S)
            ]
            chances: list[tuple[float, float]] = []
            for seed in range(args.seeds):
                noisy = add_position_noise(tracks, 0.3, seed=seed, correlation_s=tau)
                seen = window
                if args.cut:
                    before, after = np.random.default_rng(1_000 + seed).uniform(*CUT_S, 2)
                    lo_t, hi_t = t_cross - before, t_cross + after
                    noisy = noisy.filter(
                        (pl.col("agent_id") != "lc") | pl.col("t").is_between(lo_t, hi_t)
                    )
                    seen = window[(window >= lo_t) & (window <= hi_t)]
                chances.append(random_frame_expectation(seen, t_cross, tol_s=1.0))
                ev = detect(noisy, detector="lanes", styles=("lane_change",))
                own = ev.filter(pl.col("agent_id") == "lc")["t"].to_numpy() - t_cross
                other += ev.height - int(own.size > 0)
                if own.size:
                    dts.append(float(np.min(np.abs(own))))
            a = np.asarray(dts) if dts else np.full(1, np.nan)
            within = int(np.sum(a <= 1.0))
            lo, hi = wilson_interval(within, args.seeds)
            expected, chance = (float(v) for v in np.mean(np.asarray(chances), axis=0))
            noise = "σ = 0.3 m, white" if tau == 0 else f"σ = 0.3 m, over {tau:g} s"
            noise += ", cut" if args.cut else ""
            noise += f", {args.speed:g} m/s" if args.speed != SPEED else ""
            print(
                f"| {noise} | {move_s:g} | {LANE_M * math.pi / 2 / move_s:.2f} | "
                f"{len(dts)}/{args.seeds} | {np.median(a):.2f} | {np.quantile(a, 0.9):.2f} | "
                f"{within / args.seeds:.2f} [{lo:.2f}, {hi:.2f}] | {other} | "
                f"{expected:.2f} / {chance:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
