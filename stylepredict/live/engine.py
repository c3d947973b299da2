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
from dataclasses import dataclass, field, replace

import numpy as np
import polars as pl

from stylepredict.engine.causal import weaving_half_frames, weaving_history_frames
from stylepredict.engine.features import EngineParams
from stylepredict.engine.regression import PolynomialFilter, choose_alpha
from stylepredict.engine.styles import STYLE_ABBREVIATIONS, STYLES
from stylepredict.errors import ConfigError
from stylepredict.live.behavior import AgentBehavior, Detector, Event, FrameView
from stylepredict.live.frames import Frame, LiveError
from stylepredict.tracks import DEFAULT_RATE_HZ

log = logging.getLogger(__name__)

DEFAULT_FORGET_S = 2.0  # [s] an agent unseen this long is gone from view
DEFAULT_LATE_TOLERANCE_S = 1.0  # [s] an older frame within this is late; further: time jumped
# [Hz] the highest frame rate a session takes: trackers publish at 10–100 Hz, and the
# per-agent histories are seconds × rate long (1e9, a typo, asked for 2.3 TiB)
MAX_RATE_HZ = 1000.0
WARM_UP_FRAMES = 80  # frames of synthetic traffic `warm_up` runs (8 s at 10 Hz)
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
        if self.rate > MAX_RATE_HZ:
            raise ConfigError(
                f"rate must be at most {MAX_RATE_HZ:g} Hz (the grid's frame rate), "
                f"got {self.rate:g}"
            )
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


INITIAL_SLOTS = 64  # agent slots allocated at start; doubled when full


