"""Lane boundaries learned from the traffic of one episode (map-free, offline).

Within one episode (scene) the lateral positions of the vehicles across the flow cluster about
lane centres. ``lane_model`` builds, per episode and per direction of travel, a road frame and a
lane lattice from the traffic alone:

1. *Direction groups.* The rows' flow directions (``stylepredict.detection.flow``) are grouped
   by angle: the direction with the most rows within ± ``group_deg`` / 3 seeds a group; its
   direction is the circular mean of the rows within ± ``group_deg`` of the seed, recomputed
   three times on the rows within ± ``group_deg`` of the last mean; those rows are the group
   (its direction ``u0`` their circular mean), they are removed, and the next group is seeded
   from the rest (at most ``MAX_GROUPS``; a group needs rows of at least ``min_agents`` runs).
   Opposite and crossing traffic fall into other groups.
2. *Road frame.* In a group, ``s = p · u0`` and ``d_raw = p · n0`` (``n0`` the left normal of
   ``u0``; positions taken about the group's mean). A gentle curve bends the road away from the
   axis: the local slope ``dd/ds = tan(θ − θ0)`` of the vehicles' own headings θ (rows heading
   within ``steady_heading_deg`` of the flow: a lane keeper's heading is the road's tangent, also
   at a track's ends, where the flow direction lags) is fitted by a polynomial in ``s`` (degree
   0–2 by the group's length, 3 from ``LONG_ROAD_M`` on; one pass of outlier rejection, which
   leaves out lane changers), and its integral is the reference line ``d_ref(s)``; ``d`` is the
   offset from it across the road, ``(d_raw − d_ref(s) − median) / √(1 + slope(s)²)`` (taken
   across the axis instead, lanes where the road meets the axis at an angle would look wider
   by 1 / cos), smoothed over ± ``smooth_s``.
3. *Lanes.* On *steady* rows (lateral speed below ``steady_v_lat`` and heading within
   ``steady_heading_deg`` of the flow, or a queued vehicle without heading), each run weighing 1
   in all, a lattice of lane centres ``φ + k · w`` is fitted: for each width ``w`` in
   [``min_width_m``, ``max_width_m``] (step ``WIDTH_STEP_M``) the weighted mean resultant length
   ``R(w) = |Σ ω_i exp(2πi d_i / w)| / Σ ω_i`` (searched on offsets pooled into ``POOL_M``
   bins); the best ``w`` and its phase ``φ`` (from every offset). The range
   holds no multiple of a width inside it (its upper end is below twice its lower), so a width
   and its half cannot both fit. Each occupied lattice lane (run weight ≥ ``min_lane_weight``
   within half a lane of its centre) moves its centre to the weighted mean ``d`` there; the
   boundaries lie half-way between adjacent centres, and half a width outside the outermost
   occupied lanes.
3b. *Phase along the road.* The reference line of step 2 is a low-degree polynomial: a road
   that wanders from it, or a fit pulled by lane changers over tens of kilometres, leaves the
   lanes' offsets drifting along ``s``, and one lattice for the whole group blurs (the
   highway check's 10 copies along 190 km: R = 0.08). So the lattice's phase is measured on
   stretches of ± ``phase_window_m`` (200 m) along the road (``_phase_shift``; the lattice
   width is taken again from the corrected offsets and the phases measured again, since the
   blurred offsets' width is off), and ``d`` is corrected by it before the lanes are fitted.
   200 m is long beside a lane change's length along the road (a 6 s change at 30 m/s covers
   180 m) and holds many vehicles on a highway; on a short urban scene it is nearly the whole
   group, which changes little. A sharper shift of the lanes (lanes that do not line up
   across an intersection) is not followed.
4. *Confidence.* A group's model is confident when ``R ≥ min_resultant``, at least
   ``min_agents`` runs gave steady rows and at least two lanes are occupied. A row of a group
   without a confident model (or of no group) has no lanes: the detectors keep their behaviour
   without the lane model there.
5. *Road heading.* Per row, the group's direction turned by the fitted road slope
   (``road_heading``): a held lane (step 8 of ``lane_change``) is driven along it, the
   stretch's mean heading within ``steady_heading_deg`` of it.
6. *Crossing traffic.* Per row, whether its episode holds traffic more than ``group_deg`` off
   both its group's direction and the opposite (``crossing``): any seeded direction of at
   least ``CROSSING_MIN_RUNS`` runs, with lanes or not (a quiet side street counts), an
   intersection in the scene. The turn veto (``lane_change``, step 5) reads a span cut by its
   track against the learned road only where there is none.

Everything is a vector operation on positions and flow directions (rotation and translation
move the frame with the scene; a direction histogram of ``ANGLE_BINS`` bins seeds the groups,
whose directions are then circular means of the rows). The model reads the whole episode, so it
is offline only; the live detector does not use it.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from stylepredict.detection.flow import window_mean
from stylepredict.detection.signals import Signals
from stylepredict.errors import ConfigError

CROSSING_MIN_RUNS = 2  # vehicles that make a direction of traffic crossing evidence
MAX_GROUPS = 4  # direction groups per episode (a crossroads has four approaches)
ANGLE_BINS = 360  # bins of the direction histogram that seeds the groups
WIDTH_STEP_M = 0.02  # [m] step of the lattice-width search
POOL_M = 0.02  # [m] offsets are pooled into bins this wide for the width search
MAX_SLOPE = 0.6  # [-] flow slopes beyond this (turning traffic) are left out of the curve fit
LONG_ROAD_M = 300.0  # [m] a group this long or longer gets a road-slope fit of degree 3
MIN_PHASE_WINDOW_M = 10.0  # [m] shortest phase stretch half-length (shorter: a loop per metre)
PHASE_PASSES = 5  # [-] passes of width and phase (the width of the blurred offsets is off)


@dataclass(frozen=True)
class LaneModelParams:
    """Parameters of the learned lane model and of its use in the lane-change decision."""

    group_deg: float = 30.0  # [deg] rows within this of a group's direction belong to it
    smooth_s: float = 0.3  # [s] half-span of the mean smoothing the lateral offset d
    steady_v_lat: float = 0.3  # [m/s] lateral speed below which a row is lane-keeping
    steady_heading_deg: float = 10.0  # [deg] heading off the flow within which a row is steady
    min_width_m: float = 2.7  # [m] narrowest lane width of the lattice
    max_width_m: float = 5.0  # [m] widest lane width
    min_resultant: float = 0.5  # [-] lattice fit R that makes a model confident
    min_agents: float = 5.0  # runs with steady rows a confident model needs
    min_lane_weight: float = 0.5  # [runs] weight within half a lane that makes it occupied
    settle_m: float = 0.2  # [m] a crossing move ends at least this far past the boundary
    min_crossing_displacement_m: float = 0.6  # [m] displacement of a settled crossing move
    settle_s: float = 0.5  # [s] d before / after a move is read this far outside it
    #: [m] a lane is *held* where the smoothed offset is at least this far from every inner
    #: boundary; a change of held lane is a lane change even where no lateral-speed move was
    #: found (0: off). 0.5 m is the lane-change definition of the references (``devset``,
    #: the real set's lane-geometry rule): the vehicle that far on each side.
    hold_m: float = 0.5
    hold_s: float = 0.3  # [s] the shortest stretch of rows that holds a lane
    #: [m] half-length of the stretches of road on which the lattice's phase is measured along
    #: the road (step 3b of the module docstring; 0: one phase for the whole group)
    phase_window_m: float = 200.0

    def validate(self) -> LaneModelParams:
        """Check the parameters.

        Returns:
            self.

        Raises:
            ConfigError: a parameter out of range.
        """
        for name, value in vars(self).items():
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"lane-model {name} must be a finite number ≥ 0, got {value}")
        if not 0 < self.group_deg < 90:
            raise ConfigError(f"lane-model group_deg must be in (0, 90), got {self.group_deg}")
        if not 0 < self.min_width_m < self.max_width_m < 2 * self.min_width_m:
            raise ConfigError(
                "lane-model widths need 0 < min_width_m < max_width_m < 2 · min_width_m, got "
                f"{self.min_width_m}, {self.max_width_m}"
            )
        if self.min_resultant > 1:
            raise ConfigError(f"lane-model min_resultant must be ≤ 1, got {self.min_resultant}")
        if 0 < self.phase_window_m < MIN_PHASE_WINDOW_M:
            raise ConfigError(
                f"lane-model phase_window_m must be 0 (off) or ≥ {MIN_PHASE_WINDOW_M:g} m, got "
                f"{self.phase_window_m}"
            )
        return self


@dataclass(frozen=True)
class Lanes:
    """The lanes of one direction group of one episode.

    Attributes:
        centres: lane centres in ``d`` [m], ascending (the occupied lanes).
        boundaries: lane boundaries in ``d`` [m], ascending (``len(centres) + 1`` of them).
        width: the lattice's lane width [m].
        resultant: the lattice fit's mean resultant length ``R`` [-].
        agents: the runs (weight) that gave steady rows.
        confident: whether the model is used (see the module docstring).
    """

    centres: np.ndarray
    boundaries: np.ndarray
    width: float
    resultant: float
    agents: float
    confident: bool

    @cached_property
    def _bounds(self) -> list[float]:
        return [float(b) for b in self.boundaries]

    def lane_of(self, d: float) -> int | None:
        """The lane index of offset ``d`` (0 = the rightmost occupied lane), None outside."""
        bounds = self._bounds
        d = float(d)  # a float32 would be compared in float32 (NEP 50), not as the boundaries are
        if not math.isfinite(d) or d < bounds[0] or d > bounds[-1]:
            return None
        # np.searchsorted(boundaries, d) - 1, clipped to the lanes (a scalar's bisection)
        return min(max(bisect.bisect_left(bounds, d) - 1, 0), len(self.centres) - 1)


@dataclass(frozen=True)
class LaneModel:
    """Per-row lateral offsets in the learned road frames and the lanes of every group.

    Attributes:
        d: per row, the smoothed lateral offset in its group's road frame [m] (NaN: no group).
        key: per row, the index of its group's ``Lanes`` in ``lanes`` (−1: none or not
            confident).
        lanes: the groups' lanes (confident or not).
        params: the parameters it was built with.
        road_heading: per row, the direction of its group's road at the row [rad] (the
            group's direction turned by the fitted road slope; NaN: no group).
        crossing: per row, whether traffic of its episode (a seeded direction of at least
            ``CROSSING_MIN_RUNS`` runs) crosses its group's direction, more than ``group_deg``
            off it and off the opposite (False: no group).
    """

    d: np.ndarray
    key: np.ndarray
    lanes: tuple[Lanes, ...]
    params: LaneModelParams
    road_heading: np.ndarray
    crossing: np.ndarray

    def at(self, row: int) -> Lanes | None:
        """The confident lanes of ``row``'s group, or None."""
        k = int(self.key[row])
        return self.lanes[k] if k >= 0 else None


