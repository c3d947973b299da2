"""The detection package's lane-change and weaving decisions, made as the frames come.

``LaneChanges`` makes, per agent, the decisions of
``stylepredict.detection.lane_change.lane_change_events`` on causal signals
(``FlowParams(causal=True)``), and those of ``stylepredict.detection.weaving.weaving_events`` on
its lane changes, one frame at a time:

- Each frame, the agent's lateral speed and lateral position are smoothed over the past
  ``2 · smooth_s`` (the causal span of the batch smoothing; kept in the rings of
  ``stylepredict.live.flow``). A frame is *on* where the smoothed lateral speed is at least
  ``v_on`` toward one side.
- The merged candidate stretch (on-frames of one sign, gaps shorter than ``merge_gap_s``) grows
  while it lasts; it is closed when an on-frame of the other sign comes, when no later on-frame
  can still merge with it (``merge_gap_s`` has passed) or when the agent's run ends. A stretch
  longer than ``max_stretch_s`` is no lane change (the batch decision drops it too): its rows
  are not kept, so memory stays bounded on an endless drift.
- A closed stretch is decided once ``edge_s`` further rows have come (then it is known not to be
  cut by its track's end) or its run has ended, by
  ``stylepredict.detection.lane_change.stretch_decisions``, the batch code itself, on the rows
  the stretch and the turn span before it cover.
- Weaving runs are read off the agent's lane changes in time order, as far as that order is
  final (no lane change still to come can fall before the rows read: every one lies at or after
  the first row of its stretch); a run is closed by the next lane change in that order, or when
  none still to come can start within ``window_s``.

So the events equal the batch causal detector's, only later: a lane change is known
``merge_gap_s`` after its move ends, a weaving run when it cannot grow any more.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stylepredict.detection.lane_change import (
    HEADING_EDGE_S,
    LaneChangeParams,
    StretchRows,
    stretch_decisions,
)
from stylepredict.detection.schema import LANE_CHANGE, SUDDEN_LANE_CHANGE
from stylepredict.detection.weaving import WeavingParams, extends_run, weaving_event
from stylepredict.live.flow import FIELD, LiveFlow, frames_of

#: The ring fields a stretch decision reads (``StretchRows``' per-row arrays).
_READ = ("t", "v_smooth", "lat_smooth", "x", "y", "hx", "hy", "ux", "uy", "rel_heading")


@dataclass
class _Stretch:
    """A merged candidate stretch: run rows ``s..e``, the sign of the lateral speed."""

    s: int
    e: int
    sign: float
    doomed: bool = False  # longer than ``max_stretch_s``: no lane change, its rows not kept


@dataclass
class AgentLanes:
    """One agent's lane-change state while it has a stretch or a lane change pending."""

    slot: int
    open: _Stretch | None = None  # the stretch later on-frames may still extend
    closed: list[_Stretch] = field(default_factory=list)  # closed, awaiting ``edge_s`` rows
    lane_rows: list[dict[str, Any]] = field(default_factory=list)  # undecided for weaving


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
        self.h_smooth = frames_of(self.p.smooth_s, dt)
        self.h_turn = frames_of(self.p.turn_span_s, dt)
        self.edge = frames_of(self.p.edge_s, dt)
        self.heading_edge = frames_of(HEADING_EDGE_S, dt)
        # rows after a stretch's end before it is decided: its track is then known to go on
        # past ``edge_s``, and the heading averages of the turn span are complete
        self.wait = max(self.edge, self.heading_edge - 1)
        # rows before a stretch's start that its decision reads (the causal turn span)
        self.lookback = 2 * self.h_turn
        self.agents: dict[str, AgentLanes] = {}

    def agent(self, agent_id: str, slot: int) -> AgentLanes:
        """The state of ``agent_id`` (created on first sight)."""
        st = self.agents.get(agent_id)
        if st is None:
            st = AgentLanes(slot)
            self.agents[agent_id] = st
        return st

    # -- per frame ------------------------------------------------------------------------

    def _smooth(self, slots: np.ndarray, rows: np.ndarray) -> None:
        """Write this frame's smoothed lateral speed and position into the rings."""
        f = self.flow
        span = 2 * self.h_smooth
        back = rows[:, None] - np.arange(span + 1)[None, :]
        inside = back >= 0
        at = np.where(inside, back, rows[:, None]) % f.depth
        pos = rows % f.depth
        for src, dst in (("v_lat", "v_smooth"), ("lateral", "lat_smooth")):
            values = f.hist[slots[:, None], at, FIELD[src]]
            ok = inside & np.isfinite(values)
            count = ok.sum(axis=1)
            total = np.where(ok, values, 0.0).sum(axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
            f.hist[slots, pos, FIELD[dst]] = mean

    def update(
        self,
        ids: list[str],
        slots: np.ndarray,
        rows: np.ndarray,
        episode_id: str,
    ) -> list[dict[str, Any]]:
        """Advance every agent's stretches by this frame's rows; return the decided events.

        Args:
            ids, slots, rows: the frame's agents, their flow slots and run rows (``LiveFlow``).
            episode_id: the episode (written in the event rows).

        Returns:
            Event rows (the events schema) of lane changes, sudden lane changes and weaving
            runs decided at this frame.
        """
        f, p = self.flow, self.p
        self._smooth(slots, rows)
        v = np.nan_to_num(f.at("v_smooth", slots, rows))
        on = np.abs(v) >= p.v_on
        sign = np.sign(v)
        out: list[dict[str, Any]] = []
        held = np.fromiter((a in self.agents for a in ids), dtype=bool, count=len(ids))
        for k in np.flatnonzero(on | held).tolist():
            a = ids[k]
            st = self.agent(a, int(slots[k]))
            cur = st.open
            j = int(rows[k])
            if on[k]:
                if cur is not None and cur.sign == sign[k] and (j - cur.e) * f.dt < p.merge_gap_s:
                    cur.e = j
                    cur.doomed = (cur.e - cur.s + 1) * f.dt > p.max_stretch_s
                else:
                    if cur is not None:
                        self._close(st, cur)
                    st.open = _Stretch(j, j, float(sign[k]))
            elif cur is not None and (j + 1 - cur.e) * f.dt >= p.merge_gap_s:
                self._close(st, cur)
                st.open = None
            if st.closed:
                out += self._decide_closed(st, a, episode_id, j, run_end=None)
            if st.lane_rows:
                out += self._weaving(st, self._floor(st, j))
            if st.open is None and not st.closed and not st.lane_rows:
                del self.agents[a]  # nothing pending: the state is rebuilt at the next move
        deepest = max(
            (
                int(f.run[st.slot]) - c.s + self.lookback
                for st in self.agents.values()
                for c in [st.open, *st.closed]
                if c is not None and not c.doomed
            ),
            default=0,
        )
        f.ensure_depth(deepest + 1)
        return out

    def end_run(self, agent_id: str, episode_id: str) -> list[dict[str, Any]]:
        """The agent's run ended (a gap): decide its stretches; return the rows decided."""
        st = self.agents.get(agent_id)
        if st is None:
            return []
        last = int(self.flow.run[st.slot]) - 1
        if st.open is not None:
            self._close(st, st.open)
            st.open = None
        out = self._decide_closed(st, agent_id, episode_id, last, run_end=last + 1)
        if st.lane_rows:
            out += self._weaving(st, self._floor(st, last))
        return out

    def finish(self, agent_id: str, episode_id: str) -> list[dict[str, Any]]:
        """The agent is gone: decide everything and drop its state."""
        out = self.end_run(agent_id, episode_id)
        st = self.agents.pop(agent_id, None)
        if st is not None:
            out += self._weaving(st, math.inf)
        return out

    # -- decisions ------------------------------------------------------------------------

    def _close(self, st: AgentLanes, cur: _Stretch) -> None:
        if not cur.doomed:
            st.closed.append(cur)

    def _floor(self, st: AgentLanes, now: int) -> float:
        """A lower bound of the time of any lane change of the agent still to come."""
        f = self.flow
        starts = [c.s for c in [st.open, *st.closed] if c is not None and not c.doomed]
        row = min(starts) if starts else now
        return float(f.hist[st.slot, row % f.depth, FIELD["t"]])

    def _decide_closed(
        self, st: AgentLanes, agent: str, episode: str, now: int, run_end: int | None
    ) -> list[dict[str, Any]]:
        """Decide the closed stretches whose end is known (``run_end`` if the run ended)."""
        out: list[dict[str, Any]] = []
        waiting: list[_Stretch] = []
        for c in st.closed:
            if run_end is None and now < c.e + self.wait:
                waiting.append(c)
                continue
            out += self._stretch_rows(st, c, agent, episode, now, run_end)
        st.closed = waiting
        return out

    def _stretch_rows(
        self,
        st: AgentLanes,
        c: _Stretch,
        agent: str,
        episode: str,
        now: int,
        run_end: int | None,
    ) -> list[dict[str, Any]]:
        """``stretch_decisions`` on stretch ``c`` (run rows up to ``now`` are held)."""
        f, p = self.flow, self.p
        b0 = max(0, c.s - self.lookback)
        n = now - b0 + 1
        held = f.hist[st.slot, np.arange(b0, now + 1) % f.depth]
        col = {name: held[:, FIELD[name]] for name in _READ}
        local = np.arange(n)
        run_start = np.full(n, -b0)  # the run's first row, in local indices
        # a run still going has more than ``edge`` rows after the stretch: ``now + 1`` is a
        # lower bound of its end that makes the same censoring decision
        end = (run_end if run_end is not None else now + 1) - b0
        rows = StretchRows(
            t=col["t"],
            v=col["v_smooth"],
            lateral=col["lat_smooth"],
            x=col["x"],
            y=col["y"],
            hx=col["hx"],
            hy=col["hy"],
            ux=col["ux"],
            uy=col["uy"],
            rel_heading=col["rel_heading"],
            dt=np.full(n, f.dt),
            run_start=run_start,
            run_end=np.full(n, end),
            turn_lo=np.maximum(local - 2 * self.h_turn, run_start),
            turn_hi=np.minimum(local, end - 1),
            heading_edge=np.full(n, self.heading_edge),
            censor_edge=np.full(n, self.edge),
        )
        out: list[dict[str, Any]] = []
        for ev in stretch_decisions(rows, c.s - b0, c.e - b0, p):
            row = {
                "episode_id": episode,
                "agent_id": agent,
                "t": ev.t,
                "t_start": ev.t_start,
                "t_end": ev.t_end,
                "score": ev.score,
                "direction": ev.direction,
                "detector": self.detector,
            }
            lane = {**row, "style": LANE_CHANGE}
            out.append(lane)
            self._insert(st, lane)
            if ev.peak >= p.sudden_v_lat:
                out.append({**row, "style": SUDDEN_LANE_CHANGE, "score": ev.peak})
        return out

    def _insert(self, st: AgentLanes, row: dict[str, Any]) -> None:
        k = len(st.lane_rows)
        while k > 0 and st.lane_rows[k - 1]["t"] > row["t"]:
            k -= 1
        st.lane_rows.insert(k, row)

    def _weaving(self, st: AgentLanes, floor: float) -> list[dict[str, Any]]:
        """Weaving runs of ``weaving_events``' greedy scan, as far as the order is final."""
        rows, p = st.lane_rows, self.weave
        out: list[dict[str, Any]] = []
        k = 0
        while k < len(rows) and rows[k]["t"] < floor:
            run = [rows[k]]
            m = k + 1
            closed = False
            while True:
                if m < len(rows) and rows[m]["t"] < floor:
                    nxt = rows[m]
                    if extends_run(run, nxt, p):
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
                out.append(weaving_event(run))
                k += len(run)
            else:
                k += 1
        del rows[:k]
        return out
