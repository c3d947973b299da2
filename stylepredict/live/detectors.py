"""Causal detectors for the live engine (the ``Detector`` interface of ``live.behavior``).

- ``Kinematic`` (``stylepredict.live.kinematic``) — the detection package's map-free kinematic
  detector (lane change, sudden lane change, overtaking, weaving, overspeeding) in causal form:
  its events equal ``stylepredict.detect`` on a causal flow frame.
- ``PaperPeaks`` — the paper's detector (SPEC §5: an event where a style's SLE peaks) in causal
  form: for each style it watches, a frame whose SLE is the maximum of the trailing window
  ``[k − W, k]`` and above ``min_sle`` fires one frame later (the next frame confirms the
  peak), placed at the peak. Its threshold was not tuned on real data.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from stylepredict.live.behavior import Detector, Event, FrameView
from stylepredict.live.kinematic import Kinematic

DEFAULT_PEAK_WINDOW_S = 4.0  # [s] trailing window of the peak detector
DEFAULT_MIN_SLE = 0.02  # [1/s] smallest |ζ_c′| peak reported by the peak detector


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

    def forget(self, agent_ids: list[str]) -> list[Event]:
        """Drop gone agents (a peak is decided at the frame after it: nothing is left)."""
        for a in agent_ids:
            self._state.pop(a, None)
        return []

    def finish(self) -> list[Event]:
        """Nothing is undecided at the end."""
        return []

    def reset(self) -> None:
        """Drop everything."""
        self._state.clear()


def default_detectors() -> list[Detector]:
    """The detectors ``stylepredict live`` runs: the kinematic detector and the paper's peaks."""
    return [Kinematic(), PaperPeaks()]
