"""Lateral moves the road makes: a move that most vehicles passing the same place also make.

A lane change is a lateral move against the flow that the driver chooses. Some lateral moves
against the local flow are the road's: an on-ramp converging on the carriageway, an off-ramp
diverging from it, a lane shift, a curve the flow frame lags behind at a track's end. There,
every vehicle that passes the place where the move starts makes the same move. The check,
map-free and offline (it reads the whole episode):

- the path runs from P0 to P1: from ``t_start`` or ``t − span_s``, whichever is earlier, to
  ``t_end`` or ``t + span_s``, whichever is later, within the track, so that it starts and
  ends inside lanes, among lane keepers (a change of held lane is timed over its last metre
  across, and at a lane boundary most of those who pass are changing lanes there too). In
  the flow frame at P0 (unit direction u, left normal n) it goes ``L`` along the road. Paths
  shorter than ``min_along_m`` along the road (queued traffic) are not checked;
- a *passer* is another vehicle of the episode whose track passes P0 within ``lateral_m``
  across the flow (the sample nearest P0 along the road, or the point between two samples),
  heading within ``max_heading_deg`` of u, and is seen again ``L`` further along the road;
- the passer *follows the path* when, at every eighth of ``L`` along the road, its offset
  across u from its own passage point is within ``same_m`` of the path's offset from P0. A
  keeper on a curve follows a keeper's path (both bend with the road) but not a lane changer's,
  which ends a lane width away; a lane change swung across a boundary and back ends where the
  keepers do but leaves them by a metre or more in between;
- with at least ``min_passers`` passers of whom at least ``share`` follow the same path, the
  move is the road's, not a lane change, unless the place where it ends says otherwise:
- *arrivals* are the same read backwards in time: the other vehicles whose track goes through
  P1 (flow frame at P1), seen ``L`` earlier, and they *came along the path* when their offsets
  back along the road follow the path's. With at least ``min_passers`` arrivals of whom fewer
  than ``share`` came along the path, the move ends among traffic that got there otherwise:
  through traffic of the lane it moves into. That is a lane change even where every passer
  of P0 makes it: a merge at a taper (an acceleration lane that ends, a lane drop), where
  everyone in the ending lane must move over, into a lane with traffic of its own. A curve,
  a lane shift or an on-ramp converging on a lane of its own ends among vehicles that came
  the same way, and stays the road's. Fewer arrivals than ``min_passers``, or a path not
  checked from P1 (no flow there, or under ``min_along_m`` in its frame), decide nothing
  (the passers' verdict stands).

A vehicle in the next lane ends a lane width (2.7 m or more, the lane model's narrowest
lattice) from a lane changer's path, a vehicle following it within a metre; a lane change that
other drivers also make at the same place (before an exit) is made by few of those who pass
there. Where the ending lane's traffic is at least as dense as the through traffic it merges
into, half or more of the arrivals at P1 came along the path (a tie stays the road's) and the
merge is taken for the road's: a limitation, documented in docs/DETECTION.md. Designed on
hand-built ramps and tapers (``tests/detect/test_road_paths.py``); the thresholds are
geometric, not fitted on any data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from stylepredict.detection.signals import Signals
from stylepredict.errors import ConfigError

DEFAULT_SHARE = 0.5  # [-] share of passers following the same path that makes it the road's
DEFAULT_MIN_PASSERS = 3  # passers needed before the check decides
DEFAULT_LATERAL_M = 1.0  # [m] a passer goes through P0 within this across the flow
DEFAULT_SAME_M = 1.0  # [m] a passer's displacement within this of the move's is the same path
DEFAULT_MIN_ALONG_M = 5.0  # [m] moves shorter than this along the road are not checked
DEFAULT_MAX_HEADING_DEG = 30.0  # [deg] a passer heads within this of the flow at P0
DEFAULT_SPAN_S = 2.0  # [s] the path read is at least the event time ± this (a whole lane change)
PATH_SAMPLES = 9  # points along the path (every eighth of L) where a passer must follow it
_SAMPLE_STEPS = np.arange(PATH_SAMPLES, dtype=np.float64)
_NONE = np.zeros(0, dtype=np.int64)  # no rows
_SAMPLE_STEPS.flags.writeable = _NONE.flags.writeable = False  # shared by every path
PASS_WINDOW = 64  # rows of a passer read at first (grown × 4 until it is seen L further on)
MAX_STEP_M = 10.0  # [m] longest position step looked for around P0 (36 m/s at 10 Hz: 3.6 m)


@dataclass(frozen=True)
class RoadPathParams:
    """Parameters of the road-path check (the module docstring); ``share = 0`` turns it off."""

    share: float = DEFAULT_SHARE
    min_passers: int = DEFAULT_MIN_PASSERS
    lateral_m: float = DEFAULT_LATERAL_M
    same_m: float = DEFAULT_SAME_M
    min_along_m: float = DEFAULT_MIN_ALONG_M
    max_heading_deg: float = DEFAULT_MAX_HEADING_DEG
    span_s: float = DEFAULT_SPAN_S

    def validate(self) -> RoadPathParams:
        """Check the parameters.

        Returns:
            self.

        Raises:
            ConfigError: a parameter out of range.
        """
        if not 0.0 <= self.share <= 1.0:
            raise ConfigError(f"road-path share must be in [0, 1], got {self.share}")
        if self.min_passers < 1:
            raise ConfigError(f"road-path min_passers must be ≥ 1, got {self.min_passers}")
        for name in ("lateral_m", "same_m", "min_along_m", "max_heading_deg", "span_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"road-path {name} must be a finite number > 0, got {value}")
        return self


@dataclass(frozen=True)
class PathRows:
    """What the check reads of every row (agent-major order, as ``FlowFrame``)."""

    x: np.ndarray
    y: np.ndarray
    hx: np.ndarray
    hy: np.ndarray
    ux: np.ndarray
    uy: np.ndarray
    run_start: np.ndarray
    run_end: np.ndarray
    episode: np.ndarray  # per row, an integer code of its episode
    agent: np.ndarray  # per row, an integer code of its (episode, agent)


def path_rows(signals: Signals) -> PathRows:
    """The rows of a signals table as the check reads them."""
    f = signals.flow
    ep, ag = f.episodes, f.agents
    new_ep = np.concatenate([[False], ep[1:] != ep[:-1]]) if len(ep) else np.zeros(0, bool)
    new_ag = new_ep | (np.concatenate([[False], ag[1:] != ag[:-1]]) if len(ag) else new_ep)
    return PathRows(
        x=f.x,
        y=f.y,
        hx=f.hx,
        hy=f.hy,
        ux=f.ux,
        uy=f.uy,
        run_start=f.run_start,
        run_end=f.run_end,
        episode=np.cumsum(new_ep),
        agent=np.cumsum(new_ag),
    )


class _Path(NamedTuple):
    """A path to check (``RoadPaths._path``): its episode, the flow frame at P0, its length
    along it, the sample points and the path's offsets there, and the other vehicles' rows
    near P0."""

    episode: int
    ux: float
    uy: float
    x0: float
    y0: float
    along: float
    samples: np.ndarray
    own: np.ndarray
    near: np.ndarray
    reach: float


class RoadPaths:
    """The road-path check over one table's rows; KD-trees are built per episode on demand."""

    def __init__(self, rows: PathRows, params: RoadPathParams | None = None) -> None:
        self.rows = rows
        self.p = (params or RoadPathParams()).validate()
        self._trees: dict[int, tuple[cKDTree, np.ndarray, float]] = {}
        self._backwards: RoadPaths | None = None

    def backwards(self) -> RoadPaths:
        """The same check on the rows read backwards in time (built on first use): row ``i``
        is row ``n − 1 − i`` there, headings and flow directions turned round, so its passers
        of a path are the arrivals of the path reversed."""
        if self._backwards is None:
            r, n = self.rows, len(self.rows.x)
            rev = PathRows(
                x=r.x[::-1],
                y=r.y[::-1],
                hx=-r.hx[::-1],
                hy=-r.hy[::-1],
                ux=-r.ux[::-1],
                uy=-r.uy[::-1],
                run_start=n - r.run_end[::-1],
                run_end=n - r.run_start[::-1],
                episode=r.episode[::-1],
                agent=r.agent[::-1],
            )
            self._backwards = RoadPaths(rev, self.p)
        return self._backwards

    def arrivals(self, first: int, last: int) -> tuple[int, int]:
        """(arrivals at P1, arrivals that came along the path) of the path from row ``first``
        to row ``last``: ``counts`` of the path reversed, on the rows read backwards."""
        n = len(self.rows.x)
        return self.backwards().counts(n - 1 - last, n - 1 - first)

    def _tree(self, episode: int) -> tuple[cKDTree, np.ndarray, float]:
        if episode not in self._trees:
            r = self.rows
            idx = np.flatnonzero(r.episode == episode)
            step = np.hypot(np.diff(r.x[idx]), np.diff(r.y[idx]))
            same_run = r.run_start[idx[1:]] == r.run_start[idx[:-1]]
            step = step[same_run & np.isfinite(step)]
            reach = min(MAX_STEP_M, float(step.max())) if step.size else 0.0
            idx = idx[np.isfinite(r.x[idx]) & np.isfinite(r.y[idx])]  # a tree needs finite points
            self._trees[episode] = (cKDTree(np.column_stack([r.x[idx], r.y[idx]])), idx, reach)
        return self._trees[episode]

    def _path(self, first: int, last: int, near: bool = True) -> _Path | None:
        """The path from row ``first`` to ``last`` and the other vehicles' rows near P0 (left
        empty with ``near=False``, for ``_could_follow``; ``_near`` fills them); None where the
        path is not checked."""
        r, p = self.rows, self.p
        ux, uy = float(r.ux[first]), float(r.uy[first])
        x, y = r.x[first : last + 1], r.y[first : last + 1]
        finite = math.isfinite(ux) and math.isfinite(uy)
        if not (finite and np.isfinite(x).all() and np.isfinite(y).all()):
            return None  # no flow at P0, or a position missing along the path
        x0, y0 = float(x[0]), float(y[0])
        own_a, own_b = _frame(x, y, x0, y0, ux, uy)
        along = float(own_a[-1])
        if not along >= p.min_along_m:
            return None
        # np.linspace(0, along, PATH_SAMPLES), its own arithmetic without its overhead
        samples = _SAMPLE_STEPS * (along / (PATH_SAMPLES - 1))
        samples[-1] = along
        own = np.interp(samples, np.maximum.accumulate(own_a), own_b)
        _, _, reach = self._tree(int(r.episode[first]))
        path = _Path(int(r.episode[first]), ux, uy, x0, y0, along, samples, own, _NONE, reach)
        return self._near(path, first) if near else path

    def _near(self, path: _Path, first: int) -> _Path:
        """``path`` with the other vehicles' rows near P0 (the mover's row ``first``)."""
        r = self.rows
        tree, idx, reach = self._tree(path.episode)
        near = idx[tree.query_ball_point((path.x0, path.y0), self.p.lateral_m + 0.5 * reach + 1e-9)]
        return path._replace(near=np.sort(near[r.agent[near] != r.agent[first]]))

    def _only(
        self, path: _Path, agents: set[int] | None = None, runs: np.ndarray | None = None
    ) -> _Path:
        """The path with only these vehicles' (``PathRows.agent`` codes) or runs' rows near P0."""
        near = path.near
        if agents is not None:
            near = near[np.isin(self.rows.agent[near], list(agents))]
        if runs is not None:
            near = near[np.isin(self.rows.run_start[near], runs)]
        return path._replace(near=near)

    def counts_reference(
        self, first: int, last: int, only: set[int] | None = None
    ) -> tuple[int, int]:
        """``counts`` one passer at a time (the plain form ``counts`` is tested against)."""
        path = self._path(first, last)
        return (0, 0) if path is None else self._counts_plain(self._only(path, only))

    def counts(self, first: int, last: int, only: set[int] | None = None) -> tuple[int, int]:
        """(passers, passers following the path) of the path from row ``first`` to row ``last``
        of one run; (0, 0) where it is not checked. ``only``: count only these vehicles
        (``PathRows.agent`` codes). Every passer's first ``PASS_WINDOW`` rows from P0 are read
        at once; a passer not seen ``L`` further on within them is read by the plain form."""
        path = self._path(first, last)
        return (0, 0) if path is None else self._counts_at_once(self._only(path, only))

    def _counts_plain(self, path: _Path) -> tuple[int, int]:
        r, p = self.rows, self.p
        _, ux, uy, x0, y0, along, samples, own, near, reach = path
        cos_max = math.cos(math.radians(p.max_heading_deg))
        passers = same = 0
        runs, first_near = np.unique(r.run_start[near], return_index=True)
        for run, k_near in zip(runs, near[first_near], strict=True):
            # the rows of this run from just before its first sample near P0, in windows that
            # grow until the run is seen L further on (most are within the first)
            run_end = int(r.run_end[run])
            lo = max(int(run), int(k_near) - 2)
            width = PASS_WINDOW
            while True:
                hi = min(run_end, lo + width)
                a, b = _frame(r.x[lo:hi], r.y[lo:hi], x0, y0, ux, uy)
                if hi == run_end or a.max() >= along:
                    break
                width *= 4
            at = _crossing(a, 0.0, 0.5 * reach)
            if at is None:
                continue
            k = min(int(at), hi - lo - 1)
            heading = r.hx[lo + k] * ux + r.hy[lo + k] * uy
            b0 = _interp(b, at)
            if not (heading >= cos_max and abs(b0) <= p.lateral_m):
                continue
            later = _crossing(a[k:], along, 0.5 * reach)
            if later is None:
                continue
            passers += 1
            end = k + min(math.ceil(later), hi - lo - 1 - k)
            theirs = np.interp(samples, np.maximum.accumulate(a[k : end + 1]), b[k : end + 1])
            same += bool(np.max(np.abs((theirs - b0) - (own - own[0]))) <= p.same_m)
        return passers, same

    def _counts_at_once(self, path: _Path) -> tuple[int, int]:
        r, p = self.rows, self.p
        _, ux, uy, x0, y0, along, samples, own, near, reach = path
        if near.size == 0:
            return 0, 0
        runs, first_near = np.unique(r.run_start[near], return_index=True)
        end = r.run_end[runs]
        lo = np.maximum(runs, near[first_near] - 2)
        rows = lo[:, None] + np.arange(PASS_WINDOW)[None, :]
        valid = rows < end[:, None]
        rows = np.minimum(rows, end[:, None] - 1)
        a, b = _frame(r.x[rows], r.y[rows], x0, y0, ux, uy)
        a = np.where(valid, a, -np.inf)
        tol = 0.5 * reach
        at = _crossings(a, np.zeros(len(runs)), valid, tol)
        ok = np.isfinite(at)
        k = np.minimum(np.floor(np.where(ok, at, 0.0)).astype(np.int64), valid.sum(1) - 1)
        lane = np.arange(len(runs))
        heading = r.hx[rows[lane, k]] * ux + r.hy[rows[lane, k]] * uy
        b0 = _interp_rows(b, np.where(ok, at, 0.0))
        cos_max = math.cos(math.radians(p.max_heading_deg))
        ok &= (heading >= cos_max) & (np.abs(b0) <= p.lateral_m)
        after = np.arange(PASS_WINDOW)[None, :] >= k[:, None]
        a_after = np.where(after, a, -np.inf)
        later = _crossings(a_after, np.full(len(runs), along), valid & after, tol)
        # a run that goes on past the window without reaching L there is read by the plain form
        beyond = ~(a >= along).any(axis=1) & (end - lo > PASS_WINDOW)
        seen = ok & np.isfinite(later) & ~beyond
        # the offsets at the samples: linear between the passer's rows (its ``a`` made
        # monotone, as the plain form does)
        acc = np.maximum.accumulate(np.where(after & valid, a, -np.inf), axis=1)
        theirs = np.empty((len(runs), PATH_SAMPLES))
        for m, level in enumerate(samples):
            theirs[:, m] = _interp_rows(
                b, _crossings(acc, np.full(len(runs), level), after & valid, np.inf)
            )
        follows = np.max(np.abs((theirs - b0[:, None]) - (own - own[0])[None, :]), axis=1)
        passers = int(seen.sum())
        same = int((seen & (follows <= p.same_m)).sum())
        if beyond.any():
            more = self._counts_plain(self._only(path, runs=runs[beyond]))
            passers, same = passers + more[0], same + more[1]
        return passers, same

    def _could_follow(self, path: _Path, own: int) -> set[int]:
        """The vehicles that could follow ``path``: those with a sample within
        ``hypot(lateral_m + same_m, step / 2)`` of each of the ``PATH_SAMPLES`` points where
        ``counts`` compares offsets: a follower's track passes within ``lateral_m + same_m`` of
        each, on a step of at most ``step`` (the episode's longest), and by Stewart's theorem
        one end of that step lies within the hypotenuse. Only a passer that moves backwards
        along the path there (its monotone ``a`` then holds still) could be missed;
        ``is_road`` then keeps the move (tested equal to the counts). ``own``: the mover."""
        r, p = self.rows, self.p
        tree, idx, reach = self._tree(path.episode)
        at, across = path.samples, path.own
        points = np.column_stack(
            [
                path.x0 + at * path.ux - across * path.uy,
                path.y0 + at * path.uy + across * path.ux,
            ]
        )
        radius = math.hypot(p.lateral_m + p.same_m, 0.5 * reach) + 1e-9
        found: set[int] | None = None
        # the path's ends first: most lane changes have no vehicle near both
        for group in ((0, PATH_SAMPLES - 1), tuple(range(1, PATH_SAMPLES - 1))):
            for hits in tree.query_ball_point(points[list(group)], radius):
                agents = set(r.agent[idx[hits]].tolist()) - {own}
                found = agents if found is None else found & agents
                if not found:
                    return set()
        return found or set()

    def is_road(self, first: int, last: int) -> bool:
        """Whether the move from row ``first`` to row ``last`` is the road's (module docstring)."""
        p = self.p
        path = None if p.share == 0.0 else self._path(first, last, near=False)
        if path is None:
            return False
        # the followers are counted first among the few vehicles that could follow, and the
        # passers (every vehicle through P0) only where those are enough to make it the road's
        needed = p.share * p.min_passers
        candidates = self._could_follow(path, int(self.rows.agent[first]))
        if len(candidates) < needed:
            return False
        path = self._near(path, first)
        if self._counts_plain(self._only(path, candidates))[1] < needed:
            return False
        passers, same = self._counts_at_once(path)
        if not (passers >= p.min_passers and same >= p.share * passers):
            return False
        # where it ends: among through traffic that got there otherwise (a merge at a taper)
        arrivals, came = self.arrivals(first, last)
        return not (arrivals >= p.min_passers and came < p.share * arrivals)


