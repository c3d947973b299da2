"""Per-frame signals in the local flow frame: lateral displacement, lateral speed, heading.

For every row (agent-major order, see ``stylepredict.detection.flow``):

- ``lateral`` [m]: the agent's displacement across the flow since the start of its run, the sum
  of its position steps projected on the flow's left normal ``n = (−u_y, u_x)``. Position noise
  does not accumulate in it (the steps telescope while the flow direction holds), and a lane
  keeper on a curve stays near 0 because the flow turns with the road.
- ``longitudinal`` [m]: the same along the flow.
- ``v_lat`` [m/s]: the chord derivative of ``lateral`` over ± ``lateral_span_s`` (positive: to
  the left of the flow).
- ``rel_heading`` [rad]: the agent's heading minus the flow direction, in (−π, π].

The signals depend only on the past with ``causal=True`` (see ``FlowParams``); the detectors that
read them make their decisions separately (``stylepredict.detection.lane_change`` and the others).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import polars as pl

from stylepredict.detection.flow import FlowFrame, FlowParams, flow_frame, span_bounds

DEFAULT_LATERAL_SPAN_S = 0.5  # [s] half-span of the chord giving the lateral speed


@dataclass(frozen=True)
class Signals:
    """The flow frame and the signals expressed in it (arrays in agent-major row order)."""

    flow: FlowFrame
    lateral: np.ndarray
    longitudinal: np.ndarray
    v_lat: np.ndarray
    rel_heading: np.ndarray
    causal: bool

    @property
    def table(self) -> pl.DataFrame:
        """The tracks the signals belong to (sorted by episode, agent, frame)."""
        return self.flow.table

    def frames_of(self, seconds: float) -> np.ndarray:
        """``seconds`` in frames of every row's episode (at least 1)."""
        return np.maximum(1, np.rint(seconds / self.flow.dt)).astype(np.int64)

    def to_frame(self) -> pl.DataFrame:
        """The signals as a table: the tracks' key columns and one column per signal."""
        f = self.flow
        return self.table.select("episode_id", "agent_id", "frame", "t").with_columns(
            pl.Series("flow_x", f.ux),
            pl.Series("flow_y", f.uy),
            pl.Series("n_flow", f.n_flow),
            pl.Series("speed", f.speed),
            pl.Series("lateral", self.lateral),
            pl.Series("longitudinal", self.longitudinal),
            pl.Series("v_lat", self.v_lat),
            pl.Series("rel_heading", self.rel_heading),
        )


def _run_cumsum(steps: np.ndarray, run_start: np.ndarray) -> np.ndarray:
    """Cumulative sum of ``steps`` restarting at every run (``steps[i]`` leads into row i)."""
    c = np.cumsum(steps)
    return c - c[run_start] if len(c) else c


def compute_signals(
    tracks: pl.DataFrame,
    params: FlowParams | None = None,
    lateral_span_s: float = DEFAULT_LATERAL_SPAN_S,
) -> Signals:
    """Flow frame and signals for every row of ``tracks``.

    Args:
        tracks: a tracks table.
        params: the flow-frame parameters (``causal`` applies to every span here too).
        lateral_span_s: half-span of the lateral-speed chord [s].

    Returns:
        The ``Signals``.

    Raises:
        ConfigError: bad parameters.
        TracksError: a table that breaks the tracks schema.
    """
    params = (params or FlowParams()).validate()
    f = flow_frame(tracks, params)
    n = len(f.x)
    steps_x = np.zeros(n)
    steps_y = np.zeros(n)
    if n:
        inside = np.arange(1, n) > f.run_start[1:]  # row i continues the run of row i − 1
        steps_x[1:] = np.where(inside, np.diff(f.x), 0.0)
        steps_y[1:] = np.where(inside, np.diff(f.y), 0.0)
    # project each step on the flow frame of the row it leaves
    ux = np.concatenate([[np.nan], f.ux[:-1]]) if n else f.ux
    uy = np.concatenate([[np.nan], f.uy[:-1]]) if n else f.uy
    ok = np.isfinite(ux)
    lat_steps = np.where(ok, -uy * steps_x + ux * steps_y, 0.0)
    lon_steps = np.where(ok, ux * steps_x + uy * steps_y, 0.0)
    lateral = _run_cumsum(lat_steps, f.run_start)
    longitudinal = _run_cumsum(lon_steps, f.run_start)
    half = np.maximum(1, np.rint(lateral_span_s / f.dt)).astype(np.int64) if n else f.run_start
    lo, hi = span_bounds(f.run_start, f.run_end, half, params.causal)
    span = (hi - lo) * f.dt
    with np.errstate(invalid="ignore", divide="ignore"):
        v_lat = np.where(span > 0, (lateral[hi] - lateral[lo]) / span, 0.0)
        rel = np.arctan2(f.ux * f.hy - f.uy * f.hx, f.ux * f.hx + f.uy * f.hy)
    return Signals(
        flow=f,
        lateral=lateral,
        longitudinal=longitudinal,
        v_lat=v_lat,
        rel_heading=rel,
        causal=params.causal,
    )
