"""The graph-relative kinematic lane-change detector (offline decision on ``Signals``).

A lane change is a displacement across the local flow (``Signals.lateral``) at a steady
heading. The decision, per agent run:

1. ``ΔD(t)`` = lateral(t + W/2) − lateral(t − W/2), the lateral displacement over a centred
   window of W (clipped to the track), for every W of ``windows_s`` (short windows for quick
   lane changes, long ones for slow moves; the proposals are merged, see
   ``lane_change_events``). Frames where ``|ΔD| ≥ min_displacement_m``
   form candidate stretches, one per sign; same-sign stretches closer than ``merge_gap_s`` are
   one candidate (one longer than ``max_stretch_s``, unbounded by default, is dropped). A lane
   keeper drifting by less than the threshold never starts one.
2. The candidate's centre is the middle of the frames where ``|ΔD|`` is within
   ``plateau_fraction`` of its maximum (the window then holds the whole move), and the event time
   ``t`` is where the lateral position, smoothed over ± ``smooth_s``, crosses half-way between its
   values at the window's two ends — the boundary crossing of a move from one lane centre to the
   next — interpolated between frames, nearest to the centre.
3. It is a turn, not a lane change, when the agent's heading changes between ± ``turn_span_s``
   about the candidate by more than ``max_turn_deg``, in itself or beyond the flow's own rotation
   (a lane change returns to the flow's heading; a turn leaves it; a highway curve of radius
   ≥ 500 m turns a car at 30 m/s by less than 20° in 6 s; the span starts at its first row
   with a flow direction, which a causal run's first row lacks), or when the heading relative
   to the flow at ``t`` exceeds ``max_rel_heading_deg``. A candidate driven at a mean speed below
   ``min_speed`` (queue creeping, position glitches) is dropped.
4. ``t_start`` / ``t_end`` are the last frames before and after ``t`` where the lateral speed
   toward the target side is still above ``v_on``; ``score`` is ``|ΔD|`` [m] and the peak
   lateral speed decides ``sudden_lane_change`` (``≥ sudden_v_lat``, documented in
   docs/DETECTION.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from stylepredict.detection.flow import span_bounds, window_mean
from stylepredict.detection.schema import LANE_CHANGE, SUDDEN_LANE_CHANGE
from stylepredict.detection.signals import Signals
from stylepredict.errors import ConfigError

#: [s] widths of the displacement windows: lane changes last from about 1 s to 6 s
DEFAULT_WINDOWS_S: tuple[float, ...] = (2.0, 3.0, 4.5)
DEFAULT_MIN_DISPLACEMENT_M = 2.0  # [m] lateral displacement that makes a lane change (~0.6 lane)
DEFAULT_PLATEAU_FRACTION = 0.9  # [-] share of the peak |ΔD| that counts as the plateau
DEFAULT_SMOOTH_S = 0.3  # [s] half-span of the lateral-position smoothing for the crossing time
DEFAULT_MAX_TURN_DEG = 20.0  # [deg] heading change beyond the flow's that makes a turn
HEADING_EDGE_S = 0.5  # [s] headings at the turn span's ends are averaged over this
DEFAULT_TURN_SPAN_S = 3.0  # [s] the heading change is measured over ± this about the candidate
DEFAULT_MAX_REL_HEADING_DEG = 30.0  # [deg] heading off the flow at t that makes a turn
DEFAULT_MIN_SPEED = 2.0  # [m/s] mean speed over the window below which nothing is a lane change
DEFAULT_V_ON = 0.2  # [m/s] lateral speed that bounds the move (t_start, t_end)
DEFAULT_MERGE_GAP_S = 0.6  # [s] same-sign candidate stretches closer than this are one
DEFAULT_SUDDEN_V_LAT = 1.5  # [m/s] peak lateral speed of a sudden lane change


@dataclass(frozen=True)
class LaneChangeParams:
    """Parameters of the lane-change decision (see the module docstring)."""

    windows_s: tuple[float, ...] = DEFAULT_WINDOWS_S
    min_displacement_m: float = DEFAULT_MIN_DISPLACEMENT_M
    plateau_fraction: float = DEFAULT_PLATEAU_FRACTION
    smooth_s: float = DEFAULT_SMOOTH_S
    max_turn_deg: float = DEFAULT_MAX_TURN_DEG
    turn_span_s: float = DEFAULT_TURN_SPAN_S
    max_rel_heading_deg: float = DEFAULT_MAX_REL_HEADING_DEG
    min_speed: float = DEFAULT_MIN_SPEED
    v_on: float = DEFAULT_V_ON
    merge_gap_s: float = DEFAULT_MERGE_GAP_S
    sudden_v_lat: float = DEFAULT_SUDDEN_V_LAT
    #: [s] a candidate stretch longer than this is drift, not a lane change (none by default;
    #: the live detector sets one so that it need not keep an endless stretch's rows)
    max_stretch_s: float = math.inf

    def validate(self) -> LaneChangeParams:
        """Check the parameters.

        Returns:
            self.

        Raises:
            ConfigError: a parameter out of range.
        """
        if not self.max_stretch_s > 0:
            raise ConfigError(f"lane-change max_stretch_s must be > 0, got {self.max_stretch_s}")
        for name, value in vars(self).items():
            if name not in ("windows_s", "max_stretch_s") and not (
                np.isfinite(value) and value >= 0
            ):
                raise ConfigError(f"lane-change {name} must be a finite number ≥ 0, got {value}")
        if not self.windows_s or not all(np.isfinite(w) and w > 0 for w in self.windows_s):
            raise ConfigError(
                f"lane-change windows_s must be positive seconds, got {self.windows_s}"
            )
        if not self.min_displacement_m > 0:
            raise ConfigError("lane-change min_displacement_m must be > 0")
        if not 0 < self.plateau_fraction <= 1:
            raise ConfigError(f"plateau_fraction must be in (0, 1], got {self.plateau_fraction}")
        return self


def _angle(ax: float, ay: float, bx: float, by: float) -> float:
    """Signed angle from vector a to vector b [rad] (NaN if either is undefined)."""
    return float(np.arctan2(ax * by - ay * bx, ax * bx + ay * by))


def _mean_vector(vx: np.ndarray, vy: np.ndarray) -> tuple[float, float]:
    ok = np.isfinite(vx) & np.isfinite(vy)
    if not ok.any():
        return float("nan"), float("nan")
    return float(vx[ok].mean()), float(vy[ok].mean())


def first_finite(values: np.ndarray, lo: int, hi: int) -> int:
    """The first row in ``lo..hi`` where ``values`` is finite (``lo`` if none is)."""
    ok = np.flatnonzero(np.isfinite(values[lo : hi + 1]))
    return lo + int(ok[0]) if ok.size else lo


def _crossing_time(
    t: np.ndarray, d: np.ndarray, lo: int, hi: int, level: float, centre: int
) -> float:
    """Time where ``d`` crosses ``level`` in rows ``lo..hi``, interpolated, nearest ``centre``."""
    seg = d[lo : hi + 1] - level
    sign_change = np.flatnonzero(np.signbit(seg[:-1]) != np.signbit(seg[1:]))
    if sign_change.size == 0:
        return float(t[centre])
    k = sign_change[np.argmin(np.abs(lo + sign_change + 0.5 - centre))]
    a, b = seg[k], seg[k + 1]
    w = a / (a - b) if a != b else 0.0
    return float(t[lo + k] + w * (t[lo + k + 1] - t[lo + k]))


def _stretches(mask: np.ndarray, sign: np.ndarray, run_start: np.ndarray) -> list[list[int]]:
    """Inclusive [start, end] row pairs of the True runs of ``mask`` of one sign and one run."""
    if not mask.any():
        return []
    idx = np.flatnonzero(mask)
    brk = np.ones(len(idx), dtype=bool)
    brk[1:] = (
        (np.diff(idx) != 1)
        | (sign[idx[1:]] != sign[idx[:-1]])
        | (run_start[idx[1:]] != run_start[idx[:-1]])
    )
    starts = np.flatnonzero(brk)
    ends = np.append(starts[1:], len(idx)) - 1
    return [[int(idx[s]), int(idx[e])] for s, e in zip(starts, ends, strict=True)]


def lane_change_events(
    signals: Signals, params: LaneChangeParams | None = None, detector: str = "kinematic"
) -> list[dict[str, Any]]:
    """Lane changes (and the sudden ones among them) as event rows.

    The windows of ``windows_s`` propose lane changes, shortest first: a proposal of a longer
    window W counts only where no lane change of the same agent and direction was already kept
    within ± W/2 of it (a long window adds the slow moves the short ones miss, and does not
    fuse two quick lane changes in a row into one).

    Args:
        signals: the per-frame signals.
        params: the decision parameters.
        detector: the name written in the ``detector`` column.

    Returns:
        Row dicts of the events schema: one ``lane_change`` per detected lane change, and a
        ``sudden_lane_change`` at the same time for those at or above ``sudden_v_lat``.
    """
    p = (params or LaneChangeParams()).validate()
    if len(signals.flow.x) == 0:
        return []
    kept: list[tuple[dict[str, Any], float]] = []
    accepted: dict[tuple[str, str, str], list[float]] = {}
    for window in sorted(p.windows_s):
        fresh = []
        for row, peak in _window_events(signals, p, window, detector):
            key = (row["episode_id"], row["agent_id"], row["direction"])
            reach = max(window / 2, p.merge_gap_s)
            if any(abs(row["t"] - t) < reach for t in accepted.get(key, [])):
                continue
            fresh.append((key, row, peak))
        for key, row, peak in fresh:
            accepted.setdefault(key, []).append(row["t"])
            kept.append((row, peak))
    out: list[dict[str, Any]] = []
    for row, peak in sorted(kept, key=lambda r: (r[0]["episode_id"], r[0]["agent_id"], r[0]["t"])):
        out.append({**row, "style": LANE_CHANGE})
        if peak >= p.sudden_v_lat:
            out.append({**row, "style": SUDDEN_LANE_CHANGE, "score": peak})
    return out


def _window_events(
    signals: Signals, p: LaneChangeParams, window_s: float, detector: str
) -> list[tuple[dict[str, Any], float]]:
    """Lane-change proposals of one displacement window: (row without style, peak v_lat)."""
    f = signals.flow
    half = signals.frames_of(window_s / 2)
    lo, hi = span_bounds(f.run_start, f.run_end, half, signals.causal)
    lat = signals.lateral
    disp = lat[hi] - lat[lo]
    sign = np.sign(disp)
    cand = np.abs(disp) >= p.min_displacement_m
    stretches = _stretches(cand, sign, f.run_start)
    # merge same-sign stretches of one run separated by less than the merge gap
    merged: list[list[int]] = []
    for s, e in stretches:
        if merged:
            _ps, pe = merged[-1]
            gap = (s - pe) * f.dt[s]
            if f.run_start[s] == f.run_start[pe] and sign[s] == sign[pe] and gap < p.merge_gap_s:
                merged[-1][1] = e
                continue
        merged.append([s, e])
    smooth = window_mean(lat, f.run_start, f.run_end, signals.frames_of(p.smooth_s), signals.causal)
    table = signals.table
    t = table["t"].to_numpy()
    episodes = table["episode_id"].to_numpy()
    agents = table["agent_id"].to_numpy()
    turn_lo, turn_hi = span_bounds(
        f.run_start, f.run_end, signals.frames_of(p.turn_span_s), signals.causal
    )
    edge_frames = signals.frames_of(HEADING_EDGE_S)
    max_turn = np.radians(p.max_turn_deg)
    max_rel = np.radians(p.max_rel_heading_deg)
    out: list[tuple[dict[str, Any], float]] = []
    for s, e in merged:
        if (e - s + 1) * f.dt[s] > p.max_stretch_s:
            continue
        mag = np.abs(disp[s : e + 1])
        top = np.flatnonzero(mag >= p.plateau_fraction * mag.max())
        centre = s + round((top[0] + top[-1]) / 2)
        w_lo, w_hi = int(lo[centre]), int(hi[centre])
        if w_hi <= w_lo:
            continue
        span_t = t[w_hi] - t[w_lo]
        along = np.hypot(f.x[w_hi] - f.x[w_lo], f.y[w_hi] - f.y[w_lo])
        if span_t <= 0 or along / span_t < p.min_speed:
            continue
        edge = max(1, int(edge_frames[centre]))
        t_lo, t_hi = int(turn_lo[centre]), int(turn_hi[centre])
        t_lo = first_finite(f.ux, t_lo, t_hi)  # a causal run's first row has no direction yet
        h0 = _mean_vector(f.hx[t_lo : t_lo + edge], f.hy[t_lo : t_lo + edge])
        h1 = _mean_vector(f.hx[t_hi - edge + 1 : t_hi + 1], f.hy[t_hi - edge + 1 : t_hi + 1])
        u0 = (f.ux[t_lo], f.uy[t_lo])
        u1 = (f.ux[t_hi], f.uy[t_hi])
        own_turn = _angle(*h0, *h1)
        turn = own_turn - _angle(*u0, *u1)
        if not np.isfinite(turn) or max(abs(turn), abs(own_turn)) > max_turn:
            continue
        level = 0.5 * (smooth[w_lo] + smooth[w_hi])
        t_event = _crossing_time(t, smooth, w_lo, w_hi, level, centre)
        k = min(w_hi, max(w_lo, int(np.searchsorted(t[w_lo : w_hi + 1], t_event)) + w_lo))
        heading = signals.rel_heading[k]
        if np.isfinite(heading) and abs(heading) > max_rel:
            continue
        direction = 1.0 if disp[centre] > 0 else -1.0
        toward = signals.v_lat * direction
        a = k
        while a > w_lo and toward[a - 1] > p.v_on:
            a -= 1
        b = k
        while b < w_hi and toward[b + 1] > p.v_on:
            b += 1
        peak = float(np.nanmax(toward[a : b + 1]))
        row = {
            "episode_id": episodes[k],
            "agent_id": agents[k],
            "t": t_event,
            "t_start": float(t[a]),
            "t_end": float(t[b]),
            "score": float(abs(disp[centre])),
            "direction": "left" if direction > 0 else "right",
            "detector": detector,
        }
        out.append((row, peak))
    return out
