"""Per-agent state of the live engine: ring buffers of the window length, nothing longer.

Everything an agent keeps is bounded by constants of the parameters (the polynomial window T,
the weaving history) and by the agents it met while it was in view, so memory follows the
agents in view, not the length of the drive.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from stylepredict.causal import weaving_history_frames
from stylepredict.styles import STYLES


class WeavingState:
    """The causal weaving detector of ``stylepredict.causal``, one frame at a time.

    Args:
        eps: ε of the sharpness [frames].
        half: half the weaving window [frames].
        tol: sharpness at or below this is a flat stretch.
    """

    def __init__(self, eps: int, half: int, tol: float) -> None:
        self.eps = eps
        self.span = 2 * half + 1
        self.tol = tol
        self.history = weaving_history_frames(eps, half)
        self.fit = np.zeros(self.history)  # fitted ζ_c of the last ``history`` frames
        self.reset()

    def reset(self) -> None:
        """Start a new contiguous run."""
        self.n = 0
        self.last_sign = 0.0
        self.last_index = -1
        self.last_d1 = 0.0
        self.emitted: deque[int] = deque()

    def step(self, fit: float, d1: float) -> tuple[float, float]:
        """Add one frame; return its (SLE, SIE) of weaving."""
        i = self.n
        self.n += 1
        self.fit[:-1] = self.fit[1:]
        self.fit[-1] = fit
        sie = 0.0
        sign = float(np.sign(d1))
        if sign != 0.0:
            if self.last_sign != 0.0 and sign == -self.last_sign:
                p = self.last_index
                # adjacent frames: the one nearer zero; across a run of zeros: its middle
                nearer = i if abs(d1) < abs(self.last_d1) else p
                c = nearer if p == i - 1 else (p + i) // 2
                sharp = self._sharpness(c, i)
                if sharp > self.tol:
                    sie = sharp
                    self.emitted.append(i)
            self.last_sign, self.last_index, self.last_d1 = sign, i, d1
        while self.emitted and self.emitted[0] <= i - self.span:
            self.emitted.popleft()
        return float(len(self.emitted)), sie

    def _sharpness(self, c: int, now: int) -> float:
        # history position of frame k: len - 1 - (now - k); a point older than the history is
        # placed at its oldest frame (as ``causal.causal_sharpness`` does)
        c = max(c, now - self.history + 1, 0)
        pc = self.history - 1 - (now - c)
        lo = max(pc - self.eps, self.history - 1 - now, 0)
        window = self.fit[lo : pc + 1]
        value = self.fit[pc]
        return float(np.max(np.abs(window - value)) / (1.0 + abs(value)))


class AgentState:
    """One agent's buffers.

    Attributes:
        index: a dense id in order of first appearance in the session (orders agents in a
            frame as the batch engine orders them).
        last_frame, last_t: the agent's latest frame and time [s].
        last_x, last_y: its latest position [m] (for a backward-difference velocity).
        run: frames in the current contiguous run.
        zc, zd: the last T values of ζ_c and ζ_d, oldest first.
        degree: ζ_d, accumulated over the agent's time in the session.
        partners: indices of every agent it has met.
        sle_max, t_sle: running maximum of each style's SLE and when it was reached [s].
    """

    def __init__(self, index: int, window: int, weaving: WeavingState) -> None:
        self.index = index
        self.last_frame = -(1 << 62)
        self.last_t = -np.inf
        self.last_x = 0.0
        self.last_y = 0.0
        self.run = 0
        self.zc = np.zeros(window)
        self.zd = np.zeros(window)
        self.degree = 0
        self.partners: set[int] = set()
        self.weaving = weaving
        self.sle_max = dict.fromkeys(STYLES, 0.0)
        self.t_sle = dict.fromkeys(STYLES, float("nan"))
        self.extra: dict[str, object] = {}

    def push(self, closeness: float, degree: float) -> int:
        """Append ζ_c, ζ_d; return the number of frames of the run now in the buffers."""
        self.zc[:-1] = self.zc[1:]
        self.zc[-1] = closeness
        self.zd[:-1] = self.zd[1:]
        self.zd[-1] = degree
        self.run += 1
        return min(self.run, len(self.zc))

    def new_run(self) -> None:
        """Forget the buffered run (a frame was skipped)."""
        self.run = 0
        self.weaving.reset()