class _Slots:
    """Per-agent state in flat arrays indexed by slot (slots of forgotten agents are reused)."""

    zc: np.ndarray  # (slots, T) ζ_c of the run's last T frames, oldest first
    zd: np.ndarray  # (slots, T) ζ_d
    run: np.ndarray  # frames of the current contiguous run
    fit_hist: np.ndarray  # (slots, H) fitted ζ_c of the weaving history
    w_sign: np.ndarray  # weaving: sign of the last nonzero ζ_c′
    w_index: np.ndarray  # weaving: its run index
    w_d1: np.ndarray  # weaving: its value
    w_emit: np.ndarray  # (slots, span) run indices of the last kept points
    last_frame: np.ndarray
    last_t: np.ndarray  # [s]
    last_x: np.ndarray  # [m]
    last_y: np.ndarray  # [m]
    degree: np.ndarray  # ζ_d (a count, as float)
    index: np.ndarray  # session index (order of first appearance), −1 when free
    sle_max: np.ndarray  # (slots, styles) running maximum of each SLE
    t_sle: np.ndarray  # (slots, styles) when it was reached [s]

    def __init__(self, window: int, hist: int, span: int, n_styles: int) -> None:
        self.window, self.hist, self.span, self.n_styles = window, hist, span, n_styles
        self.capacity = 0
        self.free: list[int] = []
        self._grow(INITIAL_SLOTS)

    def _grow(self, capacity: int) -> None:
        old = self.capacity

        def grow(name: str, shape: tuple[int, ...], dtype: type, fill: float) -> None:
            a: np.ndarray = np.full((capacity, *shape), fill, dtype=dtype)
            if old:
                a[:old] = getattr(self, name)
            setattr(self, name, a)

        grow("zc", (self.window,), np.float64, 0.0)
        grow("zd", (self.window,), np.float64, 0.0)
        grow("run", (), np.int64, 0)
        grow("fit_hist", (self.hist,), np.float64, 0.0)
        grow("w_sign", (), np.float64, 0.0)
        grow("w_index", (), np.int64, -1)
        grow("w_d1", (), np.float64, 0.0)
        grow("w_emit", (self.span,), np.int64, -(1 << 62))
        grow("last_frame", (), np.int64, -(1 << 62))
        grow("last_t", (), np.float64, -np.inf)
        grow("last_x", (), np.float64, 0.0)
        grow("last_y", (), np.float64, 0.0)
        grow("degree", (), np.float64, 0.0)
        grow("index", (), np.int64, -1)
        grow("sle_max", (self.n_styles,), np.float64, 0.0)
        grow("t_sle", (self.n_styles,), np.float64, np.nan)
        self.free.extend(range(capacity - 1, old - 1, -1))
        self.capacity = capacity

    def take(self, index: int) -> int:
        """A slot for a new agent with session index ``index``."""
        if not self.free:
            self._grow(2 * self.capacity)
        s = self.free.pop()
        self.last_frame[s] = -(1 << 62)
        self.last_t[s] = -np.inf
        self.degree[s] = 0.0
        self.index[s] = index
        self.sle_max[s] = 0.0
        self.t_sle[s] = np.nan
        self.run[s] = 0
        return s

    def give_back(self, slot: int) -> None:
        self.index[slot] = -1
        self.free.append(slot)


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
        self._table = filt.causal_table()
        self._r2 = e.radius**2
        self._eps, half = weaving_half_frames(e.weaving(), self.params.rate)
        self._hist = weaving_history_frames(self._eps, half)
        self._span = 2 * half + 1
        self._tol = e.weaving().tol
        self.counters = Counters()
        #: every event decided by the last ``push`` (or ``finish``), of agents in its frame
        #: and of agents it forgot or flushed
        self.last_events: list[Event] = []
        self._clear()

    def _clear(self) -> None:
        self._slot_of: dict[str, int] = {}
        self._partners: dict[int, set[int]] = {}  # slot → session indices met
        self._slots = _Slots(self.params.engine.window, self._hist, self._span, len(STYLES))
        self._next_index = 0
        self._last_frame: int | None = None
        self._last_t = -math.inf
        self._episode: str | None = None

    @property
    def agents_in_view(self) -> int:
        """Agents currently tracked (seen within ``forget_after_s``)."""
        return len(self._slot_of)

    def partners_of(self, agent: str) -> int:
        """How many agents ``agent`` has met (and that are still in view)."""
        return len(self._partners[self._slot_of[agent]])

    def reset(self, reason: str = "") -> None:
        """Forget everything (counters are kept); warn with ``reason`` if given.

        The detectors' undecided events are decided first (``finish``) and kept in
        ``last_events``."""
        if reason:
            self._warn(reason)
        self.last_events = self._flush()
        self._clear()
        for d in self.detectors:
            d.reset()
        self.counters.resets += 1

    def finish(self) -> list[Event]:
        """The stream ended: the events the detectors still had open, decided now.

        Returns:
            The events (also in ``last_events``); the detectors start afresh afterwards.
        """
        self.last_events = self._flush()
        return self.last_events

    def _flush(self) -> list[Event]:
        return self._stamp([e for d in self.detectors for e in d.finish()])

    def _stamp(self, events: list[Event]) -> list[Event]:
        """The events with the session's episode where the detector left it out."""
        episode = self._episode or ""
        return [e if e.episode_id else replace(e, episode_id=episode) for e in events]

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
        self.last_events = []
        if self._episode is not None and frame.episode_id != self._episode:
            flushed = self._flush()
            self._clear()
            for d in self.detectors:
                d.reset()
            self.last_events = flushed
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
        sl = self._slots
        limit = self.params.forget_after_s
        gone = [k for k, s in self._slot_of.items() if t - sl.last_t[s] > limit]
        if not gone:
            return
        indices = set()
        for k in gone:
            s = self._slot_of.pop(k)
            indices.add(int(sl.index[s]))
            del self._partners[s]
            sl.give_back(s)
        for met in self._partners.values():
            met -= indices
        for d in self.detectors:
            self.last_events += self._stamp(d.forget(gone))
        self.counters.forgotten += len(gone)

    def _slot(self, agent: str) -> int:
        s = self._slot_of.get(agent)
        if s is None:
            s = self._slots.take(self._next_index)
            self._next_index += 1
            self._slot_of[agent] = s
            self._partners[s] = set()
            self.counters.agents_seen += 1
        return s

    def _step(self, frame: Frame) -> list[AgentBehavior]:
        from stylepredict.engine import _kernels
        from stylepredict.engine._causal_kernels import live_step

        n = len(frame.agent_id)
        if n == 0:
            return []
        sl = self._slots
        slots_in = np.fromiter((self._slot(a) for a in frame.agent_id), dtype=np.int64, count=n)
        order = np.argsort(sl.index[slots_in], kind="stable")
        slots = slots_in[order]
        ids = [frame.agent_id[k] for k in order]
        x = np.ascontiguousarray(frame.x[order], dtype=np.float64)
        y = np.ascontiguousarray(frame.y[order], dtype=np.float64)
        rate = self.params.rate
        cont = sl.last_frame[slots] == frame.frame - 1
        vx = frame.vx[order].astype(np.float64)
        vy = frame.vy[order].astype(np.float64)
        fill = ~np.isfinite(vx)
        vx[fill] = np.where(cont[fill], (x[fill] - sl.last_x[slots[fill]]) * rate, 0.0)
        fill = ~np.isfinite(vy)
        vy[fill] = np.where(cont[fill], (y[fill] - sl.last_y[slots[fill]]) * rate, 0.0)
        speed = np.hypot(vx, vy)
        offsets = np.array([0, n], dtype=np.int64)
        index = np.ascontiguousarray(sl.index[slots])
        counts, x_order = _kernels.count_edges_frames_serial(offsets, x, y, self._r2)
        edge_offsets = np.array([0, counts[0]], dtype=np.int64)
        closeness, ei, ej, _ = _kernels.closeness_and_candidates_serial(
            offsets, np.array([-1], dtype=np.int64), index, x, y, self._r2,
            edge_offsets, x_order,
        )  # fmt: skip
        partners = self._partners
        idx = index.tolist()
        sl_list = slots.tolist()
        for i, j in zip(ei.tolist(), ej.tolist(), strict=True):
            met = partners[sl_list[i]]
            if idx[j] in met:
                continue
            met.add(idx[j])
            partners[sl_list[j]].add(idx[i])
            if speed[i] > speed[j]:
                sl.degree[sl_list[i]] += 1.0
            elif speed[j] > speed[i]:
                sl.degree[sl_list[j]] += 1.0
        fits = np.empty((n, 6))
        weave = np.empty((n, 2))
        live_step(
            slots, closeness, np.ascontiguousarray(sl.degree[slots]), ~cont, sl.zc, sl.zd,
            sl.run, self._table, sl.fit_hist, sl.w_sign, sl.w_index, sl.w_d1, sl.w_emit,
            self._eps, self._tol, fits, weave,
        )  # fmt: skip
        t = frame.t
        sle = np.column_stack(
            [np.abs(fits[:, 4]), np.abs(fits[:, 1]), np.abs(fits[:, 1]), weave[:, 0]]
        )
        sie = np.column_stack(
            [np.abs(fits[:, 5]), np.abs(fits[:, 2]), np.abs(fits[:, 2]), weave[:, 1]]
        )
        best = sl.sle_max[slots]
        t_best = sl.t_sle[slots]
        up = (sle > best) | ~np.isfinite(t_best)
        best = np.where(up, sle, best)
        t_best = np.where(up, t, t_best)
        sl.sle_max[slots] = best
        sl.t_sle[slots] = t_best
        sl.last_frame[slots] = frame.frame
        sl.last_t[slots] = t
        sl.last_x[slots] = x
        sl.last_y[slots] = y
        p, dominant = self._rule(best)
        degree = sl.degree[slots]
        rows = np.column_stack([x, y, closeness, degree, fits]).tolist()
        sle_l, sie_l, best_l, tb_l = sle.tolist(), sie.tolist(), best.tolist(), t_best.tolist()
        out = []
        for k in range(n):
            bx, by, c0, d0, cf, c1, c2, df, d1, d2 = rows[k]
            out.append(AgentBehavior(
                frame.episode_id, ids[k], frame.frame, t, bx, by, c0, d0, cf, c1, c2, df, d1, d2,
                dict(zip(STYLES, sle_l[k], strict=True)),
                dict(zip(STYLES, sie_l[k], strict=True)),
                dict(zip(STYLES, best_l[k], strict=True)),
                dict(zip(STYLES, tb_l[k], strict=True)),
                p[k], dominant[k],
            ))  # fmt: skip
        if self.detectors:
            view = FrameView(
                t, frame.frame, rate, ids, x, y, vx, vy, closeness, degree, fits,
                sl.run[slots].copy(), ei, ej, frame.episode_id,
            )  # fmt: skip
            at = {b.agent_id: b for b in out}
            for d in self.detectors:
                fired = self._stamp(d.update(view))
                self.last_events += fired
                for ev in fired:
                    b = at.get(ev.agent_id)
                    if b is not None:
                        b.events.append(ev)
        back = np.empty(n, dtype=np.int64)
        back[order] = np.arange(n)
        return [out[k] for k in back.tolist()]

    def _rule(self, sle_max: np.ndarray) -> tuple[list[float], list[str]]:
        """The causal running-SLE rule: r_s = SLE_max_s / q_s with q_s the ``RULE_QUANTILE``
        of SLE_max_s over the agents in view; p_aggressive = logistic(slope · (max_s
        min(r_s, cap) − 1)); the dominant style is the argmax of r_s."""
        active = np.fromiter(self._slot_of.values(), dtype=np.int64)
        table = self._slots.sle_max[active]
        q = np.quantile(np.where(table < RULE_ZERO, 0.0, table), RULE_QUANTILE, axis=0)
        ok = (sle_max >= RULE_ZERO) & (q > 0)
        r = np.where(ok, sle_max / np.where(q > 0, q, 1.0), 0.0)
        best = np.argmax(r, axis=1)
        score = np.minimum(r.max(axis=1), RULE_CAP)
        p = 1.0 / (1.0 + np.exp(-RULE_SLOPE * (score - 1.0)))
        abbrev = [STYLE_ABBREVIATIONS[s] for s in STYLES]
        dominant = [abbrev[b] if r[k, b] > 0 else "" for k, b in enumerate(best.tolist())]
        return p.tolist(), dominant


