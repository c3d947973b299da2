"""The detection package's kinematic detector in causal form, as a live ``Detector``.

``Kinematic`` runs, frame by frame, what ``stylepredict.detect(tracks, detector="kinematic",
params=DetectParams(flow=FlowParams(causal=True)))`` computes for a whole table (the offline
``lanes`` detector, the default, has no causal form: its lane model reads whole episodes):
the flow frame and signals (``stylepredict.live.flow``), lane changes, sudden lane changes and
weaving (``stylepredict.live.lanechange``), overtaking and overspeeding (here). Each event is
returned at the frame its decision becomes final, which is later than the moment it is placed
at (``Event.t``): a lane change when its candidate stretch closes, an overtake when the
overtaker is ``margin_m`` ahead, an overspeeding stretch when it ends. Events still open when
an agent is forgotten, or when the stream ends (``finish``), are decided then.

Over a whole stream the events equal the batch causal detector's (tests/live/
test_kinematic.py), as long as no agent is forgotten and comes back within the same episode (the
batch detector sees one track per agent id; live, a forgotten agent starts afresh).

**Memory.** The rings of the flow frame (per agent, see ``stylepredict.live.flow``), per agent
the candidate stretches still open or undecided and the lane changes not yet read for weaving,
and per pair of agents that have met within the flow radius (both still in view, both runs
unbroken) a few numbers: bounded by the agents in view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from stylepredict.detection.api import DetectParams
from stylepredict.detection.overtaking import pair_geometry
from stylepredict.detection.schema import OVERSPEEDING, OVERTAKING
from stylepredict.live.behavior import Event, FrameView
from stylepredict.live.flow import FrameSignals, LiveFlow
from stylepredict.live.lanechange import LaneChanges

NO_FRAME = -(1 << 62)  # a pair never seen
#: [s] longest candidate stretch live keeps the rows of: a lane change's lasts a few seconds,
#: a longer one is drift (a curve the flow frame lags, a turn) and is dropped
LIVE_MAX_STRETCH_S = 30.0


def causal_params(params: DetectParams | None = None) -> DetectParams:
    """``params`` (default ``DetectParams()``) with a causal flow frame and, where none is
    set, the live bound on a lane-change candidate stretch (``LIVE_MAX_STRETCH_S``)."""
    p = params or DetectParams()
    lane = p.lane_change
    if not math.isfinite(lane.max_stretch_s):
        lane = replace(lane, max_stretch_s=LIVE_MAX_STRETCH_S)
    return replace(p, flow=replace(p.flow, causal=True), lane_change=lane)


@dataclass
class _Over:
    """An open overspeeding stretch."""

    t0: float
    t_last: float
    excess: float


class _Pairs:
    """Per ordered pair of slots (i overtakes j): the last entry of its series and the last
    time i was ``margin_m`` behind j (``overtaking_events`` on one pair's series)."""

    def __init__(self, capacity: int) -> None:
        self.capacity = 0
        self.frame = np.zeros((0, 0), dtype=np.int64)
        self.s = np.zeros((0, 0))
        self.lat = np.zeros((0, 0))
        self.t = np.zeros((0, 0))
        self.adj = np.zeros((0, 0), dtype=bool)
        self.behind_t = np.zeros((0, 0))
        self.pending = np.zeros((0, 0), dtype=bool)
        self.open = np.zeros((0, 0), dtype=bool)  # no |s| ≥ hysteresis_m since the last crossing
        self.grow(capacity)

    def grow(self, capacity: int) -> None:
        if capacity <= self.capacity:
            return
        old = self.capacity

        def grown(a: np.ndarray, fill: Any) -> np.ndarray:
            b = np.full((capacity, capacity), fill, dtype=a.dtype)
            b[:old, :old] = a
            return b

        self.frame = grown(self.frame, NO_FRAME)
        self.s = grown(self.s, np.nan)
        self.lat = grown(self.lat, np.nan)
        self.t = grown(self.t, np.nan)
        self.adj = grown(self.adj, False)
        self.behind_t = grown(self.behind_t, np.nan)
        self.pending = grown(self.pending, False)
        self.open = grown(self.open, False)
        self.capacity = capacity

    def clear(self, slot: int) -> None:
        """Forget every pair of ``slot`` (its run ended)."""
        for a, fill in (
            (self.frame, NO_FRAME),
            (self.behind_t, np.nan),
            (self.pending, False),
            (self.open, False),
        ):
            a[slot, :] = fill
            a[:, slot] = fill


@dataclass
class Kinematic:
    """The kinematic detector in causal form (see the module docstring).

    Attributes:
        params: the detector's parameters (the flow frame is made causal).
        name: the detector's name in the events.
    """

    params: DetectParams = field(default_factory=DetectParams)
    name: str = "kinematic"

    def __post_init__(self) -> None:
        self.params = causal_params(self.params)
        self.params.overtaking.validate()
        self.params.overspeeding.validate()
        self._rate: float | None = None
        self.episode_id = ""

    def _start(self, rate: float) -> None:
        p = self.params
        self._rate = rate
        self.flow = LiveFlow(p.flow, rate)
        self.lanes = LaneChanges(self.flow, p.lane_change, p.weaving, self.name)
        self.pairs = _Pairs(self.flow.capacity)
        self.slot_of: dict[str, int] = {}
        self.id_of: dict[int, str] = {}
        self.over: dict[str, _Over] = {}
        self.crossings: dict[tuple[int, int], list[dict[str, Any]]] = {}

    # -- the Detector interface -----------------------------------------------------------

    def update(self, view: FrameView) -> list[Event]:
        """Add one frame; return the events decided at it."""
        if self._rate != view.rate:
            self._start(view.rate)
        self.episode_id = view.episode_id
        rows: list[dict[str, Any]] = []
        ids = view.agent_id
        new_run = view.run == 1
        slots = np.empty(len(ids), dtype=np.int64)
        for k, a in enumerate(ids):
            s = self.slot_of.get(a)
            if s is None:
                s = self.flow.take()
                self.slot_of[a] = s
                self.id_of[s] = a
                new_run[k] = True
            elif new_run[k]:
                rows += self._end_run(a, s)
            slots[k] = s
        self.pairs.grow(self.flow.capacity)
        sig = self.flow.step(slots, new_run, view.t, view.x, view.y)
        rows += self.lanes.update(ids, slots, sig.row, self.episode_id)
        rows += self._overspeeding(ids, sig, view.t)
        rows += self._overtaking(ids, sig, view.frame, view.t)
        return self._events(rows, view.t)

    def forget(self, agent_ids: list[str]) -> list[Event]:
        """Decide and drop the state of agents gone from view; return their last events."""
        if self._rate is None:
            return []
        rows: list[dict[str, Any]] = []
        t_now = -np.inf
        for a in agent_ids:
            s = self.slot_of.pop(a, None)
            if s is None:
                continue
            t_now = max(t_now, float(self.flow.at("t", np.array([s]), self.flow.run[[s]] - 1)[0]))
            rows += self._end_run(a, s)
            rows += self.lanes.finish(a, self.episode_id)
            del self.id_of[s]
            self.flow.give_back(s)
        return self._events(rows, t_now)

    def finish(self) -> list[Event]:
        """The stream ended: decide everything still open; the state is dropped."""
        if self._rate is None:
            return []
        events = self.forget(list(self.slot_of))
        self._start(self._rate)
        return events

    def reset(self) -> None:
        """Drop everything (undecided events are lost; call ``finish`` first to keep them)."""
        if self._rate is not None:
            self._start(self._rate)

    # -- parts ----------------------------------------------------------------------------

    def _events(self, rows: list[dict[str, Any]], t_fired: float) -> list[Event]:
        return [
            Event(
                r["agent_id"], r["style"], r["t"], t_fired, r["score"], r.get("direction") or "",
                self.name, r["t_start"], r["t_end"], r.get("other_agent_id") or "",
                r["episode_id"],
            )
            for r in rows
        ]  # fmt: skip

    def _end_run(self, agent: str, slot: int) -> list[dict[str, Any]]:
        """The agent's run ended: close its stretches, overspeeding and pairs."""
        out = self.lanes.end_run(agent, self.episode_id)
        out += self._close_over(agent)
        self.pairs.clear(slot)
        for key in [k for k in self.crossings if slot in k]:
            del self.crossings[key]
        return out

    def _close_over(self, agent: str) -> list[dict[str, Any]]:
        st = self.over.pop(agent, None)
        if st is None or st.t_last - st.t0 + self.flow.dt < self.params.overspeeding.min_duration_s:
            return []
        return [
            {
                "episode_id": self.episode_id,
                "agent_id": agent,
                "style": OVERSPEEDING,
                "t": st.t0,
                "t_start": st.t0,
                "t_end": st.t_last,
                "score": st.excess,
                "direction": None,
                "detector": self.name,
            }
        ]

    def _overspeeding(self, ids: list[str], sig: FrameSignals, t: float) -> list[dict[str, Any]]:
        """``overspeeding_events``: a stretch is decided when it ends."""
        p = self.params.overspeeding
        v = sig.speed
        if p.speed_limit is not None:
            excess = v - p.speed_limit
            over = excess > 0
        else:
            ref = sig.flow_speed
            with np.errstate(invalid="ignore"):
                over = (v > ref * p.flow_factor) & (v > ref + p.flow_margin)
            excess = np.where(np.isfinite(ref), v - ref, 0.0)
        out: list[dict[str, Any]] = []
        for k in np.flatnonzero(over).tolist():
            st = self.over.get(ids[k])
            if st is None:
                self.over[ids[k]] = _Over(t, t, float(excess[k]))
            else:
                st.t_last = t
                st.excess = max(st.excess, float(excess[k]))
        if self.over:
            in_frame = set(ids)
            here = {ids[k] for k in np.flatnonzero(over).tolist()}
            for a in [a for a in self.over if a not in here and a in in_frame]:
                out += self._close_over(a)
        return out

    def _overtaking(
        self, ids: list[str], sig: FrameSignals, frame: int, t: float
    ) -> list[dict[str, Any]]:
        """``overtaking_events`` pair by pair: a pass is decided when i is ``margin_m``
        ahead of j (or dropped when their runs end first)."""
        p = self.params.overtaking
        if sig.edges_i.size == 0:
            return []
        i = np.concatenate([sig.edges_j, sig.edges_i])  # the same pairs as edge_dst/edge_src
        j = np.concatenate([sig.edges_i, sig.edges_j])
        i, j, s, lat, adjacent = pair_geometry(sig, i, j, p)
        si, sj = sig.slots[i], sig.slots[j]
        P = self.pairs
        cross = (
            (P.frame[si, sj] == frame - 1)
            & (P.s[si, sj] <= 0)
            & (s > 0)
            & P.adj[si, sj]
            & adjacent
            & np.isfinite(P.behind_t[si, sj])
        )
        for k in np.flatnonzero(cross).tolist():
            a, b = int(si[k]), int(sj[k])
            s0, t0 = P.s[a, b], P.t[a, b]
            w = s0 / (s0 - s[k])
            t_cross = float(t0 + w * (t - t0))
            pending = self.crossings.setdefault((a, b), [])
            if P.open[a, b] and pending:  # the same transit as the previous crossing: one pass
                pending[-1]["_t_last"] = t_cross
                continue
            dt = t - t0
            pending.append(
                {
                    "episode_id": self.episode_id,
                    "agent_id": ids[i[k]],
                    "style": OVERTAKING,
                    "t": t_cross,
                    "t_start": float(P.behind_t[a, b]),
                    "score": float((s[k] - s0) / dt) if dt > 0 else 0.0,
                    "direction": "left" if P.lat[a, b] > 0 else "right",
                    "detector": self.name,
                    "other_agent_id": ids[j[k]],
                    "_t_first": t_cross,
                    "_t_last": t_cross,
                }
            )
            P.pending[a, b] = True
            P.open[a, b] = True
        far = np.abs(s) >= p.hysteresis_m
        P.open[si[far], sj[far]] = False
        out: list[dict[str, Any]] = []
        fire = (s >= p.margin_m) & P.pending[si, sj]
        for k in np.flatnonzero(fire).tolist():
            a, b = int(si[k]), int(sj[k])
            for row in self.crossings.pop((a, b), []):
                t_mid = 0.5 * (row.pop("_t_first") + row.pop("_t_last"))
                out.append({**row, "t": t_mid, "t_end": float(t)})
            P.pending[a, b] = False
        behind = s <= -p.margin_m
        P.behind_t[si[behind], sj[behind]] = t
        P.frame[si, sj] = frame
        P.s[si, sj] = s
        P.lat[si, sj] = lat
        P.t[si, sj] = t
        P.adj[si, sj] = adjacent
        return out
