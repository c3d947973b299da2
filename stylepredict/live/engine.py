"""The causal engine: ``Session(params).push(frame) -> list[AgentBehavior]``.

Each push updates, for the agents of one time stamp, what the batch engine computes for the
whole log in causal mode (``EngineParams(causal=True)``): the frame's traffic graph and
closeness (the same numba kernels, on one frame), the accumulated degree (pairs met so far),
the one-sided Tikhonov polynomials of ζ_c and ζ_d over each agent's last T frames, and the
causal SLE/SIE of every style; then the detectors run on the frame. Agents not seen for
``forget_after_s`` are forgotten (their buffers and met pairs dropped), so memory follows the
agents in view.

**Frames out of order.** A frame whose number is not after the latest one is *late*: if its
time is within ``late_tolerance_s`` of the latest it is skipped and counted; further back, time
has jumped backwards (a looping log, a restarted source): the session resets with one warning.
A skipped frame number (a dropped frame) breaks every agent's run, as a gap in the tracks
breaks the batch engine's segments. A new ``episode_id`` resets the session silently.

**Agreement with the batch engine.** On one episode whose agents are never forgotten, every
number equals ``run_engine(tracks, causal=True)``'s (tests/live/test_equality.py): velocities
the source leaves out are backward differences at ``params.rate``, which must be the
episode's rate.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import polars as pl

from stylepredict.causal import weaving_half_frames
from stylepredict.errors import ConfigError
from stylepredict.features import EngineParams
from stylepredict.live.behavior import AgentBehavior, Detector, Event, FrameView
from stylepredict.live.frames import Frame, LiveError
from stylepredict.live.state import AgentState, WeavingState
from stylepredict.regression import PolynomialFilter, choose_alpha
from stylepredict.styles import STYLE_ABBREVIATIONS, STYLES
from stylepredict.tracks import DEFAULT_RATE_HZ

log = logging.getLogger(__name__)

DEFAULT_FORGET_S = 2.0  # [s] an agent unseen this long is gone from view
DEFAULT_LATE_TOLERANCE_S = 1.0  # [s] an older frame within this is late; further: time jumped
RULE_QUANTILE = 0.75  # the running-SLE rule: quantile of SLE_max over agents in view scoring 1
RULE_CAP = 3.0  # the rule's score is capped at this many quantiles
RULE_SLOPE = 4.0  # steepness of the rule's logistic
RULE_ZERO = 1e-9  # an SLE below this is rounding noise of the filters (a constant series)


@dataclass(frozen=True)
class LiveParams:
    """Parameters of a live session.

    Attributes:
        engine: the engine's parameters (radius, window, degree, α, basis, weaving); α must be
            a number or ``"auto"`` (GCV needs the whole log); noise must be 0.
        rate: the frame rate [Hz] of the input's grid (derivatives are per second).
        forget_after_s: an agent unseen for longer is forgotten [s].
        late_tolerance_s: see the module docstring [s].
    """

    engine: EngineParams = field(default_factory=EngineParams)
    rate: float = DEFAULT_RATE_HZ
    forget_after_s: float = DEFAULT_FORGET_S
    late_tolerance_s: float = DEFAULT_LATE_TOLERANCE_S

    def validate(self) -> LiveParams:
        """Check every parameter.

        Returns:
            self.

        Raises:
            ConfigError: the first parameter out of range.
        """
        self.engine.validate()
        if self.engine.alpha_rule() == "gcv":
            raise ConfigError("alpha 'gcv' needs the whole log: give a number or 'auto' live")
        if self.engine.centrality_noise or self.engine.position_noise:
            raise ConfigError("noise injection is a batch study: set it to 0 live")
        for name in ("rate", "forget_after_s", "late_tolerance_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be a positive number, got {value}")
        return self


@dataclass
class Counters:
    """What a session has seen."""

    frames: int = 0
    late: int = 0
    dropped: int = 0  # frame numbers skipped between consecutive frames
    malformed: int = 0
    resets: int = 0
    agents_seen: int = 0
    forgotten: int = 0
    last_error: str = ""


class Session:
    """A live behaviour session over one stream of frames.

    Args:
        params: the parameters (``LiveParams()`` by default).
        detectors: causal detectors run on every frame (``stylepredict.live.detectors``).
        on_warning: called with each one-line warning (default: ``logging``).

    Raises:
        ConfigError: bad parameters.
    """

    def __init__(
        self,
        params: LiveParams | None = None,
        detectors: Sequence[Detector] = (),
        on_warning: Callable[[str], None] | None = None,
    ) -> None:
        self.params = (params or LiveParams()).validate()
        e = self.params.engine
        self.detectors = list(detectors)
        self._warn = on_warning or log.warning
        rule = e.alpha_rule()
        self.alpha = choose_alpha(e.window, e.degree, e.basis, rule, e.target_kappa).alpha
        filt = PolynomialFilter(e.window, e.degree, self.alpha, e.basis, self.params.rate, True)
        self._kernels = [filt.kernels(m - 1, 0) for m in range(1, e.window + 1)]
        self._r2 = e.radius**2
        self._weave = weaving_half_frames(e.weaving(), self.params.rate)
        self.counters = Counters()
        self._clear()

    def _clear(self) -> None:
        self._agents: dict[str, AgentState] = {}
        self._next_index = 0
        self._last_frame: int | None = None
        self._last_t = -math.inf
        self._episode: str | None = None

    @property
    def agents_in_view(self) -> int:
        """Agents currently tracked (seen within ``forget_after_s``)."""
        return len(self._agents)

    def reset(self, reason: str = "") -> None:
        """Forget everything (counters are kept); warn with ``reason`` if given."""
        if reason:
            self._warn(reason)
        self._clear()
        for d in self.detectors:
            d.reset()
        self.counters.resets += 1

    def push(self, frame: Frame | pl.DataFrame) -> list[AgentBehavior]:
        """Add one time stamp's agents; return their behaviour (in the frame's order).

        Args:
            frame: a ``Frame`` or the tracks rows of one (episode, frame).

        Returns:
            One ``AgentBehavior`` per agent of the frame; [] for a late frame.

        Raises:
            LiveError: a malformed frame (counted in ``counters.malformed``; the session is
                unchanged and takes the next frame).
        """
        try:
            if isinstance(frame, pl.DataFrame):
                frame = Frame.from_tracks(frame)
            frame.check()
        except LiveError as exc:
            self.counters.malformed += 1
            self.counters.last_error = str(exc)
            raise
        if self._episode is not None and frame.episode_id != self._episode:
            self._clear()
            for d in self.detectors:
                d.reset()
        if self._last_frame is not None and frame.frame <= self._last_frame:
            if frame.t >= self._last_t - self.params.late_tolerance_s:
                self.counters.late += 1
                return []
            self.reset(
                f"{frame.source}: time went back from {self._last_t:.3f} s to {frame.t:.3f} s "
                f"(frame {self._last_frame} → {frame.frame}); live state reset"
            )
        if self._last_frame is not None and frame.frame > self._last_frame + 1:
            self.counters.dropped += frame.frame - self._last_frame - 1
        self._episode = frame.episode_id
        self._forget(frame.t)
        out = self._step(frame)
        self._last_frame = frame.frame
        self._last_t = frame.t
        self.counters.frames += 1
        return out

    def _forget(self, t: float) -> None:
        limit = self.params.forget_after_s
        gone = [k for k, s in self._agents.items() if t - s.last_t > limit]
        if not gone:
            return
        indices = {self._agents[k].index for k in gone}
        for k in gone:
            del self._agents[k]
        for s in self._agents.values():
            s.partners -= indices
        for d in self.detectors:
            d.forget(gone)
        self.counters.forgotten += len(gone)

    def _state(self, agent: str) -> AgentState:
        st = self._agents.get(agent)
        if st is None:
            e = self.params.engine
            eps, half = self._weave
            st = AgentState(self._next_index, e.window, WeavingState(eps, half, e.weaving().tol))
            self._next_index += 1
            self._agents[agent] = st
            self.counters.agents_seen += 1
        return st

    def _step(self, frame: Frame) -> list[AgentBehavior]:
        from stylepredict import _kernels

        n = len(frame.agent_id)
        if n == 0:
            return []
        states = [self._state(a) for a in frame.agent_id]
        index = np.fromiter((s.index for s in states), dtype=np.int64, count=n)
        order = np.argsort(index, kind="stable")
        ids = [frame.agent_id[k] for k in order]
        sts = [states[k] for k in order]
        x = np.ascontiguousarray(frame.x[order])
        y = np.ascontiguousarray(frame.y[order])
        vx = frame.vx[order].copy()
        vy = frame.vy[order].copy()
        rate = self.params.rate
        for k, s in enumerate(sts):
            cont = s.last_frame == frame.frame - 1
            if not math.isfinite(vx[k]):
                vx[k] = (x[k] - s.last_x) * rate if cont else 0.0
            if not math.isfinite(vy[k]):
                vy[k] = (y[k] - s.last_y) * rate if cont else 0.0
            if not cont:
                s.new_run()
        speed = np.hypot(vx, vy)
        offsets = np.array([0, n], dtype=np.int64)
        counts, x_order = _kernels.count_edges_frames_serial(offsets, x, y, self._r2)
        edge_offsets = np.array([0, counts[0]], dtype=np.int64)
        closeness, ei, ej, _ = _kernels.closeness_and_candidates_serial(
            offsets, np.array([-1], dtype=np.int64), index[order], x, y, self._r2,
            edge_offsets, x_order,
        )  # fmt: skip
        for i, j in zip(ei.tolist(), ej.tolist(), strict=True):
            a, b = sts[i], sts[j]
            if b.index in a.partners:
                continue
            a.partners.add(b.index)
            b.partners.add(a.index)
            if speed[i] > speed[j]:
                a.degree += 1
            elif speed[j] > speed[i]:
                b.degree += 1
        fits = np.empty((n, 6))
        runs = np.empty(n, dtype=np.int64)
        out: list[AgentBehavior] = []
        t = frame.t
        for k, s in enumerate(sts):
            m = s.push(float(closeness[k]), float(s.degree))
            runs[k] = s.run
            h0, h1, h2 = self._kernels[m - 1]
            wc = s.zc[len(s.zc) - m :]
            wd = s.zd[len(s.zd) - m :]
            cf, c1, c2 = float(h0 @ wc), float(h1 @ wc), float(h2 @ wc)
            df, d1, d2 = float(h0 @ wd), float(h1 @ wd), float(h2 @ wd)
            fits[k] = (cf, c1, c2, df, d1, d2)
            sle_w, sie_w = s.weaving.step(cf, c1)
            sle = {
                "overspeeding": abs(d1),
                "overtaking": abs(c1),
                "sudden_lane_change": abs(c1),
                "weaving": sle_w,
            }
            sie = {
                "overspeeding": abs(d2),
                "overtaking": abs(c2),
                "sudden_lane_change": abs(c2),
                "weaving": sie_w,
            }
            for style in STYLES:
                if sle[style] > s.sle_max[style] or not math.isfinite(s.t_sle[style]):
                    s.sle_max[style] = sle[style]
                    s.t_sle[style] = t
            s.last_frame, s.last_t = frame.frame, t
            s.last_x, s.last_y = float(x[k]), float(y[k])
            out.append(
                AgentBehavior(
                    episode_id=frame.episode_id, agent_id=ids[k], frame=frame.frame, t=t,
                    x=float(x[k]), y=float(y[k]), closeness=float(closeness[k]),
                    degree=float(s.degree), closeness_fit=cf, closeness_d1=c1,
                    closeness_d2=c2, degree_fit=df, degree_d1=d1, degree_d2=d2,
                    sle=sle, sie=sie, sle_max=dict(s.sle_max), t_sle=dict(s.t_sle),
                )
            )  # fmt: skip
        if self.detectors:
            view = FrameView(
                t, frame.frame, rate, ids, x, y, vx, vy, closeness,
                np.array([s.degree for s in sts], dtype=np.float64), fits, runs, ei, ej,
            )  # fmt: skip
            at = {b.agent_id: b for b in out}
            for d in self.detectors:
                for ev in d.update(view):
                    at[ev.agent_id].events.append(ev)
        self._rule(out)
        back = np.empty(n, dtype=np.int64)
        back[order] = np.arange(n)
        return [out[k] for k in back]

    def _rule(self, out: list[AgentBehavior]) -> None:
        """The causal running-SLE rule: r_s = SLE_max_s / q_s with q_s the ``RULE_QUANTILE``
        of SLE_max_s over the agents in view; p_aggressive = logistic(slope · (max_s
        min(r_s, cap) − 1)); the dominant style is the argmax of r_s."""
        table = np.array([[s.sle_max[st] for st in STYLES] for s in self._agents.values()])
        q = np.quantile(np.where(table < RULE_ZERO, 0.0, table), RULE_QUANTILE, axis=0)
        for b in out:
            r = [
                b.sle_max[st] / qs if qs > 0 and b.sle_max[st] >= RULE_ZERO else 0.0
                for st, qs in zip(STYLES, q, strict=True)
            ]
            best = int(np.argmax(r))
            score = min(max(r), RULE_CAP)
            b.p_aggressive = 1.0 / (1.0 + math.exp(-RULE_SLOPE * (score - 1.0)))
            b.dominant_style = STYLE_ABBREVIATIONS[STYLES[best]] if r[best] > 0 else ""


def warm_up(params: LiveParams | None = None) -> None:
    """Run a throwaway session on a few tiny frames, so that loading the compiled kernels
    (tenths of a second on the first call) does not land on the first real frame."""
    s = Session(params)
    for k in range(3):
        s.push(
            Frame(
                k, k / s.params.rate, ["a", "b", "c"], np.array([0.0, 5.0, 9.0]) + k,
                np.array([0.0, 1.0, 30.0]), np.full(3, np.nan), np.full(3, np.nan), "warm-up",
            )
        )  # fmt: skip


def events_of(behaviors: Sequence[AgentBehavior]) -> list[Event]:
    """Every event of a list of behaviours."""
    return [e for b in behaviors for e in b.events]
