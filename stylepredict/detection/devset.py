"""Development scenes for the detectors: straight-road episodes made to look like real traffic.

Simulated lane changes go from lane centre to lane centre in a fraction of the time real drivers
take, on straight roads, with whole tracks and exact positions. Real recordings cut tracks near
their manoeuvres, drivers ride off-centre in wide lanes and drift, moves are slow, roads curve,
and positions are noisy. ``augment_episode`` turns an episode of a straight road (x along it, y
across it, lanes of ``lane_width`` with lane k centred at ``y = k · lane_width``, a ``lane``
column) into such a scene, and recomputes the lane-change ground truth on the new geometry:

1. the lateral position is smoothed over a centred mean of ``slow_s`` (a slower move, of the
   same crossing when the move is symmetric), scaled to a lane width drawn from ``lane_width_m``,
   and offset per agent by a constant drawn from ``offset_lanes`` (in lane widths) plus a slow
   sinusoidal drift of amplitude ``drift_m`` and period ``drift_period_s`` (off-centre drivers,
   lane keepers wandering in wide lanes);
2. the longitudinal axis is scaled by a factor from ``speed_scale`` (arterial speeds: the same
   lateral moves at lower speed, so at a larger heading angle), and a share ``turn_share`` of
   the agents turns through 90° on an arc of ``turn_radius_m`` at a random moment (turns at
   intersections, which are no lane changes; a lane change crossing less than
   ``TURN_MARGIN_S`` before the turn becomes ambiguous);
3. the lane-change reference time is the moment the new lateral position crosses the new
   boundary between the two lanes, nearest the original lane-index flip;
4. the episode is cut into consecutive scenes of ``scene_s`` seconds (new episode ids), and each
   agent's track in a scene is trimmed at each end by up to ``trim_s``: manoeuvres cut by the
   track's start or end; as in a lane-geometry annotation, a crossing counts as a reference
   only when its trimmed track shows the vehicle at least ``SIDE_M`` on the origin side before
   it and on the target side after it; otherwise it is an ambiguous reference when its move
   overlaps the track;
5. the road is bent into an arc of a radius drawn from ``curve_radius_m`` (either way, or kept
   straight with probability ``straight_share``), the scene rotated by a random angle and
   translated, and Gaussian noise of a standard deviation drawn from ``noise_m`` added to x, y;
   the velocity columns are dropped (every velocity then comes from the noisy positions).

Everything is drawn from one ``numpy.random.Generator``, so a seed gives one scene set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import polars as pl

from stylepredict.detection.schema import LANE_CHANGE
from stylepredict.detection.scoring import REFERENCE_SCHEMA, empty_references
from stylepredict.errors import ConfigError

SIM_LANE_WIDTH_M = 4.0  # [m] highway-env's lane width (lane k centred at y = 4 k)
SIDE_M = 0.5  # [m] a reference's track must show the vehicle this far on both sides of the line
DUPLICATE_S = 0.5  # [s] a second crossing this close to a first is the same one
VISIBLE = "visible"  # key of the last frame before / first after the crossing at SIDE_M
TURN_MARGIN_S = 3.0  # [s] a lane change crossing later than this before a turn is ambiguous
HIDDEN = "hidden"  # key of a reference row whose crossing lies outside its track
CROSS_SEARCH_S = 3.0  # [s] the new crossing is searched within ± this of the old flip


@dataclass(frozen=True)
class AugmentParams:
    """Ranges of the augmentation (see the module docstring); each pair is drawn uniformly."""

    lane_width: float = SIM_LANE_WIDTH_M
    lane_width_m: tuple[float, float] = (3.5, 4.5)
    slow_s: tuple[float, float] = (0.0, 4.0)
    offset_lanes: tuple[float, float] = (-0.2, 0.2)
    drift_m: tuple[float, float] = (0.0, 0.5)
    drift_period_s: tuple[float, float] = (8.0, 20.0)
    speed_scale: tuple[float, float] = (0.25, 0.8)
    turn_share: float = 0.15
    turn_radius_m: tuple[float, float] = (8.0, 25.0)
    scene_s: tuple[float, float] = (3.0, 11.0)
    trim_s: float = 2.0
    curve_radius_m: tuple[float, float] = (800.0, 4000.0)
    straight_share: float = 0.4
    noise_m: tuple[float, float] = (0.0, 0.3)


def _draw(rng: np.random.Generator, pair: tuple[float, float]) -> float:
    return float(rng.uniform(pair[0], pair[1])) if pair[1] > pair[0] else float(pair[0])


def _centred_mean(y: np.ndarray, half: int) -> np.ndarray:
    """Centred moving mean over ± ``half`` samples, the window shrinking at the ends."""
    if half <= 0 or y.size < 2:
        return y.copy()
    c = np.concatenate([[0.0], np.cumsum(y)])
    i = np.arange(y.size)
    lo = np.maximum(0, i - half)
    hi = np.minimum(y.size - 1, i + half)
    return np.asarray((c[hi + 1] - c[lo]) / (hi - lo + 1), dtype=np.float64)


def _crossing(t: np.ndarray, d: np.ndarray, near: float) -> float | None:
    """The time ``d`` changes sign nearest ``near`` (interpolated), within ± CROSS_SEARCH_S."""
    flips = np.flatnonzero(np.signbit(d[:-1]) != np.signbit(d[1:]))
    if flips.size == 0:
        return None
    w = d[flips] / (d[flips] - d[flips + 1])
    times = t[flips] + w * (t[flips + 1] - t[flips])
    best = times[np.argmin(np.abs(times - near))]
    return float(best) if abs(best - near) <= CROSS_SEARCH_S else None


def _turn(
    t: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    t_turn: float,
    radius: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """The path turned through 90° (either way) on an arc of ``radius`` from ``t_turn`` on."""
    steps = np.diff(np.column_stack([x, y]), axis=0)
    along = np.concatenate([[0.0], np.cumsum(np.hypot(steps[:, 0], steps[:, 1]))])
    s0 = float(np.interp(t_turn, t, along))
    side = 1.0 if rng.uniform() < 0.5 else -1.0
    phi = side * np.clip((along[1:] - s0) / radius, 0.0, np.pi / 2)
    c, sn = np.cos(phi), np.sin(phi)
    rotated = np.column_stack(
        [c * steps[:, 0] - sn * steps[:, 1], sn * steps[:, 0] + c * steps[:, 1]]
    )
    start = np.array([x[0], y[0]])
    path = np.vstack([start, start + np.cumsum(rotated, axis=0)])
    return path[:, 0], path[:, 1]


def augment_episode(
    tracks: pl.DataFrame,
    references: pl.DataFrame,
    rng: np.random.Generator,
    params: AugmentParams | None = None,
) -> tuple[pl.DataFrame, pl.DataFrame, pl.DataFrame]:
    """One straight-road episode made to look like real traffic, with its lane-change truth.

    Args:
        tracks: the tracks of ONE episode, with a ``lane`` column (x along the road, y across).
        references: its ``REFERENCE_SCHEMA`` references; the ``lane_change`` ones are re-timed
            on the new geometry (the others are dropped).
        rng: the random generator.
        params: the augmentation ranges.

    Returns:
        ``(tracks, references, ambiguous)`` of the scenes cut from the episode: ``ambiguous``
        holds the lane changes whose move overlaps a trimmed track but whose crossing lies
        outside it (neither a miss nor a false alarm; ``score_events(ambiguous=…)``).

    Raises:
        ConfigError: more than one episode, or no lane column.
    """
    p = params or AugmentParams()
    if tracks["episode_id"].n_unique() != 1:
        raise ConfigError("augment_episode takes the tracks of one episode")
    if "lane" not in tracks.columns or tracks["lane"].null_count() == tracks.height:
        raise ConfigError("augment_episode needs the tracks' lane column")
    episode = str(tracks["episode_id"][0])
    width = _draw(rng, p.lane_width_m)
    scale = width / p.lane_width
    kx = _draw(rng, p.speed_scale)
    dt = float(np.median(np.diff(np.unique(tracks["t"].to_numpy()))))
    slow = round(_draw(rng, p.slow_s) / 2 / dt)
    lc = references.filter(pl.col("style") == LANE_CHANGE)
    parts = []
    ref_rows: list[dict[str, object]] = []
    for (agent,), part in tracks.sort("agent_id", "frame").group_by(
        ["agent_id"], maintain_order=True
    ):
        agent = str(agent)
        t = part["t"].to_numpy()
        lane = part["lane"].to_numpy()
        offset = _draw(rng, p.offset_lanes) * width
        amp = _draw(rng, p.drift_m)
        period = _draw(rng, p.drift_period_s)
        phase = float(rng.uniform(0.0, 2 * np.pi))
        y = (
            scale * _centred_mean(part["y"].to_numpy(), slow)
            + offset
            + amp * np.sin(2 * np.pi * t / period + phase)
        )
        x = kx * part["x"].to_numpy()
        t_turn = float(rng.uniform(t[0], t[-1])) if rng.uniform() < p.turn_share else np.inf
        seen: list[float] = []
        for r in lc.filter(pl.col("agent_id") == agent).iter_rows(named=True):
            k = int(np.clip(np.searchsorted(t, r["t_ref"]), 1, len(t) - 1))
            before, after = int(lane[max(0, k - 3)]), int(lane[min(len(t) - 1, k + 2)])
            boundary = scale * p.lane_width * 0.5 * (before + after)
            d = (y - boundary) * np.sign(after - before)
            t_ref = _crossing(t, d, r["t_ref"]) if before != after else None
            if t_ref is not None and (
                t_ref > t_turn - TURN_MARGIN_S or any(abs(t_ref - u) < DUPLICATE_S for u in seen)
            ):
                t_ref = None  # run into a turn, or a quick return merged into one crossing
            pre = t[(t < (t_ref or 0.0)) & (d <= -SIDE_M)]
            post = t[(t > (t_ref or np.inf)) & (d >= SIDE_M)]
            if t_ref is not None:
                seen.append(t_ref)
            grow = slow * dt
            ref_rows.append(
                {
                    **r,
                    "t_ref": r["t_ref"] if t_ref is None else t_ref,
                    "t_start": r["t_start"] - grow,
                    "t_end": r["t_end"] + grow,
                    # the crossing is not on this track at all, or the move never reaches
                    # SIDE_M on one side of the boundary
                    HIDDEN: t_ref is None or pre.size == 0 or post.size == 0,
                    VISIBLE: (float(pre[-1]), float(post[0])) if pre.size and post.size else None,
                }
            )
        if np.isfinite(t_turn):
            x, y = _turn(t, x, y, t_turn, _draw(rng, p.turn_radius_m), rng)
        parts.append(part.with_columns(pl.Series("y", y), pl.Series("x", x)))
    moved = pl.concat(parts)
    return _cut_and_bend(moved, ref_rows, episode, rng, p)


def _cut_and_bend(
    tracks: pl.DataFrame,
    ref_rows: list[dict[str, object]],
    episode: str,
    rng: np.random.Generator,
    p: AugmentParams,
) -> tuple[pl.DataFrame, pl.DataFrame, pl.DataFrame]:
    """Steps 4 and 5 of the module docstring."""
    t_all = tracks["t"].to_numpy()
    t0, t1 = float(t_all.min()), float(t_all.max())
    scenes_out = []
    refs_out: list[dict[str, object]] = []
    ambiguous_out: list[dict[str, object]] = []
    start = t0
    k = 0
    while start < t1 - 1.0:
        end = min(t1, start + _draw(rng, p.scene_s))
        scene_id = f"{episode}#{k}"
        cut = tracks.filter((pl.col("t") >= start - 1e-9) & (pl.col("t") <= end + 1e-9))
        kept = []
        for (agent,), part in cut.group_by(["agent_id"], maintain_order=True):
            a = float(part["t"].min()) + float(rng.uniform(0.0, p.trim_s))  # type: ignore[arg-type]
            b = float(part["t"].max()) - float(rng.uniform(0.0, p.trim_s))  # type: ignore[arg-type]
            part = part.filter((pl.col("t") >= a - 1e-9) & (pl.col("t") <= b + 1e-9))
            if part.height < 2:
                continue
            kept.append(part)
            for r in ref_rows:
                if r["agent_id"] != str(agent):
                    continue
                r0, r1 = float(r["t_start"]), float(r["t_end"])  # type: ignore[arg-type]
                row = {k: v for k, v in r.items() if k not in (HIDDEN, VISIBLE)}
                row.update(episode_id=scene_id, t_start=max(a, r0), t_end=min(b, r1))
                seen = r[VISIBLE]
                if not r[HIDDEN] and a <= seen[0] and seen[1] <= b:  # type: ignore[index]
                    refs_out.append(row)
                elif r0 <= b and r1 >= a:
                    ambiguous_out.append(row)
        if kept:
            scene = pl.concat(kept).with_columns(pl.lit(scene_id).alias("episode_id"))
            scenes_out.append(_bend(scene, rng, p))
        start = end
        k += 1
    refs, ambiguous = (
        pl.DataFrame(rows, schema=REFERENCE_SCHEMA) if rows else empty_references()
        for rows in (refs_out, ambiguous_out)
    )
    return pl.concat(scenes_out), refs, ambiguous


def _bend(scene: pl.DataFrame, rng: np.random.Generator, p: AugmentParams) -> pl.DataFrame:
    """Arc, rotation, translation and noise of one scene (step 5)."""
    x = scene["x"].to_numpy()
    y = scene["y"].to_numpy()
    s = x - x.min()
    if rng.uniform() >= p.straight_share:
        radius = _draw(rng, p.curve_radius_m) * (1 if rng.uniform() < 0.5 else -1)
        phi = s / radius
        r = radius - y
        x, y = r * np.sin(phi), radius - r * np.cos(phi)
    else:
        x = s
    angle = float(rng.uniform(0.0, 2 * np.pi))
    c, sn = np.cos(angle), np.sin(angle)
    shift = rng.uniform(-1000.0, 1000.0, size=2)
    sigma = _draw(rng, p.noise_m)
    noise = rng.normal(0.0, sigma, size=(2, x.size)) if sigma > 0 else np.zeros((2, x.size))
    xr = c * x - sn * y + shift[0] + noise[0]
    yr = sn * x + c * y + shift[1] + noise[1]
    stale = [pl.lit(None, dtype=pl.Float64).alias("heading")] if "heading" in scene.columns else []
    return scene.with_columns(
        *stale,
        pl.Series("x", xr),
        pl.Series("y", yr),
        pl.lit(None, dtype=pl.Float64).alias("vx"),
        pl.lit(None, dtype=pl.Float64).alias("vy"),
    )