def _frame(
    x: np.ndarray, y: np.ndarray, x0: float, y0: float, ux: float, uy: float
) -> tuple[np.ndarray, np.ndarray]:
    """Positions as (along u, across u: to its left) from (x0, y0)."""
    dx, dy = x - x0, y - y0
    return dx * ux + dy * uy, -dx * uy + dy * ux


def _crossings(a: np.ndarray, level: np.ndarray, valid: np.ndarray, tol: float) -> np.ndarray:
    """``_crossing`` of every row of ``a`` (invalid entries ``-inf``; each row's valid entries
    a prefix, from its own start column on); NaN where a row never reaches its level."""
    n, w = a.shape
    above = a >= level[:, None]
    has = above.any(axis=1)
    j = np.argmax(above, axis=1)
    first = np.argmax(valid, axis=1)  # a row's first valid column
    last = w - 1 - np.argmax(valid[:, ::-1], axis=1)  # its last valid column
    lane = np.arange(n)
    out = np.full(n, np.nan)
    # reached at the row's first valid column: within tol of the level, or no crossing
    at_start = has & (j == first)
    out[at_start & (a[lane, j] - level <= tol)] = j[at_start & (a[lane, j] - level <= tol)]
    inside = has & (j > first)
    prev = np.maximum(j - 1, 0)
    lo, hi = a[lane, prev], a[lane, j]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(hi > lo, (level - lo) / (hi - lo), 1.0)
    out[inside] = (prev + frac)[inside]
    # never reached: the track ends within tol of the level
    ends = ~has & valid.any(axis=1)
    close = ends & (level - a[lane, last] <= tol)
    out[close] = last[close]
    return out


