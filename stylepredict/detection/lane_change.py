"""The graph-relative kinematic lane-change detector (offline decision on ``Signals``).

A lane change is a sustained lateral move across the local flow (``Signals.v_lat``) at a steady
heading. The decision, per agent run:

1. The lateral speed, smoothed over ± ``smooth_s``, is *on* where it is at least ``v_on`` toward
   one side; same-sign on-stretches closer than ``merge_gap_s`` are one candidate move.
2. The move's lateral displacement ``D`` (the lateral speed integrated over the stretch: lateral
   speed × duration) must reach ``min_displacement_m``. A move cut by the start or end of its
   track (its stretch touches the run's first or last ``edge_s``) shows only its visible part:
   it counts when that part reaches ``min_censored_displacement_m`` and its peak lateral speed
   ``min_censored_peak``. A lane keeper drifting in a wide lane stays below both.
3. A stretch that holds two moves (two lane changes the same way, back to back) is split at its
   deepest interior dip of lateral speed when that dip is below ``split_fraction`` of the
   smaller of the two peaks about it and both parts are moves by step 2. A merged stretch
   longer than ``max_stretch_s`` (unbounded by default) is drift, not a lane change: it is
   dropped (the live detector sets a bound so that it need not keep an endless stretch's rows).
4. The event time ``t`` blends the half-displacement point of the move (where the smoothed
   lateral position crosses half-way between its ends: the boundary crossing of a
   centre-to-centre move) and the moment of peak lateral speed:
   ``t = t_half + peak_weight · (t_peak − t_half)``; for a censored move, whose visible half-way
   point is biased toward the track's edge, the weight is ``censored_peak_weight``.
5. It is a turn, not a lane change, when the agent's heading changes between ± ``turn_span_s``
   about ``t`` by more than ``max_turn_deg``, in itself or beyond the flow's own rotation (a lane
   change returns to the flow's heading; a turn leaves it; the span starts at its first row with a
   flow direction, which a causal run's first row lacks), or, where the run's start or end cuts the
   span (a causal span always ends at ``t``), when the heading relative to the flow at ``t``
   exceeds ``max_rel_heading_deg``: a whole span shows whether the heading returns, and a lane
   change of slow traffic crosses the flow 30–50° off it. A move driven at a mean speed below
   ``min_speed`` is dropped (queue shuffling, position glitches) unless it is a *crawl*: its chord
   from first to last row runs within ``crawl_course_deg`` of the flow (a lane change in
   stop-and-go traffic still drives forward to move across). Where the run's start or end cuts the
   span and that end's heading window reaches into the move, the heading change cannot tell a lane
   change from a turn; with a learned lane model (step 7), in a confident group and an episode
   without crossing traffic (``LaneModel.crossing``), such a span is read against the learned road
   instead: a turn when either end leaves the group, or drives off ``road_heading`` by more than
   ``max_rel_heading_deg`` at an end inside the move or more than ``max_turn_deg`` at the other
   end, or the heading off the flow at ``t`` exceeds ``max_rel_heading_deg``.
6. ``t_start`` / ``t_end`` are the stretch's ends; ``score`` is ``|D|`` [m] and the peak lateral
   speed decides ``sudden_lane_change`` (``≥ sudden_v_lat``, documented in docs/DETECTION.md).

7. With a learned lane model (``stylepredict.detection.lanes``, the ``lanes`` detector; offline
   only) and where the agent's group has confident lanes, a move is decided on them: its
   smoothed offset ``d`` is read ``settle_s`` before and after it; a move that stays inside one
   learned lane is drift, not a lane change; a move into another lane is one lane change per
   learned boundary crossed, timed where ``d`` crosses that boundary (nearest the peak lateral
   speed), and counts with a displacement of only ``min_crossing_displacement_m`` when it
   *settles*: ``d`` at least ``settle_m`` on the origin side before and on the target side
   after. Where ``d`` lies outside the learned lanes, or the lanes are not confident, steps 2–4
   decide as without the model. The turn veto and minimum speed (steps 5–6) apply either way.
8. With confident lanes, a change of *held* lane is a lane change even where step 1 found no
   move (a slow move below ``v_on``, or one whose lateral speed noise breaks into pieces): a
   stretch of at least ``hold_s`` holds a lane where ``d`` stays at least ``hold_m`` from every
   inner boundary and the vehicle drives along the learned road: the circular mean of its
   heading off ``road_heading`` over the stretch (rows without a heading, queued, left out)
   within ``steady_heading_deg``. Between two consecutive held stretches in different lanes of
   one group there is one lane change per boundary crossed, timed where ``d`` crosses it in
   the move's direction (nearest the middle of the gap). The gap, read ``settle_s`` beyond
   each end, must hold a displacement across the flow of ``min_crossing_displacement_m``
   toward the new lane (the flow frame agrees with the road frame), and the mean speed of step
   5; the turn veto does not apply: lane keeping along the road on both sides is what a turn
   lacks (a turn ends off the road's heading or out of the group), and the veto took the sharp
   lane changes of slow traffic, up to 30–50° off the flow, for turns. A step 2–7 event of the
   same run and side whose time lies inside that gap crossed the same boundary: it stands,
   and the held-lane change is not added again.
9. Offline, a lane change whose path most vehicles passing the same place also drive is the
   road's (an on-ramp converging on the carriageway, a lane shift, a curve at a track's end),
   not a lane change: ``stylepredict.detection.road_paths``. Causal signals skip it.

Steps 2–6 read only the rows of one merged stretch and the turn span before it
(``stretch_decisions`` on a ``StretchRows``), so the live detector makes the same decision on
a closed stretch's rows.

The default thresholds were chosen on augmented simulator episodes (``stylepredict.detection.
devset``: truncated tracks, off-centre drivers, lanes 3.5–4.5 m wide, slowed moves, curves,
position noise), never on real data.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from stylepredict.detection.flow import span_bounds, window_mean
from stylepredict.detection.lanes import LaneModel, Lanes
from stylepredict.detection.road_paths import RoadPathParams, RoadPaths, path_rows
from stylepredict.detection.schema import LANE_CHANGE, SUDDEN_LANE_CHANGE
from stylepredict.detection.signals import Signals
from stylepredict.errors import ConfigError

DEFAULT_V_ON = 0.25  # [m/s] lateral speed toward one side that makes a frame part of a move
DEFAULT_SMOOTH_S = 0.3  # [s] half-span of the lateral-speed and lateral-position smoothing
DEFAULT_MERGE_GAP_S = 0.6  # [s] same-sign on-stretches closer than this are one move
DEFAULT_MIN_DISPLACEMENT_M = 1.5  # [m] lateral displacement of a whole move (~0.4 lane)
DEFAULT_MIN_CENSORED_DISPLACEMENT_M = 1.5  # [m] visible displacement of a move cut by the track
DEFAULT_MIN_CENSORED_PEAK = 0.4  # [m/s] peak lateral speed of a move cut by the track
DEFAULT_EDGE_S = 0.3  # [s] a stretch this close to a run's first or last frame is censored
DEFAULT_SPLIT_FRACTION = 0.5  # [-] a dip below this share of the smaller peak splits a stretch
DEFAULT_PEAK_WEIGHT = 0.75  # [-] weight of the peak-speed moment in the event time
DEFAULT_CENSORED_PEAK_WEIGHT = 0.5  # [-] the same for a move cut by the track
PEAK_PLATEAU = 0.95  # [-] share of the peak lateral speed that still counts as the peak
DEFAULT_MAX_TURN_DEG = 20.0  # [deg] heading change beyond the flow's that makes a turn
HEADING_EDGE_S = 0.5  # [s] headings at the turn span's ends are averaged over this
DEFAULT_TURN_SPAN_S = 3.0  # [s] the heading change is measured over ± this about the event
DEFAULT_MAX_REL_HEADING_DEG = 30.0  # [deg] heading off the flow at t: a turn, on a cut span
DEFAULT_MIN_SPEED = 2.0  # [m/s] mean speed over the move below which it must be a crawl's
DEFAULT_CRAWL_COURSE_DEG = DEFAULT_MAX_REL_HEADING_DEG  # [deg] a crawl's course off the flow
DEFAULT_SUDDEN_V_LAT = 1.5  # [m/s] peak lateral speed of a sudden lane change


@dataclass(frozen=True)
class LaneChangeParams:
    """Parameters of the lane-change decision (see the module docstring)."""

    v_on: float = DEFAULT_V_ON
    smooth_s: float = DEFAULT_SMOOTH_S
    merge_gap_s: float = DEFAULT_MERGE_GAP_S
    min_displacement_m: float = DEFAULT_MIN_DISPLACEMENT_M
    min_censored_displacement_m: float = DEFAULT_MIN_CENSORED_DISPLACEMENT_M
    min_censored_peak: float = DEFAULT_MIN_CENSORED_PEAK
    edge_s: float = DEFAULT_EDGE_S
    split_fraction: float = DEFAULT_SPLIT_FRACTION
    peak_weight: float = DEFAULT_PEAK_WEIGHT
    censored_peak_weight: float = DEFAULT_CENSORED_PEAK_WEIGHT
    max_turn_deg: float = DEFAULT_MAX_TURN_DEG
    turn_span_s: float = DEFAULT_TURN_SPAN_S
    max_rel_heading_deg: float = DEFAULT_MAX_REL_HEADING_DEG
    min_speed: float = DEFAULT_MIN_SPEED
    #: [deg] a move slower than ``min_speed`` still counts when its course (the chord from its
    #: first to its last row) stays within this angle of the flow; 0: never
    crawl_course_deg: float = DEFAULT_CRAWL_COURSE_DEG
    sudden_v_lat: float = DEFAULT_SUDDEN_V_LAT
    #: [s] a merged candidate stretch longer than this is drift, not a lane change (none by
    #: default; the live detector sets one so that it need not keep an endless stretch's rows)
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
            if name != "max_stretch_s" and not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"lane-change {name} must be a finite number ≥ 0, got {value}")
        if not (self.min_displacement_m > 0 and self.min_censored_displacement_m > 0):
            raise ConfigError("lane-change displacement thresholds must be > 0")
        if not self.v_on > 0:
            raise ConfigError("lane-change v_on must be > 0")
        for name in ("peak_weight", "censored_peak_weight", "split_fraction"):
            if getattr(self, name) > 1:
                raise ConfigError(
                    f"lane-change {name} must be in [0, 1], got {getattr(self, name)}"
                )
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


@dataclass(frozen=True)
class StretchRows:
    """Consecutive rows of agent runs with what the per-stretch decision reads.

    Every array has one entry per row; row indices (``run_start``, ``turn_lo``, …) index these
    arrays and may lie outside them where the arrays hold only a slice of a longer run (the live
    detector passes the rows it keeps).

    Attributes:
        t: time [s].
        v: lateral speed smoothed over ``smooth_s`` [m/s].
        lateral: lateral position smoothed over ``smooth_s`` [m].
        x, y: position [m].
        hx, hy: own heading (unit vector; NaN where undefined).
        ux, uy: flow direction (unit vector; NaN where undefined).
        rel_heading: heading relative to the flow [rad].
        dt: frame step [s].
        run_start, run_end: the row's run, first row and one past its last.
        turn_lo, turn_hi: the turn span about the row (inclusive).
        heading_edge: frames over which the headings at the turn span's ends are averaged.
        censor_edge: frames of ``edge_s`` (a stretch this close to a run's end is censored).
        lanes: the learned lane model (``stylepredict.detection.lanes``) of these rows, offline
            only (its row indices are the rows'); None decides without it.
    """

    t: np.ndarray
    v: np.ndarray
    lateral: np.ndarray
    x: np.ndarray
    y: np.ndarray
    hx: np.ndarray
    hy: np.ndarray
    ux: np.ndarray
    uy: np.ndarray
    rel_heading: np.ndarray
    dt: np.ndarray
    run_start: np.ndarray
    run_end: np.ndarray
    turn_lo: np.ndarray
    turn_hi: np.ndarray
    heading_edge: np.ndarray
    censor_edge: np.ndarray
    lanes: LaneModel | None = None

    @classmethod
    def from_signals(
        cls, signals: Signals, p: LaneChangeParams, lanes: LaneModel | None = None
    ) -> StretchRows:
        """The rows of a whole signals table.

        Args:
            signals: the per-frame signals.
            p: the decision parameters (``smooth_s``, ``turn_span_s``, ``edge_s``).
            lanes: the learned lane model of the same rows (None: decide without lanes).

        Returns:
            The ``StretchRows`` of every row.
        """
        f = signals.flow
        smooth = signals.frames_of(p.smooth_s)
        lo, hi = span_bounds(
            f.run_start, f.run_end, signals.frames_of(p.turn_span_s), signals.causal
        )
        return cls(
            t=signals.table["t"].to_numpy(),
            v=window_mean(signals.v_lat, f.run_start, f.run_end, smooth, signals.causal),
            lateral=window_mean(signals.lateral, f.run_start, f.run_end, smooth, signals.causal),
            x=f.x,
            y=f.y,
            hx=f.hx,
            hy=f.hy,
            ux=f.ux,
            uy=f.uy,
            rel_heading=signals.rel_heading,
            dt=f.dt,
            run_start=f.run_start,
            run_end=f.run_end,
            turn_lo=lo,
            turn_hi=hi,
            heading_edge=signals.frames_of(HEADING_EDGE_S),
            censor_edge=signals.frames_of(p.edge_s),
            lanes=lanes,
        )


class TurnVeto:
    """Step 5 of the module docstring: whether a lateral move at a row is a turn.

    Args:
        signals: the per-frame signals.
        turn_span_s: the heading change is measured over ± this about the row [s].
        max_turn_deg: heading change (own, or beyond the flow's) that makes a turn [deg].
        max_rel_heading_deg: heading off the flow at the row that makes a turn where the turn
            span is cut (by the run's start or end, or causal): a whole span shows whether the
            heading comes back, a cut one does not [deg].
    """

    def __init__(
        self,
        signals: Signals,
        turn_span_s: float = DEFAULT_TURN_SPAN_S,
        max_turn_deg: float = DEFAULT_MAX_TURN_DEG,
        max_rel_heading_deg: float = DEFAULT_MAX_REL_HEADING_DEG,
    ) -> None:
        f = signals.flow
        self.hx, self.hy, self.ux, self.uy = f.hx, f.hy, f.ux, f.uy
        self.rel_heading = signals.rel_heading
        self.lo, self.hi = span_bounds(
            f.run_start, f.run_end, signals.frames_of(turn_span_s), signals.causal
        )
        self.edge = signals.frames_of(HEADING_EDGE_S)
        self.max_turn = np.radians(max_turn_deg)
        self.max_rel = np.radians(max_rel_heading_deg)
        self.road: LaneModel | None = None
        self.half = signals.frames_of(turn_span_s)  # a whole span's half [frames]

    @classmethod
    def of_rows(cls, rows: StretchRows, p: LaneChangeParams) -> TurnVeto:
        """The veto over ``rows`` with the thresholds of ``p``."""
        veto = cls.__new__(cls)
        veto.hx, veto.hy, veto.ux, veto.uy = rows.hx, rows.hy, rows.ux, rows.uy
        veto.rel_heading = rows.rel_heading
        veto.lo, veto.hi = rows.turn_lo, rows.turn_hi
        veto.edge = rows.heading_edge
        veto.max_turn = np.radians(p.max_turn_deg)
        veto.max_rel = np.radians(p.max_rel_heading_deg)
        veto.road = rows.lanes
        veto.half = np.maximum(1, np.rint(p.turn_span_s / rows.dt)).astype(np.int64)
        return veto

    def rejects(self, k: int, move: tuple[int, int] | None = None) -> bool:
        """True when the agent at row ``k`` is turning (or its heading is undefined).

        ``move`` (its first and last rows) lets a span whose cut end lies inside the move be
        read against the learned road (``_off_the_road``)."""
        hx, hy, ux, uy = self.hx, self.hy, self.ux, self.uy
        edge = max(1, int(self.edge[k]))
        t_lo, t_hi = int(self.lo[k]), int(self.hi[k])
        half = int(self.half[k])
        t_lo = first_finite(ux, t_lo, t_hi)  # a causal run's first row has no direction yet
        # the run's start or end (the track's, or a gap in it) cuts the span, and so do rows
        # without a flow direction at its start: the heading before the move is not seen
        cut_start, cut_end = k - t_lo < half, t_hi - k < half
        if t_hi - t_lo + 1 < edge:
            # too short a span for a heading at each end (a causal span at its run's start):
            # the heading change is undefined, and the windows would read rows of other runs
            return True
        road = self.road
        if move is not None and road is not None and road.key[k] >= 0 and not road.crossing[k]:
            # a cut end whose heading window reaches into the move
            in_start = cut_start and t_lo + edge - 1 >= move[0]
            in_end = cut_end and t_hi - edge + 1 <= move[1]
            if in_start or in_end:
                return self._off_the_road(road, k, (t_lo, t_hi), edge, (in_start, in_end))
        h0 = _mean_vector(hx[t_lo : t_lo + edge], hy[t_lo : t_lo + edge])
        h1 = _mean_vector(hx[t_hi - edge + 1 : t_hi + 1], hy[t_hi - edge + 1 : t_hi + 1])
        own_turn = _angle(*h0, *h1)
        turn = own_turn - _angle(ux[t_lo], uy[t_lo], ux[t_hi], uy[t_hi])
        if not np.isfinite(turn) or max(abs(turn), abs(own_turn)) > self.max_turn:
            return True
        if not (cut_start or cut_end):
            # the whole span shows whether the heading comes back: a lane change of slow
            # traffic crosses the flow 30-50 deg off it and returns, a turn does not return
            return False
        heading = self.rel_heading[k]
        return bool(np.isfinite(heading) and abs(heading) > self.max_rel)

    def _off_the_road(
        self,
        road: LaneModel,
        k: int,
        span: tuple[int, int],
        edge: int,
        inside: tuple[bool, bool],
    ) -> bool:
        """The veto of a span whose cut end lies inside the move, in a group with confident
        learned lanes and no crossing traffic in the episode (``LaneModel.crossing``).

        There a lane change's own heading is off the flow as much as a turn's: the heading
        change between the span's ends cannot tell them apart. The learned road can: a turn
        leaves the event row's group at an end of the span, or drives off the road's direction
        (``road_heading``) by more than ``max_rel`` at an end inside the move, or by more than
        ``max_turn`` at an end outside it (``inside`` says which are inside); a lane change
        stays in the group, along the road outside its move. The heading off the flow at
        ``k`` is checked as for a whole span.
        """
        heading = self.rel_heading[k]
        if np.isfinite(heading) and abs(heading) > self.max_rel:
            return True
        for a, in_move in zip((span[0], span[1] - edge + 1), inside, strict=True):
            b = a + edge
            if (road.key[a:b] != road.key[k]).any():
                return True
            hx, hy = _mean_vector(self.hx[a:b], self.hy[a:b])
            rx, ry = _mean_vector(np.cos(road.road_heading[a:b]), np.sin(road.road_heading[a:b]))
            off = _angle(rx, ry, hx, hy)
            if not np.isfinite(off) or abs(off) > (self.max_rel if in_move else self.max_turn):
                return True
        return False


def _crossing_time(
    t: np.ndarray,
    d: np.ndarray,
    lo: int,
    hi: int,
    level: float,
    centre: int,
    toward: float = 0.0,
) -> float:
    """Time where ``d`` crosses ``level`` in rows ``lo..hi``, interpolated, nearest ``centre``.

    ``toward`` > 0 (< 0) takes only upward (downward) crossings, where any exist; 0 takes both.
    Rows where ``d`` is NaN (undefined: a queued row's, say) are skipped: a crossing between
    the finite rows about them is interpolated across them.
    """
    rows = lo + np.flatnonzero(np.isfinite(d[lo : hi + 1]))
    seg = d[rows] - level
    if seg.size < 2:
        return float(t[centre])
    sign_change = np.flatnonzero(np.signbit(seg[:-1]) != np.signbit(seg[1:]))
    if toward != 0.0:
        way = sign_change[(seg[sign_change + 1] - seg[sign_change]) * toward > 0]
        sign_change = way if way.size else sign_change
    if sign_change.size == 0:
        return float(t[centre])
    k = sign_change[np.argmin(np.abs(0.5 * (rows[sign_change] + rows[sign_change + 1]) - centre))]
    a, b = seg[k], seg[k + 1]
    w = a / (a - b) if a != b else 0.0
    return float(t[rows[k]] + w * (t[rows[k + 1]] - t[rows[k]]))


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


@dataclass(frozen=True)
class _Move:
    """One candidate lateral move: inclusive rows, sign, censoring."""

    a: int
    b: int
    sign: float
    censored: bool


class _MoveFinder:
    """Candidate moves (steps 1–3 of the module docstring) over a ``StretchRows``."""

    def __init__(self, rows: StretchRows, p: LaneChangeParams) -> None:
        self.p = p
        self.run_start = rows.run_start
        self.run_end = rows.run_end
        self.dt = rows.dt
        self.t = rows.t
        self.v = rows.v
        self.v0 = np.nan_to_num(rows.v)  # NaN (no speed) as 0, converted once for every slice
        self.edge = rows.censor_edge

    def displacement(self, a: int, b: int) -> float:
        """Lateral displacement over rows a..b: the lateral speed integrated over the stretch."""
        return float(np.sum(self.v0[a : b + 1] * self.dt[a : b + 1]))

    def is_move(self, a: int, b: int, censored: bool) -> bool:
        """Whether rows a..b hold enough lateral displacement to be a lane change."""
        d = abs(self.displacement(a, b))
        if d >= self.p.min_displacement_m:
            return True
        peak = float(np.nanmax(np.abs(self.v[a : b + 1])))
        return (
            censored
            and d >= self.p.min_censored_displacement_m
            and peak >= self.p.min_censored_peak
        )

    def censored(self, a: int, b: int) -> bool:
        """Whether the stretch touches the first or last frames of its run."""
        return bool(a - self.run_start[a] < self.edge[a] or self.run_end[b] - 1 - b < self.edge[b])

    def split(self, a: int, b: int, sign: float) -> list[_Move]:
        """The moves of stretch a..b, split at deep dips of lateral speed (step 3)."""
        mag = np.abs(self.v0[a : b + 1])
        n = len(mag)
        if n >= 5:
            interior = np.arange(1, n - 1)
            dips = interior[
                (mag[interior] <= mag[interior - 1]) & (mag[interior] <= mag[interior + 1])
            ]
            for k in dips[np.argsort(mag[dips])]:
                left, right = mag[:k].max(), mag[k + 1 :].max()
                if mag[k] >= self.p.split_fraction * min(left, right):
                    break
                m = a + int(k)
                ca, cb = self.censored(a, m), self.censored(m, b)
                if self.is_move(a, m, ca) and self.is_move(m, b, cb):
                    return self.split(a, m, sign) + self.split(m, b, sign)
        return [_Move(a, b, sign, self.censored(a, b))]

    def merged(self) -> list[tuple[int, int]]:
        """The merged candidate stretches (step 1), those over ``max_stretch_s`` dropped."""
        v = self.v0
        sign = np.sign(v)
        stretches = _stretches(np.abs(v) >= self.p.v_on, sign, self.run_start)
        merged: list[list[int]] = []
        for s, e in stretches:
            if merged:
                pe = merged[-1][1]
                gap = (s - pe) * self.dt[s]
                same = self.run_start[s] == self.run_start[pe] and sign[s] == sign[pe]
                if same and gap < self.p.merge_gap_s:
                    merged[-1][1] = e
                    continue
            merged.append([s, e])
        return [(s, e) for s, e in merged if not (e - s + 1) * self.dt[s] > self.p.max_stretch_s]


@dataclass(frozen=True)
class StretchEvent:
    """A lane change decided on one merged stretch (steps 2–7 of the module docstring) or on a
    change of held lane (step 8).

    Attributes:
        k: the row of the event time (index into the ``StretchRows``).
        t, t_start, t_end: event time and the move's first and last row's times, widened to hold
            ``t`` [s].
        score: the move's lateral displacement ``|D|`` [m].
        direction: ``left`` or ``right``.
        peak: the peak lateral speed toward the move's side [m/s].
    """

    k: int
    t: float
    t_start: float
    t_end: float
    score: float
    direction: str
    peak: float


def _peak_time(toward: np.ndarray, t: np.ndarray, a: int) -> float:
    """The middle of the frames within ``PEAK_PLATEAU`` of the peak speed toward the side."""
    peak = float(toward.max())
    top = np.flatnonzero(toward >= peak - (1.0 - PEAK_PLATEAU) * abs(peak))
    return 0.5 * (float(t[a + top[0]]) + float(t[a + top[-1]]))


def _crawl(along: float, displacement: float, p: LaneChangeParams) -> bool:
    """A slow move that is a lane change's shape: its chord of length ``along`` [m] runs within
    ``crawl_course_deg`` of the flow while it moves ``displacement`` [m] across it.

    A lane change at a crawl (stop-and-go traffic) keeps the shape of a lane change: the
    vehicle must drive forward to move across, so its course stays near the flow. Queue
    shuffling and position glitches of a standing vehicle move it across with little or no
    progress along the road."""
    if p.crawl_course_deg <= 0:
        return False
    return displacement <= along * math.sin(math.radians(min(p.crawl_course_deg, 90.0)))


def _move_event(
    rows: StretchRows,
    finder: _MoveFinder,
    veto: TurnVeto | None,
    mv: _Move,
    p: LaneChangeParams,
    t_crossing: float | None = None,
) -> StretchEvent | None:
    """Steps 4–6 on one move: its event, or None when it is too slow or a turn.

    ``t_crossing`` (the learned boundary's crossing) replaces the blended event time; without a
    ``veto`` (a change of held lane, step 8) no move is a turn.
    """
    a, b, t = mv.a, mv.b, rows.t
    span_t = t[b] - t[a]
    along = np.hypot(rows.x[b] - rows.x[a], rows.y[b] - rows.y[a])
    displacement = abs(finder.displacement(a, b))
    if span_t <= 0 or (along / span_t < p.min_speed and not _crawl(along, displacement, p)):
        return None
    toward = finder.v0[a : b + 1] * mv.sign
    # the peak moment: the middle of the frames within PEAK_PLATEAU of the peak speed (a
    # flat-topped speed profile has no single argmax that survives rounding)
    t_peak = _peak_time(toward, t, a)
    if t_crossing is None:
        level = 0.5 * (rows.lateral[a] + rows.lateral[b])
        t_half = _crossing_time(t, rows.lateral, a, b, level, (a + b) // 2)
        weight = p.censored_peak_weight if mv.censored else p.peak_weight
        t_event = t_half + weight * (t_peak - t_half)
    else:
        t_event = t_crossing
    k = min(b, max(a, a + int(np.searchsorted(t[a : b + 1], t_event))))
    if veto is not None and veto.rejects(k, (a, b)):
        return None
    return StretchEvent(
        k=k,
        t=t_event,
        # the interval holds its moment: a learned boundary's crossing may lie in the
        # settle_s read beyond the move
        t_start=min(float(t[a]), t_event),
        t_end=max(float(t[b]), t_event),
        score=displacement,
        direction="left" if mv.sign > 0 else "right",
        peak=float(toward.max()),
    )


def _lane_events(
    rows: StretchRows,
    finder: _MoveFinder,
    veto: TurnVeto,
    mv: _Move,
    p: LaneChangeParams,
    model: LaneModel,
    lanes: Lanes,
) -> list[StretchEvent] | None:
    """Step 7 of the module docstring: the move decided on the learned lanes.

    Returns:
        The move's lane changes (one per learned boundary crossed), ``[]`` for a move that
        stays inside one learned lane, or None where the lanes cannot decide (the offset is
        outside the learned lanes, or it disagrees with the move's side).
    """
    lp = model.params
    d = model.d
    a, b = mv.a, mv.b
    displacement = abs(finder.displacement(a, b))
    if displacement < min(lp.min_crossing_displacement_m, p.min_displacement_m):
        return None  # too small a move either way (the decision without lanes drops it too)
    settle = max(1, round(lp.settle_s / float(rows.dt[a])))
    a0 = max(int(rows.run_start[a]), a - settle)
    b1 = min(int(rows.run_end[b]) - 1, b + settle)
    da, db = float(d[a0]), float(d[b1])
    la, lb = lanes.lane_of(da), lanes.lane_of(db)
    if la is None or lb is None:
        return None
    if la == lb:
        return []  # drift inside one learned lane
    if (lb - la) * mv.sign < 0:
        return None
    lo, hi = min(la, lb), max(la, lb)
    crossed = lanes.boundaries[lo + 1 : hi + 1]
    settled = bool(
        np.all((db - crossed) * mv.sign >= lp.settle_m)
        and np.all((crossed - da) * mv.sign >= lp.settle_m)
    )
    if not (
        displacement >= p.min_displacement_m
        or (settled and displacement >= lp.min_crossing_displacement_m)
    ):
        return None
    toward = finder.v0[a : b + 1] * mv.sign
    centre = a + int(np.argmax(toward))
    out: list[StretchEvent] = []
    for level in crossed:
        t_cross = _crossing_time(rows.t, d, a0, b1, float(level), centre)
        event = _move_event(rows, finder, veto, mv, p, t_crossing=t_cross)
        if event is not None:
            out.append(event)
    return out


def _held_stretches(
    d: np.ndarray, off: np.ndarray, lanes: Lanes, hold_m: float, max_off: float, min_rows: int
) -> list[tuple[int, int, int]]:
    """``(first, last, lane)`` of the stretches of ``d`` that hold one learned lane.

    A row is in lane ``i`` where ``d`` lies in it at least ``hold_m`` from every inner boundary
    and no more than a lane width outside the outermost lanes; a stretch of such rows holds the
    lane when it has ``min_rows`` and is driven along the road: the circular mean of ``off``
    (the heading off the road's; NaN: no heading) over the stretch within ``max_off``."""
    inner = lanes.boundaries[1:-1]
    lane = np.searchsorted(inner, d)
    dist = np.min(np.abs(d[:, None] - inner[None, :]), axis=1)
    on_road = (d >= lanes.boundaries[0] - lanes.width) & (d <= lanes.boundaries[-1] + lanes.width)
    held = np.isfinite(d) & on_road & (dist >= hold_m)
    out: list[tuple[int, int, int]] = []
    for a, b in _stretches(held, lane, np.zeros(d.size, dtype=np.int64)):
        if b - a + 1 < min_rows:
            continue
        o = off[a : b + 1]
        o = o[np.isfinite(o)]
        if o.size and abs(float(np.angle(np.exp(1j * o).mean()))) > max_off:
            continue
        out.append((int(a), int(b), int(lane[a])))
    return out


def lane_flip_events(
    rows: StretchRows, finder: _MoveFinder, p: LaneChangeParams, model: LaneModel
) -> list[StretchEvent]:
    """Step 8 of the module docstring: the changes of held learned lane, as lane changes.

    Per agent run and stretch of one confident direction group, the stretches that hold one
    lane driving along the road (``_held_stretches``); between two consecutive ones in
    different lanes, one lane change per boundary crossed, timed where ``d`` crosses it
    (nearest the middle of the gap), with the displacement check and the minimum speed (no turn
    veto: see step 8).
    """
    lp = model.params
    out: list[StretchEvent] = []
    if lp.hold_m <= 0:
        return out
    max_off = np.radians(lp.steady_heading_deg)  # a held lane is driven along the road
    key = model.key
    for s0, s1 in _stretches(key >= 0, key, rows.run_start):  # one run and one group each
        lanes = model.lanes[int(key[s0])]
        if lanes.boundaries.size < 3:
            continue
        step = float(rows.dt[s0])  # one run, one episode: one frame step
        min_rows = max(1, round(lp.hold_s / step))
        settle = max(1, round(lp.settle_s / step))
        own = np.arctan2(rows.hy[s0 : s1 + 1], rows.hx[s0 : s1 + 1])
        off = own - model.road_heading[s0 : s1 + 1]
        held = _held_stretches(model.d[s0 : s1 + 1], off, lanes, lp.hold_m, max_off, min_rows)
        for (_, ea, la), (sb, _, lb) in itertools.pairwise(held):
            if la == lb:
                continue
            a, b = s0 + ea, s0 + sb
            sign = 1.0 if lb > la else -1.0
            # the move: the gap between the held stretches, read settle_s beyond it; its
            # displacement across the flow must agree (as for a settled crossing move, step 7)
            a0 = max(int(rows.run_start[a]), a - settle)
            b1 = min(int(rows.run_end[b]) - 1, b + settle)
            if finder.displacement(a0, b1) * sign < lp.min_crossing_displacement_m:
                continue
            mv = _Move(a0, b1, sign, False)
            centre = (a + b) // 2
            for level in lanes.boundaries[min(la, lb) + 1 : max(la, lb) + 1]:
                t_cross = _crossing_time(rows.t, model.d, a, b, float(level), centre, sign)
                event = _move_event(rows, finder, None, mv, p, t_cross)
                if event is not None:
                    out.append(event)
    return out


def _merge_flips(
    rows: StretchRows, moves: list[StretchEvent], flips: list[StretchEvent]
) -> list[StretchEvent]:
    """The move events and the lane flips that none of them already found.

    A move event of the same run and side whose time lies inside a flip's move (its gap
    between held stretches, read ``settle_s`` beyond) crossed the same boundary: the flip is
    that event. Each move event stands for one flip at most (the nearest in time)."""
    groups: dict[tuple[int, str], list[int]] = {}
    for j, mv in enumerate(moves):
        groups.setdefault((int(rows.run_start[mv.k]), mv.direction), []).append(j)
    used = [False] * len(moves)
    out = list(moves)
    for fl in flips:
        best, best_dt = -1, math.inf
        for j in groups.get((int(rows.run_start[fl.k]), fl.direction), ()):
            mv = moves[j]
            if not used[j] and fl.t_start <= mv.t <= fl.t_end and abs(mv.t - fl.t) < best_dt:
                best, best_dt = j, abs(mv.t - fl.t)
        if best >= 0:
            used[best] = True
        else:
            out.append(fl)
    return out


def stretch_decisions(
    rows: StretchRows,
    s: int,
    e: int,
    params: LaneChangeParams,
    finder: _MoveFinder | None = None,
    veto: TurnVeto | None = None,
) -> list[StretchEvent]:
    """Steps 2–6 on one merged candidate stretch: its lane changes, in time order.

    Args:
        rows: the rows the decision reads: the stretch's, the turn span before it, and
            ``censor_edge`` rows after it where the run goes on (``run_end`` says where it ends).
        s, e: the stretch's first and last row (inclusive).
        params: the decision parameters.
        finder, veto: the batch caller's, built once for all its stretches.

    Returns:
        One ``StretchEvent`` per lane change.
    """
    finder = finder or _MoveFinder(rows, params)
    veto = veto or TurnVeto.of_rows(rows, params)
    v = float(rows.v[s])
    sign = 1.0 if v > 0.0 else -1.0 if v < 0.0 else 0.0  # np.sign(np.nan_to_num(v)), a scalar
    out: list[StretchEvent] = []
    for mv in finder.split(s, e, sign):
        lanes = rows.lanes.at(mv.a) if rows.lanes is not None else None
        if rows.lanes is not None and lanes is not None:
            decided = _lane_events(rows, finder, veto, mv, params, rows.lanes, lanes)
            if decided is not None:
                out.extend(decided)
                continue
        if finder.is_move(mv.a, mv.b, mv.censored):
            event = _move_event(rows, finder, veto, mv, params)
            if event is not None:
                out.append(event)
    return out


def _path_rows(rows: StretchRows, ev: StretchEvent, span_s: float) -> tuple[int, int]:
    """The first and last rows of the path the road-path check reads (``road_paths``): from
    ``min(t_start, t − span_s)`` to ``max(t_end, t + span_s)``, within the event's run."""
    lo, hi = int(rows.run_start[ev.k]), int(rows.run_end[ev.k])
    t = rows.t[lo:hi]
    t0, t1 = min(ev.t_start, ev.t - span_s), max(ev.t_end, ev.t + span_s)
    first = lo + int(np.clip(np.searchsorted(t, t0 - 1e-9), 0, hi - lo - 1))
    last = lo + int(np.clip(np.searchsorted(t, t1 + 1e-9) - 1, 0, hi - lo - 1))
    return first, max(first, last)


def lane_change_events(
    signals: Signals,
    params: LaneChangeParams | None = None,
    detector: str = "kinematic",
    lanes: LaneModel | None = None,
    road_paths: RoadPathParams | None = None,
) -> list[dict[str, Any]]:
    """Lane changes (and the sudden ones among them) as event rows.

    Args:
        signals: the per-frame signals.
        params: the decision parameters.
        detector: the name written in the ``detector`` column.
        lanes: a learned lane model of the same signals (steps 7–8; None: without lanes).
        road_paths: the road-path check of step 9 (None: its defaults; ``share = 0``: off).
            It reads the whole episode, so causal signals skip it.

    Returns:
        Row dicts of the events schema, sorted by episode, agent and time: one ``lane_change``
        per detected lane change, and a ``sudden_lane_change`` at the same time for those at or
        above ``sudden_v_lat``.
    """
    p = (params or LaneChangeParams()).validate()
    if len(signals.flow.x) == 0:
        return []
    rows = StretchRows.from_signals(signals, p, lanes)
    finder = _MoveFinder(rows, p)
    veto = TurnVeto.of_rows(rows, p)
    episodes, agents = signals.flow.episodes, signals.flow.agents
    decided = [
        ev for s, e in finder.merged() for ev in stretch_decisions(rows, s, e, p, finder, veto)
    ]
    if lanes is not None:
        flips = lane_flip_events(rows, finder, p, lanes)
        decided = _merge_flips(rows, decided, flips)
    road = road_paths or RoadPathParams()
    if decided and not signals.causal and road.share > 0:
        paths = RoadPaths(path_rows(signals), road)
        decided = [ev for ev in decided if not paths.is_road(*_path_rows(rows, ev, road.span_s))]
    kept: list[tuple[dict[str, Any], float]] = []
    for ev in decided:
        row = {
            "episode_id": episodes[ev.k],
            "agent_id": agents[ev.k],
            "t": ev.t,
            "t_start": ev.t_start,
            "t_end": ev.t_end,
            "score": ev.score,
            "direction": ev.direction,
            "detector": detector,
        }
        kept.append((row, ev.peak))
    out: list[dict[str, Any]] = []
    for row, peak in sorted(kept, key=lambda r: (r[0]["episode_id"], r[0]["agent_id"], r[0]["t"])):
        out.append({**row, "style": LANE_CHANGE})
        if peak >= p.sudden_v_lat:
            out.append({**row, "style": SUDDEN_LANE_CHANGE, "score": peak})
    return out
