"""Causal detectors for the live engine (the ``Detector`` interface of ``live.behavior``).

- ``PaperPeaks`` — the paper's detector (SPEC §5: an event where a style's SLE peaks) in causal
  form: for each style it watches, a frame whose SLE is the maximum of the trailing window
  ``[k − W, k]`` and above ``min_sle`` fires one frame later (the next frame confirms the
  peak), placed at the peak.
- ``LateralShift`` — a map-free lane-change cue: the local flow direction comes from the
  headings of the agent's neighbours in the frame's traffic graph (corrected for curvature,
  see ``LateralShift.flow_directions``); the agent's lateral speed against
  that direction, summed over the last ``window_s``, is its lateral displacement (with no
  moving neighbour the last direction its neighbours gave is kept; at first sight, its own
  heading). When the displacement reaches ``shift_m`` (most of a lane width) a
  ``lane_change`` fires, placed where it crossed ``cross_m`` (half a lane: where the vehicle
  crosses the boundary), ``left`` for a move to the left of the flow; then the agent is quiet
  for ``window_s``. Only relative vectors are used, so rotating or translating the scene
  changes nothing.

Neither threshold was tuned on real data; the defaults come from the synthetic scenes of
``stylepredict.live.synthetic`` (lane width 3.5 m, 3 s lane changes).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from stylepredict.live.behavior import Event, FrameView

DEFAULT_SHIFT_M = 2.5  # [m] lateral displacement that makes a lane change (lane ≈ 3.5 m)
DEFAULT_CROSS_M = 1.75  # [m] half a 3.5 m lane: the boundary crossing
DEFAULT_SHIFT_WINDOW_S = 4.0  # [s] window the displacement is summed over
MIN_FLOW_SPEED = 1.0  # [m/s] neighbours slower than this give no heading
SPREAD_M2 = 4.0  # [m²] variance of the neighbours' offsets s below which no slope is fitted
DEFAULT_PEAK_WINDOW_S = 4.0  # [s] trailing window of the peak detector
DEFAULT_MIN_SLE = 0.02  # [1/s] smallest |ζ_c′| peak reported by the peak detector


@dataclass
class _Lateral:
    lat: deque[float]
    t: deque[float]
    flow: tuple[float, float]
    quiet_until: float = -np.inf
    total: float = 0.0  # running sum of ``lat`` (recomputed exactly before firing)


@dataclass
class LateralShift:
    """The graph-relative lane-change cue (see the module docstring).

    Attributes:
        shift_m: lateral displacement that fires [m].
        cross_m: lateral displacement the event is placed at [m] (≤ ``shift_m``).
        window_s: summation window and refractory time [s].
    """

    shift_m: float = DEFAULT_SHIFT_M
    cross_m: float = DEFAULT_CROSS_M
    window_s: float = DEFAULT_SHIFT_WINDOW_S
    name: str = "lateral_shift"
    _state: dict[str, _Lateral] = field(default_factory=dict, repr=False)

    def flow_directions(self, view: FrameView) -> np.ndarray:
        """Unit vector of the local flow at each agent ((0, 0) without a moving neighbour).

        Each moving neighbour j gives its heading relative to the agent's own, θ_j, at its
        longitudinal offset s_j along the agent's heading. On a curve θ grows with s, so the
        flow at the agent is the intercept of a least-squares line θ = a + b·s over its
        neighbours (the mean of θ_j when they give no spread in s).
        """
        n = len(view.agent_id)
        speed = np.hypot(view.vx, view.vy)
        moving = speed > MIN_FLOW_SPEED
        ux = np.where(moving, view.vx / np.where(moving, speed, 1.0), 0.0)
        uy = np.where(moving, view.vy / np.where(moving, speed, 1.0), 0.0)
        src = np.concatenate([view.edges_i, view.edges_j])  # the agent
        nbr = np.concatenate([view.edges_j, view.edges_i])  # its neighbour
        use = moving[src] & moving[nbr]
        src, nbr = src[use], nbr[use]
        theta = np.arctan2(
            ux[src] * uy[nbr] - uy[src] * ux[nbr], ux[src] * ux[nbr] + uy[src] * uy[nbr]
        )
        s = ux[src] * (view.x[nbr] - view.x[src]) + uy[src] * (view.y[nbr] - view.y[src])
        sums = np.zeros((5, n))
        for row, values in enumerate((np.ones(len(src)), s, s * s, theta, s * theta)):
            np.add.at(sums[row], src, values)
        w, ss, sss, st, sst = sums
        safe = np.where(w > 0, w, 1.0)
        mean_s, mean_t = ss / safe, st / safe
        var = sss / safe - mean_s**2
        slope = np.where(var > SPREAD_M2, (sst / safe - mean_s * mean_t) / np.where(
            var > SPREAD_M2, var, 1.0), 0.0)  # fmt: skip
        a = mean_t - slope * mean_s
        ok = w > 0
        c, sn = np.cos(a), np.sin(a)
        return np.stack(
            [np.where(ok, ux * c - uy * sn, 0.0), np.where(ok, ux * sn + uy * c, 0.0)], axis=1
        )

    def update(self, view: FrameView) -> list[Event]:
        """Events of this frame."""
        flow = self.flow_directions(view)
        size = max(2, round(self.window_s * view.rate))
        speed = np.hypot(view.vx, view.vy)
        out = []
        for k, agent in enumerate(view.agent_id):
            st = self._state.get(agent)
            if st is None or view.run[k] == 1:
                own = (
                    (view.vx[k] / speed[k], view.vy[k] / speed[k])
                    if speed[k] > MIN_FLOW_SPEED
                    else (0.0, 0.0)
                )
                st = _Lateral(deque(maxlen=size), deque(maxlen=size), own)
                self._state[agent] = st
            if flow[k, 0] or flow[k, 1]:
                st.flow = (float(flow[k, 0]), float(flow[k, 1]))
            fx, fy = st.flow
            lat = fx * float(view.vy[k]) - fy * float(view.vx[k])  # left of the flow positive
            if len(st.lat) == st.lat.maxlen:
                st.total -= st.lat[0]
            st.lat.append(lat)
            st.t.append(view.t)
            st.total += lat
            if view.t < st.quiet_until or abs(st.total) / view.rate < 0.9 * self.shift_m:
                continue
            moved = np.cumsum(st.lat) / view.rate
            total = float(moved[-1])
            if abs(total) < self.shift_m:
                continue
            half = np.flatnonzero(np.abs(moved) >= min(self.cross_m, abs(total)))[0]
            out.append(
                Event(agent, "lane_change", st.t[half], view.t, abs(total),
                      "left" if total > 0 else "right", self.name)
            )  # fmt: skip
            st.quiet_until = view.t + self.window_s
            st.lat.clear()
            st.t.clear()
            st.total = 0.0
        return out

    def forget(self, agent_ids: list[str]) -> None:
        """Drop gone agents."""
        for a in agent_ids:
            self._state.pop(a, None)

    def reset(self) -> None:
        """Drop everything."""
        self._state.clear()


@dataclass
class PaperPeaks:
    """The paper's SLE peaks, causal (see the module docstring).

    Attributes:
        column: which fit column the SLE is the absolute value of (index into
            ``FrameView.fits``: 1 = ζ_c′, 4 = ζ_d′).
        style: the style reported.
        window_s: trailing window [s].
        min_sle: smallest peak reported.
    """

    column: int = 1
    style: str = "sudden_lane_change"
    window_s: float = DEFAULT_PEAK_WINDOW_S
    min_sle: float = DEFAULT_MIN_SLE
    name: str = "paper"
    _state: dict[str, tuple[deque[float], deque[float]]] = field(default_factory=dict, repr=False)

    def update(self, view: FrameView) -> list[Event]:
        """Events of this frame."""
        size = max(3, round(self.window_s * view.rate) + 1)
        sle = np.abs(view.fits[:, self.column])
        out = []
        for k, agent in enumerate(view.agent_id):
            st = self._state.get(agent)
            if st is None or view.run[k] == 1:
                st = (deque(maxlen=size), deque(maxlen=size))
                self._state[agent] = st
            values, times = st
            values.append(float(sle[k]))
            times.append(view.t)
            if len(values) < 3:
                continue
            peak = values[-2]
            if peak >= self.min_sle and peak > values[-1] and peak >= max(values):
                out.append(Event(agent, self.style, times[-2], view.t, peak, "", self.name))
        return out

    def forget(self, agent_ids: list[str]) -> None:
        """Drop gone agents."""
        for a in agent_ids:
            self._state.pop(a, None)

    def reset(self) -> None:
        """Drop everything."""
        self._state.clear()


def default_detectors() -> list[LateralShift | PaperPeaks]:
    """The detectors ``stylepredict live`` runs: the lane-change cue and the paper's peaks."""
    return [LateralShift(), PaperPeaks()]
