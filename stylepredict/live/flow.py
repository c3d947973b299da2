"""The detection package's flow frame and signals, one frame at a time.

``LiveFlow.step`` computes, for the agents of one frame, what
``stylepredict.detection.signals.compute_signals(tracks, FlowParams(causal=True))`` computes
for their rows: the position-chord headings and speed, the flow direction from the aligned
headings of the graph neighbours within ``FlowParams.radius`` (their median angle, smoothed
over the past ``2 · flow_smooth_s``, the own long chord where no neighbour gives one), and the
lateral / longitudinal displacement, lateral speed and heading relative to the flow. Every span
is one-sided, as ``causal=True`` makes it in the batch code; the same formulas are applied to
the same numbers, so the two agree to rounding (the batch sums run over whole tables).

**State.** Each agent (a slot) keeps ring buffers of its current run's last rows. Their length
is what the causal spans reach back: the longest is the alignment of a neighbour's heading
(a neighbour ``s`` metres ahead passed the agent's position ``s / v`` seconds ago, at most
``radius / moving_speed``: 600 rows at 10 Hz with the defaults). The decisions may ask for more
(``ensure_depth``: an open lane-change candidate keeps its rows), and the rings then grow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stylepredict.detection._flow_kernels import group_medians
from stylepredict.detection.flow import FlowParams, neighbour_origin
from stylepredict.detection.signals import DEFAULT_LATERAL_SPAN_S
from stylepredict.errors import ConfigError

INITIAL_SLOTS = 64  # agent slots allocated at start; doubled when full
#: The per-row quantities kept in the rings (``LiveFlow.hist``).
FIELDS: tuple[str, ...] = (
    "t", "x", "y", "hx", "hy", "speed", "gx", "gy", "mean_x", "mean_y", "ux", "uy",
    "flow_speed", "lateral", "longitudinal", "v_lat", "rel_heading",
    "v_smooth", "lat_smooth",  # written by ``stylepredict.live.lanechange``
)  # fmt: skip


FIELD = {name: k for k, name in enumerate(FIELDS)}
X, Y, MEAN_X, MEAN_Y = FIELD["x"], FIELD["y"], FIELD["mean_x"], FIELD["mean_y"]


def frames_of(seconds: float, dt: float) -> int:
    """``seconds`` in frames (at least 1), rounded as the batch code rounds it."""
    return int(max(1, np.rint(seconds / dt)))


@dataclass
class FrameSignals:
    """The signals of one frame's agents (arrays in the frame's agent order)."""

    slots: np.ndarray
    row: np.ndarray  # index of the row in the agent's current run (0 at its first frame)
    x: np.ndarray
    y: np.ndarray
    hx: np.ndarray
    hy: np.ndarray
    speed: np.ndarray
    ux: np.ndarray
    uy: np.ndarray
    flow_speed: np.ndarray
    lateral: np.ndarray
    v_lat: np.ndarray
    edges_i: np.ndarray  # the flow graph's edges (i < j, frame order)
    edges_j: np.ndarray


def _unit(vx: np.ndarray, vy: np.ndarray, min_norm: float) -> tuple[np.ndarray, np.ndarray]:
    norm = np.hypot(vx, vy)
    ok = norm > min_norm
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(ok, vx / norm, np.nan), np.where(ok, vy / norm, np.nan)


class LiveFlow:
    """Incremental causal flow frame and signals (see the module docstring).

    Args:
        params: the flow parameters (``causal`` is implied; ``moving_speed`` must be > 0).
        rate: the frame rate [Hz].
        lateral_span_s: half-span of the lateral-speed chord [s] (as ``compute_signals``).

    Raises:
        ConfigError: bad parameters.
    """

    def __init__(
        self, params: FlowParams, rate: float, lateral_span_s: float = DEFAULT_LATERAL_SPAN_S
    ) -> None:
        self.params = params.validate()
        if not params.moving_speed > 0:
            raise ConfigError("live detection needs FlowParams.moving_speed > 0")
        self.dt = 1.0 / rate
        dt = self.dt
        self.h_head = frames_of(params.heading_span_s, dt)
        self.h_flow = frames_of(params.flow_heading_span_s, dt)
        self.h_smooth = frames_of(params.flow_smooth_s, dt)
        self.h_fallback = frames_of(params.fallback_span_s, dt)
        self.h_lat = frames_of(lateral_span_s, dt)
        self.r2 = params.radius**2
        self.max_same = math.radians(params.same_direction_deg)
        align = math.ceil(params.radius / (params.moving_speed * dt)) + 2
        spans = 2 * max(self.h_head, self.h_flow, self.h_smooth, self.h_fallback, self.h_lat)
        self.depth = max(align, spans) + 1
        self.depth_default = self.depth  # what the spans need; ``ensure_depth`` may grow it
        self.capacity = 0
        self.free: list[int] = []
        self.run = np.zeros(0, dtype=np.int64)
        #: (slots, depth, fields): run row r of a slot at ``r % depth``, fields of ``FIELDS``
        self.hist = np.zeros((0, self.depth, len(FIELDS)))
        self._grow(INITIAL_SLOTS)

    def _grow(self, capacity: int) -> None:
        old = self.capacity
        run = np.zeros(capacity, dtype=np.int64)
        run[:old] = self.run
        self.run = run
        hist = np.full((capacity, self.depth, len(FIELDS)), np.nan)
        hist[:old] = self.hist
        self.hist = hist
        self.free.extend(range(capacity - 1, old - 1, -1))
        self.capacity = capacity

    def ensure_depth(self, rows: int) -> None:
        """Keep at least ``rows`` rows of every run (the rings grow, their content kept)."""
        if rows <= self.depth:
            return
        new = max(rows, 2 * self.depth)
        slots = np.arange(self.capacity)[:, None]
        last = self.run[:, None] - 1
        back = np.arange(self.depth)[None, :]
        r = last - back  # run rows held now, newest first
        ok = r >= 0
        rs = np.where(ok, r, 0)
        which = np.broadcast_to(slots, r.shape)[ok]
        hist = np.full((self.capacity, new, len(FIELDS)), np.nan)
        hist[which, (rs % new)[ok]] = self.hist[which, (rs % self.depth)[ok]]
        self.hist = hist
        self.depth = new

    def take(self) -> int:
        """A slot for a new agent."""
        if not self.free:
            self._grow(2 * self.capacity)
        s = self.free.pop()
        self.run[s] = 0
        return s

    def give_back(self, slot: int) -> None:
        """Free a slot."""
        self.free.append(slot)

    def at(self, name: str, slots: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``name`` at run rows ``rows`` of ``slots`` (rows must be held)."""
        out: np.ndarray = self.hist[slots, rows % self.depth, FIELD[name]]
        return out

    def rows_at(self, slots: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Every field at run rows ``rows`` of ``slots``: (n, fields) (rows must be held)."""
        out: np.ndarray = self.hist[slots, rows % self.depth]
        return out

    def series(self, name: str, slot: int, lo: int, hi: int) -> np.ndarray:
        """``name`` over run rows ``lo..hi`` (inclusive) of one slot (rows must be held)."""
        out: np.ndarray = self.hist[slot, np.arange(lo, hi + 1) % self.depth, FIELD[name]]
        return out

    def _chord(
        self, xy: np.ndarray, slots: np.ndarray, row: np.ndarray, half: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Velocity from the position chord over the causal span (0 for a one-row run)."""
        lo = np.maximum(row - 2 * half, 0)
        span = (row - lo) * self.dt
        d = xy - self.hist[slots, lo % self.depth, X : Y + 1]
        with np.errstate(invalid="ignore", divide="ignore"):
            v = np.where(span[:, None] > 0, d / span[:, None], 0.0)
        return v[:, 0], v[:, 1]

    def _window_mean(self, slots: np.ndarray, row: np.ndarray, half: int) -> np.ndarray:
        """Mean of ``mean_x, mean_y`` over the causal span (NaN ignored): (n, 2)."""
        lo = np.maximum(row - 2 * half, 0)
        rows = lo[:, None] + np.arange(2 * half + 1)[None, :]
        inside = rows <= row[:, None]
        values = self.hist[
            slots[:, None], np.where(inside, rows, row[:, None]) % self.depth, MEAN_X : MEAN_Y + 1
        ]
        ok = inside[:, :, None] & np.isfinite(values)
        count = ok.sum(axis=1)
        total = np.where(ok, values, 0.0).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > 0, total / np.maximum(count, 1), np.nan)

    def step(
        self, slots: np.ndarray, new_run: np.ndarray, t: float, x: np.ndarray, y: np.ndarray
    ) -> FrameSignals:
        """Add one frame's rows and compute their signals.

        Args:
            slots: each agent's slot (from ``take``).
            new_run: True where the agent's row starts a new run (first sight, or a gap).
            t: the frame time [s].
            x, y: positions [m].

        Returns:
            The frame's ``FrameSignals``.
        """
        from stylepredict.engine import _kernels

        p, dt, depth = self.params, self.dt, self.depth
        n = len(slots)
        self.run[slots[new_run]] = 0
        row = self.run[slots].copy()
        self.run[slots] += 1
        pos = row % depth
        xy = np.column_stack([x, y])
        new = np.full((n, len(FIELDS)), np.nan)  # this row's fields, written once at the end
        new[:, FIELD["t"]] = t
        new[:, X] = x
        new[:, Y] = y
        self.hist[slots, pos] = new
        vx, vy = self._chord(xy, slots, row, self.h_head)
        speed = np.hypot(vx, vy)
        hx, hy = _unit(vx, vy, p.moving_speed)
        lx, ly = self._chord(xy, slots, row, self.h_flow)
        gx, gy = _unit(lx, ly, p.moving_speed)
        for name, value in (("speed", speed), ("gx", gx), ("gy", gy), ("hx", hx), ("hy", hy)):
            new[:, FIELD[name]] = value
        self.hist[slots, pos] = new  # the votes below may read this row (an aligned shift 0)

        ei, ej, _ = _kernels._frame_edges(x, y, self.r2)
        ei = ei.astype(np.int64)
        ej = ej.astype(np.int64)
        dst = np.concatenate([ei, ej])
        src = np.concatenate([ej, ei])
        if p.self_vote:
            dst = np.concatenate([dst, np.arange(n)])
            src = np.concatenate([src, np.arange(n)])
        src_row = row[src]
        if p.align:
            with np.errstate(invalid="ignore"):
                ahead = (x[dst] - x[src]) * gx[src] + (y[dst] - y[src]) * gy[src]
                v = np.maximum(speed[src], p.moving_speed)
                shift = np.rint(ahead / (v * dt))
            shift = np.where(np.isfinite(shift), shift, 0).astype(np.int64)
            src_row = src_row + np.minimum(shift, 0)
            inside = src_row >= 0
            dst, src, src_row = dst[inside], src[inside], src_row[inside]
        votes = self.hist[slots[src], src_row % depth]
        vgx, vgy, vsp = votes[:, FIELD["gx"]], votes[:, FIELD["gy"]], votes[:, FIELD["speed"]]
        moving = np.isfinite(vgx)
        dst, vgx, vgy, vsp = dst[moving], vgx[moving], vgy[moving], vsp[moving]
        ox, oy = neighbour_origin(hx, hy, gx, gy, p)
        still = ~np.isfinite(ox)
        if still.any() and dst.size:
            mx = np.bincount(dst, weights=vgx, minlength=n)
            my = np.bincount(dst, weights=vgy, minlength=n)
            ux0, uy0 = _unit(mx, my, 1e-9)
            ox = np.where(still, ux0, ox)
            oy = np.where(still, uy0, oy)
        ang = np.arctan2(ox[dst] * vgy - oy[dst] * vgx, ox[dst] * vgx + oy[dst] * vgy)
        keep = np.abs(ang) <= self.max_same
        dst, ang, vsp = dst[keep], ang[keep], vsp[keep]
        count = np.bincount(dst, minlength=n)
        sv = np.bincount(dst, weights=vsp, minlength=n)
        mean_x = np.full(n, np.nan)
        mean_y = np.full(n, np.nan)
        if dst.size:
            has = count > 0
            med = group_medians(
                np.ascontiguousarray(dst, np.int64), np.ascontiguousarray(ang, np.float64), n
            )
            c, s_ = np.cos(med), np.sin(med)
            mean_x = np.where(has, ox * c - oy * s_, np.nan)
            mean_y = np.where(has, ox * s_ + oy * c, np.nan)
        with np.errstate(invalid="ignore", divide="ignore"):
            flow_speed = np.where(count > 0, sv / np.maximum(count, 1), np.nan)
        self.hist[slots, pos, MEAN_X] = mean_x
        self.hist[slots, pos, MEAN_Y] = mean_y
        smooth = self._window_mean(slots, row, self.h_smooth)
        ux, uy = _unit(smooth[:, 0], smooth[:, 1], 1e-6)
        fx, fy = self._chord(xy, slots, row, self.h_fallback)
        fux, fuy = _unit(fx, fy, p.moving_speed)
        missing = ~np.isfinite(ux)
        ux = np.where(missing, fux, ux)
        uy = np.where(missing, fuy, uy)

        # the step into this row, projected on the flow frame of the row it leaves
        first_row = row == 0
        prev = self.rows_at(slots, np.maximum(row - 1, 0))
        pux, puy = prev[:, FIELD["ux"]], prev[:, FIELD["uy"]]
        sx_ = np.where(first_row, 0.0, x - prev[:, X])
        sy_ = np.where(first_row, 0.0, y - prev[:, Y])
        ok = np.isfinite(pux) & ~first_row
        lat_step = np.where(ok, -puy * sx_ + pux * sy_, 0.0)
        lon_step = np.where(ok, pux * sx_ + puy * sy_, 0.0)
        lateral = np.where(first_row, 0.0, prev[:, FIELD["lateral"]] + lat_step)
        longitudinal = np.where(first_row, 0.0, prev[:, FIELD["longitudinal"]] + lon_step)
        lo = np.maximum(row - 2 * self.h_lat, 0)
        span = (row - lo) * dt
        with np.errstate(invalid="ignore", divide="ignore"):
            v_lat = np.where(span > 0, (lateral - self.at("lateral", slots, lo)) / span, 0.0)
            rel = np.arctan2(ux * hy - uy * hx, ux * hx + uy * hy)
        for name, value in (
            ("mean_x", mean_x), ("mean_y", mean_y), ("ux", ux), ("uy", uy),
            ("flow_speed", flow_speed), ("lateral", lateral), ("longitudinal", longitudinal),
            ("v_lat", v_lat), ("rel_heading", rel),
        ):  # fmt: skip
            new[:, FIELD[name]] = value
        self.hist[slots, pos] = new
        return FrameSignals(
            slots, row, x, y, hx, hy, speed, ux, uy, flow_speed, lateral, v_lat, ei, ej
        )
