"""The local flow frame of every agent at every frame, from its neighbours in the traffic graph.

No map is used. An agent's road direction at a frame is the median heading of its graph
neighbours (agents within the radius r) that move (speed above ``moving_speed``) in roughly its
own direction (within ``same_direction_deg``; this leaves out oncoming, crossing and most turning
traffic). A neighbour's heading is the chord of its track over ± ``flow_heading_span_s``, which
its own lane change tilts little. The agent's own direction here is the same long chord of its
own track (``chord_origin``): a steep move of its own (a lane change at walking pace, 3.5 m
across over 12 m, runs 25° off the road at its steepest) tilts that chord less than its
heading, so its traffic stays its traffic. The median (of the angles about that chord) resists
the few neighbours that turn off; the result is smoothed over ``flow_smooth_s`` along the
agent's track. With ``align`` (default) each neighbour's heading is taken where it passes the
agent's current position rather than where it is now (see ``_aligned``): on a curve and before
an intersection this is the road's direction at the agent. With ``self_vote`` (default) the
agent's own long chord is one more vote: with one or two neighbours, one of which changes
lanes, the median then still follows the road. Where an agent has no such neighbour, its own
direction of travel over ``fallback_span_s`` stands in (a chord of its track, which a lane
change tilts only a little).

Headings come from positions (a chord of ± ``heading_span_s``), not from the tracks' velocity
columns: the source's orientation can be off on real data (NGSIM recomputed orientations differ
by up to 0.39 rad between releases) and position noise must reach every signal.

Everything is a vector operation on (x, y), so a rotation or translation of the scene rotates
the frames with it and leaves every signal expressed in them unchanged.

``causal=True`` makes every span one-sided (the past only), so the same computation can run
frame by frame on a live stream.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import polars as pl

from stylepredict.detection._flow_kernels import group_medians
from stylepredict.engine.graph import check_radius, frame_edges, frame_layout
from stylepredict.errors import ConfigError, TracksError
from stylepredict.tracks import conform_tracks, episode_rates

DEFAULT_FLOW_RADIUS_M = 60.0  # [m] graph radius for the flow direction (about 12 car lengths)
DEFAULT_MOVING_SPEED = 1.0  # [m/s] below this an agent has no heading (queued at a signal)
DEFAULT_SAME_DIRECTION_DEG = 20.0  # [deg] neighbours heading further away are other traffic
DEFAULT_HEADING_SPAN_S = 0.5  # [s] half-span of the position chord giving an agent's heading
DEFAULT_FLOW_HEADING_SPAN_S = 3.0  # [s] half-span of the chord of a neighbour's heading
DEFAULT_FLOW_SMOOTH_S = 1.0  # [s] half-span of the temporal mean of the flow direction
DEFAULT_FALLBACK_SPAN_S = 4.0  # [s] half-span of the own-track chord used without neighbours


@dataclass(frozen=True)
class FlowParams:
    """Parameters of the flow frame (see the module docstring)."""

    radius: float = DEFAULT_FLOW_RADIUS_M
    moving_speed: float = DEFAULT_MOVING_SPEED
    same_direction_deg: float = DEFAULT_SAME_DIRECTION_DEG
    heading_span_s: float = DEFAULT_HEADING_SPAN_S
    flow_heading_span_s: float = DEFAULT_FLOW_HEADING_SPAN_S
    flow_smooth_s: float = DEFAULT_FLOW_SMOOTH_S
    fallback_span_s: float = DEFAULT_FALLBACK_SPAN_S
    self_vote: bool = True
    #: measure the neighbours' headings from the agent's own long chord (± flow_heading_span_s)
    #: rather than its heading (± heading_span_s), so that its own steep move does not turn
    #: its traffic away (False: the heading, the control)
    chord_origin: bool = True
    align: bool = True
    causal: bool = False

    def validate(self) -> FlowParams:
        """Check the parameters.

        Returns:
            self.

        Raises:
            ConfigError: a parameter out of range.
        """
        check_radius(self.radius)
        if not 0.0 < self.same_direction_deg < 180.0:
            raise ConfigError(
                f"same_direction_deg must be in (0, 180), got {self.same_direction_deg}"
            )
        for name in (
            "moving_speed",
            "heading_span_s",
            "flow_heading_span_s",
            "flow_smooth_s",
            "fallback_span_s",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be a finite number ≥ 0, got {value}")
        return self


@dataclass(frozen=True)
class FlowFrame:
    """Per-row arrays in agent-major order (episode, agent, frame), one entry per track row.

    Attributes:
        table: the tracks, conformed and sorted by episode, agent, frame.
        run_start, run_end: per row, the first and one-past-last row of its run (an agent's
            consecutive frames; a skipped frame starts a new run).
        dt: per row, the frame step of its episode [s].
        x, y: positions [m].
        hx, hy: the agent's unit heading (NaN where it is not moving).
        speed: the agent's speed from the position chord [m/s].
        ux, uy: the unit flow direction (NaN where neither neighbours nor the own track give one).
        n_flow: the number of neighbours that gave the flow direction at this frame (0: fallback).
        flow_speed: the neighbours' mean speed [m/s] (NaN without neighbours).
        edge_dst, edge_src: every graph edge in both directions, as agent-major rows of the
            same frame (``edge_dst`` ascending).
        episodes, agents: the table's ``episode_id`` and ``agent_id`` as arrays (read them
            here: converting a string column costs milliseconds each time).
    """

    table: pl.DataFrame
    run_start: np.ndarray
    run_end: np.ndarray
    dt: np.ndarray
    x: np.ndarray
    y: np.ndarray
    hx: np.ndarray
    hy: np.ndarray
    speed: np.ndarray
    ux: np.ndarray
    uy: np.ndarray
    n_flow: np.ndarray
    flow_speed: np.ndarray
    edge_dst: np.ndarray
    edge_src: np.ndarray
    episodes: np.ndarray
    agents: np.ndarray


def _runs(df: pl.DataFrame, ep: np.ndarray, ag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row (agent-major order), the bounds of its run of consecutive frames (``ep``,
    ``ag``: the table's episode and agent ids)."""
    n = df.height
    fr = df["frame"].to_numpy().astype(np.int64)
    new = np.ones(n, dtype=bool)
    if n:
        new[1:] = (ep[1:] != ep[:-1]) | (ag[1:] != ag[:-1]) | (fr[1:] != fr[:-1] + 1)
    starts = np.flatnonzero(new)
    ends = np.append(starts[1:], n)
    lengths = ends - starts
    return np.repeat(starts, lengths), np.repeat(ends, lengths)