def warm_up(params: LiveParams | None = None, detectors: Sequence[Detector] | None = None) -> None:
    """Run a throwaway session, with its own detectors, over ``WARM_UP_FRAMES`` frames of
    synthetic ring traffic, so that loading the compiled kernels (tenths of a second each on
    the first call, seconds where numba's cache is empty) does not land on the first real
    frames. The live kernels run on every frame with neighbours, so a fixed number of frames
    loads them at any rate (``tests/live/test_warm_up.py``, at 10 and 50 Hz) and keeps the
    warm-up's time from growing in step with the rate (0.33 s at 10 Hz, 0.42 s at 100 Hz, with
    the kernels cached).

    Args:
        params: the real session's parameters.
        detectors: fresh detectors of the kinds the real session runs (they are used up here);
            ``default_detectors()`` when None, the ones ``stylepredict live`` runs.

    The traffic has neighbours in the same direction and lane changes, so that the flow frame's
    and the detectors' kernels run too (the test checks that no kernel is first loaded on a
    real frame after this).
    """
    from stylepredict.live.detectors import default_detectors
    from stylepredict.live.replay import tracks_frames
    from stylepredict.live.synthetic import ring_traffic

    p = params or LiveParams()
    s = Session(p, list(detectors) if detectors is not None else default_detectors())
    tracks = ring_traffic(
        n_agents=8, duration_s=WARM_UP_FRAMES / p.rate, rate=p.rate, lane_changes_per_min=20.0,
        seed=0, episode_id="warm-up",
    )  # fmt: skip
    for frame in tracks_frames(tracks, "warm-up"):  # as `stylepredict live` pushes a log's
        s.push(frame)


def events_of(behaviors: Sequence[AgentBehavior]) -> list[Event]:
    """Every event of a list of behaviours."""
    return [e for b in behaviors for e in b.events]
