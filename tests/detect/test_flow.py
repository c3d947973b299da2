"""The flow frame (``stylepredict.detection.flow``) of a vehicle stopping at an intersection."""

from __future__ import annotations

import numpy as np
import polars as pl

from detect.scenes import RATE
from stylepredict.detection.flow import FlowParams, flow_frame

T = np.arange(round(12.0 * RATE) + 1) / RATE


def _stopping_at_a_crossing() -> tuple[pl.DataFrame, np.ndarray]:
    """Vehicle ``stop`` brakes from 6 m/s at 1.5 m/s² from t = 2 s and stands from t = 6 s,
    24 m along a road that runs along x; three vehicles drive on at 6 m/s in the next lane,
    and five cross at 8 m/s, one way, 35 m along (an intersection, 11 m ahead of where it stands).

    Returns:
        The tracks, and ``stop``'s distance along the road at each time of ``T``."""
    v = np.clip(6.0 - 1.5 * np.clip(T - 2.0, 0.0, None), 0.0, None)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / RATE)])
    paths = {"stop": (s, np.zeros_like(T))}
    for j, x0 in enumerate((-30.0, -10.0, 10.0)):
        paths[f"n{j}"] = (x0 + 6.0 * T, np.full_like(T, 3.5))
    for j, y0 in enumerate((-40.0, -25.0, -10.0, 5.0, 20.0)):
        paths[f"c{j}"] = (np.full_like(T, 35.0), y0 + 8.0 * T)
    rows = [
        ("ep", k, float(T[k]), agent, float(x[k]), float(y[k]))
        for agent, (x, y) in paths.items()
        for k in range(len(T))
    ]
    tracks = pl.DataFrame(
        rows, schema=["episode_id", "frame", "t", "agent_id", "x", "y"], orient="row"
    ).with_columns(pl.col("frame").cast(pl.Int32))
    return tracks, s


def test_a_stopping_vehicle_measures_its_neighbours_from_its_chord() -> None:
    # while it stops, ``stop`` has no ± 0.5 s heading (under 1 m/s, ``moving_speed``) but still
    # a ± 3 s chord (6 s of travel, 6 m or more, computed here from its path): its neighbours
    # are measured from that chord, so its lane's traffic stays its flow and the flow runs
    # along the road, although the crossing traffic outnumbers the lane's
    tracks, s = _stopping_at_a_crossing()

    def chord_speed(half_s: float) -> np.ndarray:  # [m/s] over ± half_s, NaN near the ends
        k = round(half_s * RATE)
        out = np.full(len(T), np.nan)
        out[k:-k] = (s[2 * k :] - s[: -2 * k]) / (2.0 * half_s)
        return out

    moving = FlowParams().moving_speed
    rows = np.flatnonzero((chord_speed(0.5) < 0.9 * moving) & (chord_speed(3.0) > 1.1 * moving))
    assert rows.size >= 3  # the scene holds such rows

    def at_stop(params: FlowParams) -> tuple[np.ndarray, np.ndarray]:
        f = flow_frame(tracks, params)
        own = np.flatnonzero(f.table["agent_id"].to_numpy() == "stop")[rows]
        assert np.isnan(f.hx[own]).all()  # no heading of its own there
        return f.n_flow[own], np.degrees(np.arctan2(f.uy[own], f.ux[own]))

    n_flow, angle = at_stop(FlowParams())
    assert (n_flow >= 3).all()
    assert np.abs(angle).max() < 2.0
    # the check can fail: measured from its heading (``chord_origin=False``) a vehicle without
    # one takes all its neighbours' mean heading as the origin, 45° or more off the road here
    # with five crossing and three along, and within 20° of that mean it has no traffic
    n_flow, _ = at_stop(FlowParams(chord_origin=False))
    assert (n_flow == 0).all()