def _seed_groups(theta: np.ndarray, p: LaneModelParams) -> list[np.ndarray]:
    """Indices (into ``theta``) of each direction group, largest first."""
    half = np.radians(p.group_deg)
    left = np.arange(theta.size)
    groups: list[np.ndarray] = []
    width = 2 * np.pi / ANGLE_BINS
    reach = int(np.ceil(half / 3 / width))  # the seed: the densest third of a group's span
    for _ in range(MAX_GROUPS):
        if left.size == 0:
            break
        th = theta[left]
        hist = np.bincount(
            (np.floor(np.mod(th, 2 * np.pi) / width).astype(np.int64)) % ANGLE_BINS,
            minlength=ANGLE_BINS,
        ).astype(np.float64)
        window = np.zeros(ANGLE_BINS)
        for k in range(-reach, reach + 1):
            window += np.roll(hist, k)
        centre = (float(np.argmax(window)) + 0.5) * width
        for _refine in range(3):
            near = np.abs(np.angle(np.exp(1j * (th - centre)))) <= half
            if not near.any():
                break
            centre = float(np.angle(np.exp(1j * th[near]).mean()))
        near = np.abs(np.angle(np.exp(1j * (th - centre)))) <= half
        if not near.any():
            break
        groups.append(left[near])
        left = left[~near]
    return groups