def span_bounds(
    run_start: np.ndarray, run_end: np.ndarray, half: np.ndarray, causal: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Row bounds ``lo, hi`` (inclusive) of a span around every row, clipped to its run.

    Args:
        run_start, run_end: the run bounds per row.
        half: the half-span per row [frames].
        causal: one-sided (``[i − 2·half, i]``) instead of centred (``[i − half, i + half]``).

    Returns:
        Two int64 arrays.
    """
    i = np.arange(len(run_start), dtype=np.int64)
    if causal:
        lo, hi = i - 2 * half, i
    else:
        lo, hi = i - half, i + half
    return np.maximum(lo, run_start), np.minimum(hi, run_end - 1)


def window_mean(
    values: np.ndarray, run_start: np.ndarray, run_end: np.ndarray, half: np.ndarray, causal: bool
) -> np.ndarray:
    """Mean of ``values`` over each row's span (NaN entries ignored; NaN if all are NaN)."""
    lo, hi = span_bounds(run_start, run_end, half, causal)
    ok = np.isfinite(values)
    csum = np.concatenate([[0.0], np.cumsum(np.where(ok, values, 0.0))])
    ccnt = np.concatenate([[0], np.cumsum(ok)])
    count = ccnt[hi + 1] - ccnt[lo]
    total = csum[hi + 1] - csum[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _chord(
    x: np.ndarray,
    y: np.ndarray,
    dt: np.ndarray,
    run_start: np.ndarray,
    run_end: np.ndarray,
    half: np.ndarray,
    causal: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """Velocity from the position chord over each row's span [m/s] (0 for a one-frame run)."""
    lo, hi = span_bounds(run_start, run_end, half, causal)
    span = (hi - lo) * dt
    with np.errstate(invalid="ignore", divide="ignore"):
        vx = np.where(span > 0, (x[hi] - x[lo]) / span, 0.0)
        vy = np.where(span > 0, (y[hi] - y[lo]) / span, 0.0)
    return vx, vy


def _unit(vx: np.ndarray, vy: np.ndarray, min_norm: float) -> tuple[np.ndarray, np.ndarray]:
    norm = np.hypot(vx, vy)
    ok = norm > min_norm
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(ok, vx / norm, np.nan), np.where(ok, vy / norm, np.nan)


def _aligned(
    src: np.ndarray,
    dst: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    gx: np.ndarray,
    gy: np.ndarray,
    speed: np.ndarray,
    dt: np.ndarray,
    run_start: np.ndarray,
    run_end: np.ndarray,
    params: FlowParams,
) -> np.ndarray:
    """Each neighbour's row at the time it passes (or passed) the agent's current position.

    A neighbour ``s`` metres ahead along its own heading was where the agent is ``s / v`` seconds
    earlier; one behind gets there later (causal: only the past is used, so those keep their
    current row). Its heading then is the road's direction here, on a curve too, and from before
    it turned off at an intersection ahead. A neighbour not tracked at that time gives no vote
    (``-1``).
    """
    with np.errstate(invalid="ignore"):
        ahead = (x[dst] - x[src]) * gx[src] + (y[dst] - y[src]) * gy[src]
        v = np.maximum(speed[src], params.moving_speed)
        shift = np.rint(ahead / (v * dt[src]))
    shift = np.where(np.isfinite(shift), shift, 0).astype(np.int64)
    if params.causal:
        shift = np.minimum(shift, 0)
    row = src + shift
    inside = (row >= run_start[src]) & (row < run_end[src])
    return np.where(inside, row, -1)


def neighbour_origin(
    hx: np.ndarray, hy: np.ndarray, gx: np.ndarray, gy: np.ndarray, params: FlowParams
) -> tuple[np.ndarray, np.ndarray]:
    """The direction each agent's neighbours' headings are measured from: its own long chord
    ``(gx, gy)`` where it has one (``chord_origin``), else its heading ``(hx, hy)`` (copies)."""
    if not params.chord_origin:
        return hx.copy(), hy.copy()
    chord = np.isfinite(gx) & np.isfinite(gy)
    return np.where(chord, gx, hx), np.where(chord, gy, hy)


def check_track_keys(df: pl.DataFrame) -> None:
    """Refuse a row without an episode or agent id: the detectors group by them, and a null
    key would become a track or an episode of its own (columns that are absent are left to the
    schema check).

    Raises:
        TracksError: a null ``episode_id`` or ``agent_id``, naming the first such row.
    """
    for column in ("episode_id", "agent_id"):
        if column not in df.columns or (nulls := df[column].null_count()) == 0:
            continue
        row = df.filter(pl.col(column).is_null()).row(0, named=True)
        ep, ag = row.get("episode_id"), row.get("agent_id")
        raise TracksError(
            f"t = {row.get('t')}: no {column} ({nulls} such row(s)); every row needs one",
            episode_id=None if ep is None else str(ep),
            agent_id=None if ag is None else str(ag),
            field=column,
        )


def _check_positions(df: pl.DataFrame) -> None:
    """Refuse a missing episode or agent id (``check_track_keys``), and a position that is not
    a finite number: it would spread through every running sum of its track (the commands drop
    or refuse such rows when they read a file)."""
    check_track_keys(df)
    for column in ("x", "y"):
        bad = df.filter(~pl.col(column).is_finite().fill_null(False))
        if bad.height:
            row = bad.row(0, named=True)
            raise TracksError(
                f"t = {row['t']}: {row[column]} is not a finite position ({bad.height} such "
                "row(s)); drop or repair them first (the commands' --drop-invalid)",
                episode_id=str(row["episode_id"]),
                agent_id=str(row["agent_id"]),
                field=column,
            )


def flow_frame(tracks: pl.DataFrame, params: FlowParams | None = None) -> FlowFrame:
    """The flow frame of every row of ``tracks``.

    Args:
        tracks: a tracks table (``stylepredict.tracks`` schema).
        params: the flow parameters.

    Returns:
        A ``FlowFrame`` in agent-major row order.

    Raises:
        ConfigError: bad parameters.
        TracksError: a table that breaks the tracks schema.
    """
    params = (params or FlowParams()).validate()
    df = conform_tracks(tracks).sort("episode_id", "agent_id", "frame")
    _check_positions(df)
    n = df.height
    rates = episode_rates(df) if n else {}
    rate: np.ndarray = (
        df["episode_id"].replace_strict(rates, return_dtype=pl.Float64).to_numpy()
        if n
        else np.zeros(0)
    )
    dt = 1.0 / np.asarray(rate, dtype=np.float64)
    episodes, agents = df["episode_id"].to_numpy(), df["agent_id"].to_numpy()
    run_start, run_end = _runs(df, episodes, agents)
    x = df["x"].to_numpy().astype(np.float64)
    y = df["y"].to_numpy().astype(np.float64)

    def frames_of(seconds: float) -> np.ndarray:
        return np.maximum(1, np.rint(seconds / dt)).astype(np.int64)

    vx, vy = _chord(x, y, dt, run_start, run_end, frames_of(params.heading_span_s), params.causal)
    speed = np.hypot(vx, vy)
    hx, hy = _unit(vx, vy, params.moving_speed)
    # a neighbour's heading for the flow: a long chord, which its own lane change tilts little
    lx, ly = _chord(
        x, y, dt, run_start, run_end, frames_of(params.flow_heading_span_s), params.causal
    )
    gx, gy = _unit(lx, ly, params.moving_speed)

    # neighbours' headings: the median of their angles about the agent's own long chord, or
    # its heading where it has no chord (``neighbour_origin``; robust to the few neighbours
    # that turn off or change lanes); an agent with neither takes the neighbours' mean
    # heading as the origin of the angles instead
    count: np.ndarray = np.zeros(n, dtype=np.int64)
    sv: np.ndarray = np.zeros(n)
    mean_x = np.full(n, np.nan)
    mean_y = np.full(n, np.nan)
    all_dst = all_src = np.zeros(0, dtype=np.int64)
    if n:
        layout = frame_layout(df)
        ei, ej = frame_edges(layout, params.radius)
        a, b = layout.order[ei], layout.order[ej]
        dst = np.concatenate([a, b])
        src = np.concatenate([b, a])
        by_dst = np.argsort(dst, kind="stable")
        all_dst, all_src = dst[by_dst], src[by_dst]
        if params.self_vote:  # the agent's own long chord is one more vote (a curve's tangent)
            dst = np.concatenate([dst, np.arange(n)])
            src = np.concatenate([src, np.arange(n)])
        if params.align:
            src = _aligned(src, dst, x, y, gx, gy, speed, dt, run_start, run_end, params)
            dst, src = dst[src >= 0], src[src >= 0]
        moving = np.isfinite(gx[src])
        dst, src = dst[moving], src[moving]
        ox, oy = neighbour_origin(hx, hy, gx, gy, params)
        still = ~np.isfinite(ox)
        if still.any() and dst.size:
            mx = np.bincount(dst, weights=gx[src], minlength=n)
            my = np.bincount(dst, weights=gy[src], minlength=n)
            ux0, uy0 = _unit(mx, my, 1e-9)
            ox = np.where(still, ux0, ox)
            oy = np.where(still, uy0, oy)
        ang = np.arctan2(
            ox[dst] * gy[src] - oy[dst] * gx[src], ox[dst] * gx[src] + oy[dst] * gy[src]
        )
        keep = np.abs(ang) <= np.radians(params.same_direction_deg)
        dst, src, ang = dst[keep], src[keep], ang[keep]
        count = np.bincount(dst, minlength=n).astype(np.int64)
        sv = np.bincount(dst, weights=speed[src], minlength=n)
        if dst.size:
            has = count > 0
            med = group_medians(
                np.ascontiguousarray(dst, np.int64), np.ascontiguousarray(ang, np.float64), n
            )
            c, s_ = np.cos(med), np.sin(med)
            mean_x = np.where(has, ox * c - oy * s_, np.nan)
            mean_y = np.where(has, ox * s_ + oy * c, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        flow_speed = np.where(count > 0, sv / np.maximum(count, 1), np.nan)
    smooth = frames_of(params.flow_smooth_s)
    mean_x = window_mean(mean_x, run_start, run_end, smooth, params.causal)
    mean_y = window_mean(mean_y, run_start, run_end, smooth, params.causal)
    ux, uy = _unit(mean_x, mean_y, 1e-6)
    fx, fy = _chord(x, y, dt, run_start, run_end, frames_of(params.fallback_span_s), params.causal)
    fux, fuy = _unit(fx, fy, params.moving_speed)
    missing = ~np.isfinite(ux)
    ux = np.where(missing, fux, ux)
    uy = np.where(missing, fuy, uy)
    return FlowFrame(
        table=df,
        run_start=run_start,
        run_end=run_end,
        dt=dt,
        x=x,
        y=y,
        hx=hx,
        hy=hy,
        speed=speed,
        ux=ux,
        uy=uy,
        n_flow=count,
        flow_speed=flow_speed,
        edge_dst=all_dst,
        edge_src=all_src,
        episodes=episodes,
        agents=agents,
    )
