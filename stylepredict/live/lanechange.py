"""The detection package's lane-change and weaving decisions, made as the frames come.

``LaneChanges`` makes, per agent, the decisions of
``stylepredict.detection.lane_change.lane_change_events`` on causal signals
(``FlowParams(causal=True)``), and ``Weaving`` those of
``stylepredict.detection.weaving.weaving_events`` on its lane changes, one frame at a time:

- For every displacement window W, the candidate stretches (``|ΔD| ≥ min_displacement_m``, one
  sign) grow while they last; a stretch is closed when a stretch of the other sign starts, when
  no later stretch can still merge with it (``merge_gap_s`` has passed) or when the agent's run
  ends. A closed stretch is decided from the rows it and its window cover (the rings of
  ``stylepredict.live.flow``) with the batch code's formulas. A stretch longer than
  ``max_stretch_s`` is no lane change (the batch decision drops it too): its rows are not kept,
  so memory stays bounded on an endless drift.
- A proposal of a longer window counts only where no kept lane change of a shorter window lies
  within ± W/2 (``lane_change_events``). It is decided as soon as no shorter window can still
  propose one that close: every proposal's time is at or after the first row of its window, so
  the open stretches and the current row bound the times still to come (``floor``).
- Weaving runs are read off the agent's lane changes in time order, as far as that order is
  final (no lane change still to come can fall before the rows read); a run is closed by the
  next lane change in that order, or when none still to come can start within ``window_s``.

So the events equal the batch causal detector's, only later: a lane change is known when its
candidate stretch closes (after the move), a weaving run when it cannot grow any more.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stylepredict.detection.lane_change import (
    HEADING_EDGE_S,
    LaneChangeParams,
    _angle,
    _crossing_time,
    _mean_vector,
    first_finite,
)
from stylepredict.detection.schema import LANE_CHANGE, SUDDEN_LANE_CHANGE, WEAVING
from stylepredict.detection.weaving import WeavingParams
from stylepredict.live.flow import FIELD, LiveFlow, frames_of


@dataclass
class _Stretch:
    """A merged candidate stretch of one window: run rows ``s..e``, the sign of ΔD."""

    s: int
    e: int
    sign: float
    open: bool = True
    doomed: bool = False  # longer than ``max_stretch_s``: no lane change, its rows not kept


@dataclass
class _Proposal:
    """A lane change proposed by one window, not yet checked against the shorter ones."""

    window: int  # index into the sorted windows
    row: dict[str, Any]
    peak: float


@dataclass
class AgentLanes:
    """One agent's lane-change state (kept across its runs until it is forgotten)."""

    slot: int
    stretches: list[_Stretch | None]
    pending: list[_Proposal] = field(default_factory=list)
    accepted: list[tuple[float, int, str]] = field(default_factory=list)  # (t, window, dir)
    lane_rows: list[dict[str, Any]] = field(default_factory=list)  # kept, by time
    weave_from: int = 0  # lane_rows before this are decided for weaving