def _interp_rows(values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """``_interp`` of every row of ``values`` at its own fractional column ``at`` (NaN: NaN)."""
    n, w = values.shape
    ok = np.isfinite(at)
    pos = np.where(ok, at, 0.0)
    k = np.clip(np.floor(pos).astype(np.int64), 0, w - 1)
    k1 = np.minimum(k + 1, w - 1)
    frac = np.where(k1 > k, pos - k, 0.0)
    lane = np.arange(n)
    out = values[lane, k] + frac * (values[lane, k1] - values[lane, k])
    return np.where(ok, out, np.nan)


def _crossing(a: np.ndarray, level: float, tol: float) -> float | None:
    """The fractional index where ``a`` first rises through ``level`` (interpolated), or the
    index of a sample within ``tol`` of it where the track starts or ends there; None if the
    track never reaches it."""
    if a.size == 0:
        return None
    above = np.flatnonzero(a >= level)
    if above.size == 0:
        return float(a.size - 1) if level - a[-1] <= tol else None
    j = int(above[0])
    if j == 0:
        return 0.0 if a[0] - level <= tol else None
    lo, hi = a[j - 1], a[j]
    return (j - 1) + float((level - lo) / (hi - lo)) if hi > lo else float(j)


def _interp(values: np.ndarray, at: float) -> float:
    """``values`` at the fractional index ``at`` (linear between samples)."""
    k = min(int(at), values.size - 1)
    frac = at - k
    if frac <= 0.0 or k + 1 >= values.size:
        return float(values[k])
    return float(values[k] + frac * (values[k + 1] - values[k]))