def _reference_line(s: np.ndarray, slope: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``d_ref(s)``, the integral of a polynomial fit of the flow's slope along ``s``, and the
    fitted slope at ``s``."""
    ok = np.isfinite(slope) & (np.abs(slope) <= MAX_SLOPE)
    if ok.sum() < 3:
        return np.zeros_like(s), np.zeros_like(s)
    lo, hi = float(s[ok].min()), float(s[ok].max())
    span = hi - lo
    # degree 3 on a long (highway) stretch: the odd term of a curve's slope; higher degrees
    # wiggled at the sparse ends of a 9 km straight with noisy headings (scripts/highway_check.py)
    degree = 0 if span < 30.0 else (1 if span < 100.0 else (2 if span < LONG_ROAD_M else 3))
    mid, half = 0.5 * (lo + hi), max(0.5 * span, 1.0)
    z = (s - mid) / half
    coef = np.zeros(degree + 1)
    use = ok.copy()
    for _pass in range(2):
        a = np.vander(z[use], degree + 1, increasing=True)
        coef = np.linalg.lstsq(a, slope[use], rcond=None)[0]
        res = slope - np.vander(z, degree + 1, increasing=True) @ coef
        mad = float(np.median(np.abs(res[use])))
        use = ok & (np.abs(res) <= 3.0 * mad + 0.02)
        if use.sum() < degree + 2:
            break
    # ∫ (c0 + c1 z + c2 z²) ds = half · (c0 z + c1 z² / 2 + c2 z³ / 3)
    powers = np.vander(z, degree + 2, increasing=True)
    fitted = powers[:, :-1] @ coef
    return half * powers[:, 1:] @ (coef / np.arange(1, degree + 2)), fitted


def _lattice(d: np.ndarray, w: np.ndarray, p: LaneModelParams) -> tuple[float, float, float]:
    """Best lattice width, phase and mean resultant length of offsets ``d`` with weights ``w``.

    The width is searched on the offsets pooled into ``POOL_M`` bins (each at its weighted mean
    offset); the phase and ``R`` of the chosen width come from every offset.
    """
    widths = np.arange(p.min_width_m, p.max_width_m + 1e-9, WIDTH_STEP_M)
    ref = float(np.average(d, weights=w))
    x = d - ref
    cell = np.floor(x / POOL_M).astype(np.int64)
    _, inverse = np.unique(cell, return_inverse=True)
    pooled_w = np.bincount(inverse, weights=w)
    pooled_x = np.bincount(inverse, weights=w * x) / pooled_w
    z = np.exp(2j * np.pi * pooled_x[None, :] / widths[:, None]) @ pooled_w
    width = float(widths[int(np.argmax(np.abs(z)))])
    exact = complex(np.exp(2j * np.pi * x / width) @ w) / float(w.sum())
    phase = ref + float(np.angle(exact)) * width / (2 * np.pi)
    return width, phase, float(abs(exact))


def _phase_shift(
    s: np.ndarray,
    d: np.ndarray,
    w: np.ndarray,
    run: np.ndarray,
    s_all: np.ndarray,
    p: LaneModelParams,
) -> np.ndarray | None:
    """Step 3b: the lattice's phase along the road, at ``s_all`` [m], or None (too few
    stretches measured it).

    ``s``, ``d``, ``w``, ``run``: the steady rows' position along the road, offset, weight and
    run. On stretches of ± ``phase_window_m`` centred on a grid of ``phase_window_m / 2``
    along the road, the phase is the circular mean of the offsets on the lattice width (each
    run in the stretch weighing 1, whatever its rows there), kept where the stretch holds
    ``min_agents`` runs and its ``R`` reaches ``min_resultant``; consecutive kept phases are
    unwrapped (a step of more than half a width is a step the other way; across a gap of
    skipped stretches too), centred on their median and interpolated linearly along the road
    (constant beyond the first and last stretch kept). The width is first the group's
    (``_lattice`` on every steady row), which the drift blurs; then the width of the offsets
    corrected by the phases, and the phases measured again on it, up to ``PHASE_PASSES``
    passes (until the width comes back within half a search step of one already tried). Of
    the passes, the one whose corrected offsets fit their lattice best (the highest ``R``) is
    returned.
    """
    half = p.phase_window_m
    order = np.argsort(s, kind="stable")
    s_o, d_o = s[order], d[order]
    _, run_o = np.unique(run[order], return_inverse=True)  # dense run codes
    n_runs = int(run_o.max()) + 1
    # centres on a grid of s (about the group's mean position), not on the first row: a row
    # at a window's edge would be in or out by rounding (chunked runs would differ)
    step = 0.5 * half
    centres = step * np.arange(np.floor(s_o[0] / step), np.ceil(s_o[-1] / step) + 1)
    lo = np.searchsorted(s_o, centres - half, side="left")
    hi = np.searchsorted(s_o, centres + half, side="right")
    kept: list[tuple[float, int, int, np.ndarray]] = []  # (centre, a, b, weights)
    for c, a, b in zip(centres, lo, hi, strict=True):
        if b - a < 2:
            continue
        counts = np.bincount(run_o[a:b], minlength=n_runs)
        if (runs := int(np.count_nonzero(counts))) >= p.min_agents:
            kept.append((float(c), int(a), int(b), 1.0 / (runs * counts[run_o[a:b]])))
    if len(kept) < 2:
        return None
    # the width of the drifting offsets is off (it is what the drift blurs): measure the phases
    # on it, correct, take the width of the corrected offsets, and measure again; keep the pass
    # whose corrected offsets fit their lattice best (passes can cycle between two widths)
    width = _lattice(d, w, p)[0]
    tried: list[float] = []
    best: tuple[float, np.ndarray, np.ndarray] | None = None  # (R, where, phases)
    for _pass in range(PHASE_PASSES):
        where: list[float] = []
        phase: list[float] = []
        for c, a, b, weight in kept:
            z = complex(np.exp(2j * np.pi * d_o[a:b] / width) @ weight)
            if abs(z) >= p.min_resultant:
                where.append(c)
                phase.append(float(np.angle(z)) * width / (2 * np.pi))
        if len(phase) < 2:
            break
        ph = np.array(phase)
        steps = np.diff(ph)
        ph = ph[0] + np.concatenate([[0.0], np.cumsum(steps - width * np.rint(steps / width))])
        ph -= float(np.median(ph))
        at = np.array(where)
        new_width, _, resultant = _lattice(d - np.interp(s, at, ph), w, p)
        if best is None or resultant > best[0]:
            best = (resultant, at, ph)
        tried.append(width)
        if any(abs(new_width - old) < 0.5 * WIDTH_STEP_M for old in tried):
            break  # the width holds, or comes back to one already tried
        width = new_width
    if best is None:
        return None
    out: np.ndarray = np.interp(s_all, best[1], best[2])
    return out


def _lanes(d: np.ndarray, w: np.ndarray, runs: float, p: LaneModelParams) -> Lanes:
    """The lanes of one group from its steady offsets ``d`` and run weights ``w``."""
    empty = Lanes(np.zeros(0), np.zeros(1), float("nan"), 0.0, runs, False)
    if d.size < 2 or w.sum() <= 0:
        return empty
    width, phase, resultant = _lattice(d, w, p)
    index = np.rint((d - phase) / width).astype(np.int64)
    ks = np.arange(int(index.min()), int(index.max()) + 1)
    occupied: list[tuple[int, float, float]] = []  # (lattice index, centre, weight)
    for k in ks:
        inside = index == k
        if (weight := float(w[inside].sum())) >= p.min_lane_weight:
            occupied.append((int(k), float(np.average(d[inside], weights=w[inside])), weight))
    if not occupied:
        return empty
    # keep the occupied lanes as one consecutive block (the largest, and of equally large ones
    # the one most vehicles hold: a tie broken by position would depend on the road's
    # handedness), so that boundaries lie between adjacent lanes only
    blocks: list[list[tuple[int, float, float]]] = [[occupied[0]]]
    for lane in occupied[1:]:
        if lane[0] == blocks[-1][-1][0] + 1:
            blocks[-1].append(lane)
        else:
            blocks.append([lane])
    block = max(blocks, key=lambda b: (len(b), sum(lane[2] for lane in b)))
    c = np.array([v for _, v, _ in block])
    inner = 0.5 * (c[1:] + c[:-1])
    bounds = np.concatenate([[c[0] - 0.5 * width], inner, [c[-1] + 0.5 * width]])
    confident = bool(resultant >= p.min_resultant and runs >= p.min_agents and len(c) >= 2)
    return Lanes(c, bounds, width, resultant, runs, confident)


def lane_model(signals: Signals, params: LaneModelParams | None = None) -> LaneModel:
    """The learned lanes of every episode and direction group of ``signals``.

    Args:
        signals: the per-frame signals (offline: ``causal=False``).
        params: the lane-model parameters.

    Returns:
        The ``LaneModel`` (per-row offsets and group keys, the groups' lanes).

    Raises:
        ConfigError: bad parameters, or causal signals (the model reads the whole episode).
    """
    p = (params or LaneModelParams()).validate()
    if signals.causal:
        raise ConfigError("the lane model reads whole episodes: it needs offline signals")
    f = signals.flow
    n = len(f.x)
    d_all = np.full(n, np.nan)
    key = np.full(n, -1, dtype=np.int64)
    lanes: list[Lanes] = []
    if n == 0:
        return LaneModel(d_all, key, (), p, np.full(0, np.nan), np.zeros(0, dtype=bool))
    # the episodes' codes in sorted order (np.unique's), without numpy's slow string sort
    ep_code = signals.table["episode_id"].rank("dense").to_numpy().astype(np.int64) - 1
    smooth = signals.frames_of(p.smooth_s)
    v_smooth = window_mean(signals.v_lat, f.run_start, f.run_end, smooth, False)
    rel = signals.rel_heading
    max_rel = np.radians(p.steady_heading_deg)
    group_of = np.full(n, -1, dtype=np.int64)
    raw = np.full(n, np.nan)
    s_all = np.full(n, np.nan)
    road = np.full(n, np.nan)
    directions: list[tuple[int, float]] = []  # (episode code, direction) of every group
    seen: list[tuple[int, float]] = []  # the same of every seeded direction of traffic
    for code in np.unique(ep_code):
        rows = np.flatnonzero((ep_code == code) & np.isfinite(f.ux) & np.isfinite(f.uy))
        if rows.size == 0:
            continue
        theta = np.arctan2(f.uy[rows], f.ux[rows])
        for members in _seed_groups(theta, p):
            g = rows[members]
            n_runs = np.unique(f.run_start[g]).size
            th0 = float(np.angle(np.exp(1j * theta[members]).mean()))
            if n_runs >= CROSSING_MIN_RUNS:  # traffic in this direction, lanes or not
                seen.append((int(code), th0))
            if n_runs < p.min_agents:
                continue
            ux0, uy0 = np.cos(th0), np.sin(th0)
            px, py = f.x[g] - f.x[g].mean(), f.y[g] - f.y[g].mean()
            s = ux0 * px + uy0 * py
            s_all[g] = s
            # the road's slope from the vehicles' own headings (a lane keeper's is the road's
            # tangent, also at a track's ends, where the flow direction lags); the robust fit
            # leaves out the lane changers
            own = np.arctan2(f.hy[g], f.hx[g])
            near = np.abs(np.angle(np.exp(1j * (own - theta[members])))) <= max_rel
            slope = np.where(near, np.tan(np.angle(np.exp(1j * (own - th0)))), np.nan)
            d_ref, fitted = _reference_line(s, slope)
            # the offset across the road, not across the axis: on a curve the axis meets the
            # lanes at an angle atan(slope), which stretches their spacing by 1 / cos (the
            # offset taken about the group's median first)
            across = (-uy0 * px + ux0 * py) - d_ref
            across -= float(np.median(across))
            raw[g] = across / np.sqrt(1.0 + fitted**2)
            road[g] = th0 + np.arctan(fitted)
            group_of[g] = len(lanes)
            directions.append((int(code), th0))
            lanes.append(Lanes(np.zeros(0), np.zeros(1), float("nan"), 0.0, 0.0, False))
    d_all = window_mean(raw, f.run_start, f.run_end, smooth, False)
    d_all = np.where(group_of >= 0, d_all, np.nan)
    steady = (
        (group_of >= 0)
        & np.isfinite(d_all)
        & (np.abs(np.nan_to_num(v_smooth)) < p.steady_v_lat)
        & (~np.isfinite(rel) | (np.abs(rel) <= max_rel))
    )
    for k in range(len(lanes)):
        rows = np.flatnonzero(steady & (group_of == k))
        if rows.size == 0:
            continue
        runs, inverse, counts = np.unique(
            f.run_start[rows], return_inverse=True, return_counts=True
        )
        weight = 1.0 / counts[inverse]
        if p.phase_window_m > 0:
            members = np.flatnonzero(group_of == k)
            shift = _phase_shift(
                s_all[rows], d_all[rows], weight, f.run_start[rows], s_all[members], p
            )
            if shift is not None:
                d_all[members] -= shift
        lanes[k] = _lanes(d_all[rows], weight, float(runs.size), p)
    confident = np.array([ln.confident for ln in lanes] + [False])
    key = np.where(confident[group_of], group_of, -1)
    crossed = np.array([*_crossed_groups(directions, seen, np.radians(p.group_deg)), False])
    return LaneModel(d_all, key, tuple(lanes), p, road, crossed[group_of])


def _crossed_groups(
    directions: list[tuple[int, float]], seen: list[tuple[int, float]], half: float
) -> list[bool]:
    """Per group (``directions``: episode code, direction), whether traffic of its episode
    (``seen``) runs more than ``half`` off both its direction and the opposite one."""
    out = []
    for code, th in directions:
        off = [abs(float(np.angle(np.exp(1j * (o - th))))) for c, o in seen if c == code]
        out.append(any(half < a < np.pi - half for a in off))
    return out