class LaneChanges:
    """Incremental lane-change and weaving decisions (see the module docstring).

    Args:
        flow: the signals' rings.
        params: the lane-change parameters.
        weaving: the weaving parameters.
        detector: the name written in the events' ``detector`` field.
    """

    def __init__(
        self,
        flow: LiveFlow,
        params: LaneChangeParams,
        weaving: WeavingParams,
        detector: str = "kinematic",
    ) -> None:
        self.flow = flow
        self.p = params.validate()
        self.weave = weaving.validate()
        self.detector = detector
        dt = flow.dt
        self.windows = sorted(self.p.windows_s)
        self.halves = [frames_of(w / 2, dt) for w in self.windows]
        self.reach = [max(w / 2, self.p.merge_gap_s) for w in self.windows]
        self.h_smooth = frames_of(self.p.smooth_s, dt)
        self.h_turn = frames_of(self.p.turn_span_s, dt)
        self.edge = max(1, frames_of(HEADING_EDGE_S, dt))
        # rows before a stretch's start that its decision reads
        self.lookback = 2 * max(self.halves) + 2 * self.h_smooth + 2 * self.h_turn + 2
        self.agents: dict[str, AgentLanes] = {}
        self.open: list[set[str]] = [set() for _ in self.windows]  # agents with a stretch
        self.waiting: set[str] = set()  # agents with proposals or lane changes undecided

    def agent(self, agent_id: str, slot: int) -> AgentLanes:
        """The state of ``agent_id`` (created on first sight)."""
        st = self.agents.get(agent_id)
        if st is None:
            st = AgentLanes(slot, [None] * len(self.windows))
            self.agents[agent_id] = st
        return st

    # -- per frame ------------------------------------------------------------------------

    def end_run(self, agent_id: str, episode_id: str) -> list[dict[str, Any]]:
        """The agent's run ended (a gap): close its stretches; return rows decided by it."""
        st = self.agents.get(agent_id)
        if st is None:
            return []
        last = int(self.flow.run[st.slot]) - 1
        for w, cur in enumerate(st.stretches):
            if cur is not None:
                self._close(st, w, cur, agent_id, episode_id, last)
                st.stretches[w] = None
                self.open[w].discard(agent_id)
        return []

    def update(
        self,
        ids: list[str],
        slots: np.ndarray,
        rows: np.ndarray,
        episode_id: str,
    ) -> list[dict[str, Any]]:
        """Advance every window's stretches by this frame's rows; return the decided events.

        Args:
            ids, slots, rows: the frame's agents, their flow slots and run rows (``LiveFlow``).
            episode_id: the episode (written in the event rows).

        Returns:
            Event rows (the events schema) of lane changes, sudden lane changes and weaving
            runs decided at this frame.
        """
        f = self.flow
        lateral = f.at("lateral", slots, rows)
        where = {a: k for k, a in enumerate(ids)}
        for w, half in enumerate(self.halves):
            disp = lateral - f.at("lateral", slots, np.maximum(rows - 2 * half, 0))
            cand = np.abs(disp) >= self.p.min_displacement_m
            sign = np.sign(disp)
            opened = self.open[w]
            active = set(np.flatnonzero(cand).tolist())
            active.update(where[a] for a in opened if a in where)
            for k in sorted(active):
                a = ids[k]
                st = self.agents.get(a)
                if st is None:
                    st = self.agent(a, int(slots[k]))
                cur = st.stretches[w]
                j = int(rows[k])
                if cand[k]:
                    if (
                        cur is not None
                        and cur.sign == sign[k]
                        and (cur.open or (j - cur.e) * f.dt < self.p.merge_gap_s)
                    ):
                        cur.e, cur.open = j, True
                        cur.doomed = (cur.e - cur.s + 1) * f.dt > self.p.max_stretch_s
                    else:
                        if cur is not None:
                            self._close(st, w, cur, a, episode_id, j)
                        st.stretches[w] = _Stretch(j, j, float(sign[k]))
                        opened.add(a)
                elif cur is not None:
                    cur.open = False
                    if (j + 1 - cur.e) * f.dt >= self.p.merge_gap_s:
                        self._close(st, w, cur, a, episode_id, j)
                        st.stretches[w] = None
                        opened.discard(a)
        deepest = max(
            (
                int(f.run[st.slot]) - c.s + self.lookback
                for w, opened in enumerate(self.open)
                for st in (self.agents[a] for a in opened)
                if (c := st.stretches[w]) is not None and not c.doomed
            ),
            default=0,
        )
        f.ensure_depth(deepest + 1)
        out: list[dict[str, Any]] = []
        for a in [a for a in self.waiting if a in where]:
            out += self.decide(a, final=False)
        return out

    def finish(self, agent_id: str, episode_id: str) -> list[dict[str, Any]]:
        """The agent is gone: close everything and decide every proposal."""
        self.end_run(agent_id, episode_id)
        out = self.decide(agent_id, final=True)
        self.agents.pop(agent_id, None)
        self.waiting.discard(agent_id)
        return out

    # -- decisions ------------------------------------------------------------------------

    def _close(
        self, st: AgentLanes, w: int, cur: _Stretch, agent: str, episode: str, now: int
    ) -> None:
        """Decide one closed stretch of window ``w`` (rows up to ``now`` are held)."""
        if cur.doomed:
            return
        got = self._stretch_event(st.slot, w, cur.s, cur.e, agent, episode, now)
        if got is not None:
            st.pending.append(_Proposal(w, got[0], got[1]))
            self.waiting.add(agent)

    def _floor(self, st: AgentLanes, w: int) -> float:
        """A lower bound of the time of any proposal of window ``w`` still to come."""
        f = self.flow
        half = self.halves[w]
        cur = st.stretches[w]
        nxt = int(f.run[st.slot])  # the next row's index in the current run
        start = cur.s if cur is not None and not cur.doomed else nxt
        row = max(start - 2 * half, 0)
        return float(f.hist[st.slot, row % f.depth, FIELD["t"]])

    def decide(self, agent_id: str, final: bool) -> list[dict[str, Any]]:
        """Decide the proposals that can be decided; return the new event rows."""
        st = self.agents.get(agent_id)
        if st is None:
            return []
        n_w = len(self.windows)
        floors = [math.inf if final else self._floor(st, w) for w in range(n_w)]
        out: list[dict[str, Any]] = []
        for w in range(n_w):
            waiting = []
            for prop in st.pending:
                if prop.window != w:
                    waiting.append(prop)
                    continue
                t_p, reach = prop.row["t"], self.reach[w]
                shorter_open = any(q.window < w for q in st.pending)
                if not final and (shorter_open or any(floors[v] < t_p + reach for v in range(w))):
                    waiting.append(prop)
                    continue
                d = prop.row["direction"]
                if any(v < w and dd == d and abs(t_p - t) < reach for t, v, dd in st.accepted):
                    continue
                st.accepted.append((t_p, w, d))
                lane = {**prop.row, "style": LANE_CHANGE}
                out.append(lane)
                self._insert(st, lane)
                if prop.peak >= self.p.sudden_v_lat:
                    out.append({**prop.row, "style": SUDDEN_LANE_CHANGE, "score": prop.peak})
            st.pending = waiting
        # accepted times older than any reach cannot suppress anything any more
        floor = min([*floors, *(min(q.row["t"], q.row["t_start"]) for q in st.pending)])
        horizon = floor - 2 * max(self.reach)
        st.accepted = [a for a in st.accepted if a[0] >= horizon]
        out += self._weaving(st, floor)
        if not st.pending and not st.lane_rows:
            self.waiting.discard(agent_id)
        return out

    def _insert(self, st: AgentLanes, row: dict[str, Any]) -> None:
        k = len(st.lane_rows)
        while k > st.weave_from and st.lane_rows[k - 1]["t"] > row["t"]:
            k -= 1
        st.lane_rows.insert(k, row)

    def _weaving(self, st: AgentLanes, floor: float) -> list[dict[str, Any]]:
        """Weaving runs of ``weaving_events``' greedy scan, as far as the order is final."""
        rows, p = st.lane_rows, self.weave
        out: list[dict[str, Any]] = []
        k = st.weave_from
        while k < len(rows) and rows[k]["t"] < floor:
            run = [rows[k]]
            m = k + 1
            closed = False
            while True:
                if m < len(rows) and rows[m]["t"] < floor:
                    nxt = rows[m]
                    if (
                        nxt["direction"] != run[-1]["direction"]
                        and nxt["t_start"] - run[0]["t_start"] <= p.window_s
                    ):
                        run.append(nxt)
                        m += 1
                        continue
                    closed = True
                elif m == len(rows) and floor - run[0]["t_start"] > p.window_s:
                    closed = True  # no lane change still to come can extend the run
                break
            if not closed:
                break
            if len(run) >= p.min_changes:
                out.append(
                    {
                        "episode_id": run[0]["episode_id"],
                        "agent_id": run[0]["agent_id"],
                        "style": WEAVING,
                        "t": 0.5 * (run[0]["t"] + run[-1]["t"]),
                        "t_start": run[0]["t_start"],
                        "t_end": run[-1]["t_end"],
                        "score": float(len(run)),
                        "direction": None,
                        "detector": run[0]["detector"],
                    }
                )
                k += len(run)
            else:
                k += 1
        del rows[:k]
        st.weave_from = 0
        return out

    def _stretch_event(
        self, slot: int, w: int, s: int, e: int, agent: str, episode: str, now: int
    ) -> tuple[dict[str, Any], float] | None:
        """``_window_events``' decision on one merged stretch (run rows ``s..e``)."""
        f, p = self.flow, self.p
        half = self.halves[w]
        b0 = max(0, s - self.lookback)
        b1 = min(now, e + self.edge)

        def get(name: str) -> np.ndarray:
            return f.series(name, slot, b0, b1)

        lat, t = get("lateral"), get("t")
        x, y, hx, hy = get("x"), get("y"), get("hx"), get("hy")
        ux, uy, v_lat, rel = get("ux"), get("uy"), get("v_lat"), get("rel_heading")
        n = len(lat)
        idx = np.arange(b0, b1 + 1)
        lo = np.maximum(idx - 2 * half, 0) - b0  # local indices (rows ≥ b0 are held)
        lo = np.maximum(lo, 0)
        disp = lat - lat[lo]
        smooth_lo = np.maximum(idx - 2 * self.h_smooth, b0) - b0
        csum = np.concatenate([[0.0], np.cumsum(lat)])
        ar = np.arange(n)
        smooth = (csum[ar + 1] - csum[smooth_lo]) / (ar + 1 - smooth_lo)
        ls, le = s - b0, e - b0
        mag = np.abs(disp[ls : le + 1])
        top = np.flatnonzero(mag >= p.plateau_fraction * mag.max())
        centre = ls + round((top[0] + top[-1]) / 2)
        w_lo, w_hi = int(lo[centre]), centre
        if w_hi <= w_lo:
            return None
        span_t = t[w_hi] - t[w_lo]
        along = np.hypot(x[w_hi] - x[w_lo], y[w_hi] - y[w_lo])
        if span_t <= 0 or along / span_t < p.min_speed:
            return None
        edge = self.edge
        t_lo = max(centre - 2 * self.h_turn, 0)  # b0 > 0 only when this is > 0 anyway
        t_hi = centre
        t_lo = first_finite(ux, t_lo, t_hi)
        h0 = _mean_vector(hx[t_lo : t_lo + edge], hy[t_lo : t_lo + edge])
        e0 = max(t_hi - edge + 1, 0)
        h1 = _mean_vector(hx[e0 : t_hi + 1], hy[e0 : t_hi + 1])
        own_turn = _angle(*h0, *h1)
        turn = own_turn - _angle(ux[t_lo], uy[t_lo], ux[t_hi], uy[t_hi])
        if not np.isfinite(turn) or max(abs(turn), abs(own_turn)) > math.radians(p.max_turn_deg):
            return None
        level = 0.5 * (smooth[w_lo] + smooth[w_hi])
        t_event = _crossing_time(t, smooth, w_lo, w_hi, level, centre)
        k = min(w_hi, max(w_lo, int(np.searchsorted(t[w_lo : w_hi + 1], t_event)) + w_lo))
        heading = rel[k]
        if np.isfinite(heading) and abs(heading) > math.radians(p.max_rel_heading_deg):
            return None
        direction = 1.0 if disp[centre] > 0 else -1.0
        toward = v_lat * direction
        a = k
        while a > w_lo and toward[a - 1] > p.v_on:
            a -= 1
        b = k
        while b < w_hi and toward[b + 1] > p.v_on:
            b += 1
        peak = float(np.nanmax(toward[a : b + 1]))
        row = {
            "episode_id": episode,
            "agent_id": agent,
            "t": t_event,
            "t_start": float(t[a]),
            "t_end": float(t[b]),
            "score": float(abs(disp[centre])),
            "direction": "left" if direction > 0 else "right",
            "detector": self.detector,
        }
        return row, peak
