"""Hand-built traffic scenes with known lane-change crossings and passing moments."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl

from stylepredict.ingest.datasets import FEET, NGSIM_COLUMNS

RATE = 10.0  # [Hz]
LANE = 3.5  # [m] lane width


def smooth_step(t: np.ndarray, t0: float, duration: float) -> np.ndarray:
    """0 before t0, 1 after t0 + duration, a half-cosine in between (crosses 0.5 at the middle)."""
    u = np.clip((t - t0) / duration, 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * u))


def road_xy(s: np.ndarray, d: np.ndarray, curve_radius: float | None) -> tuple[np.ndarray, ...]:
    """Map road coordinates (along s, left offset d) to x, y on a straight road or a left arc."""
    if curve_radius is None:
        return s, d
    phi = s / curve_radius
    r = curve_radius - d
    return r * np.sin(phi), curve_radius - r * np.cos(phi)


def scene(
    vehicles: dict[str, tuple[float, float, float, np.ndarray | None]],
    duration: float = 12.0,
    angle: float = 0.0,
    shift: tuple[float, float] = (0.0, 0.0),
    curve_radius: float | None = None,
) -> pl.DataFrame:
    """A tracks table: per agent (start s [m], speed [m/s], lane offset d [m], extra d(t) or None).

    The whole scene is rotated by ``angle`` [rad] and translated by ``shift`` [m]. Velocity
    columns are left null (derived from positions).
    """
    t = np.arange(round(duration * RATE) + 1) / RATE
    rows = []
    c, sn = np.cos(angle), np.sin(angle)
    for agent, (s0, v, d0, extra) in vehicles.items():
        s = s0 + v * t
        d = d0 + (extra if extra is not None else 0.0)
        x, y = road_xy(s, d, curve_radius)
        xr, yr = c * x - sn * y + shift[0], sn * x + c * y + shift[1]
        for k in range(len(t)):
            rows.append(("ep", k, float(t[k]), agent, float(xr[k]), float(yr[k])))
    df = pl.DataFrame(rows, schema=["episode_id", "frame", "t", "agent_id", "x", "y"], orient="row")
    return df.with_columns(
        pl.col("frame").cast(pl.Int32),
        pl.lit(None, dtype=pl.Float64).alias("vx"),
        pl.lit(None, dtype=pl.Float64).alias("vy"),
        pl.lit("car").alias("agent_type"),
        pl.lit(None, dtype=pl.Int16).alias("lane"),
    )


def lane_change_scene(
    t0: float = 4.5, duration: float = 3.0, lateral: float = LANE, **kw: object
) -> tuple[pl.DataFrame, float]:
    """Agent ``lc`` moves one lane to the left between t0 and t0 + duration among 4 keepers.

    Returns:
        The tracks and the crossing time (the lane boundary, half way: t0 + duration / 2).
    """
    t = np.arange(round(12.0 * RATE) + 1) / RATE
    move = lateral * smooth_step(t, t0, duration)
    vehicles = {
        "lc": (0.0, 15.0, 0.0, move),
        "a": (18.0, 15.0, 0.0, None),
        "b": (-16.0, 15.0, 0.0, None),
        "c": (-14.0, 15.0, LANE, None),
        "d": (25.0, 15.0, LANE, None),
    }
    return scene(vehicles, **kw), t0 + duration / 2  # type: ignore[arg-type]


def as_ngsim_csv(tracks: pl.DataFrame, path: Path, api_export: bool = False) -> Path:
    """The scene in NGSIM's own layout: integer vehicle ids, feet, Global_Time in ms.

    ``api_export``: as data.transportation.gov's API writes the table, column names in lower
    case and a ``location`` column last."""
    ids = {a: k + 1 for k, a in enumerate(sorted(set(tracks["agent_id"])))}
    header = [c.lower() for c in (*NGSIM_COLUMNS, "location")] if api_export else NGSIM_COLUMNS
    lines = [",".join(header)]
    for r in tracks.sort("frame", "agent_id").iter_rows(named=True):
        gt = 1_113_433_135_300 + round(r["t"] * 1000)
        x, y = r["x"] / FEET, r["y"] / FEET
        lane = r.get("lane") or 1  # the tracks' lane id where they have one
        lines.append(
            f"{ids[r['agent_id']]},{r['frame'] + 1},121,{gt},{x},{y},0,0,15,6,2,0,0,{lane},0,0,0,0"
            + (",i-80" if api_export else "")
        )
    path.write_text("\n".join(lines) + "\n")
    return path


def as_highd_csv(tracks: pl.DataFrame, path: Path, meta: bool = False) -> Path:
    """The scene as highD records it: 25 Hz frames, image axes (y downward, so the scene's y
    negated), the box's top-left corner, velocities from the positions; ``laneId`` from the
    tracks' ``lane`` where they have one (else 2). Vehicle ids number the agents in the order
    of their names. ``meta``: also ``NN_recordingMeta.csv`` (25 Hz) and ``NN_tracksMeta.csv``
    beside it (else the reader warns and assumes 25 Hz)."""
    # 25 Hz source samples of the 10 Hz scene (linear between its frames)
    lines = ["frame,id,x,y,width,height,xVelocity,yVelocity,laneId"]
    agents = sorted(tracks.partition_by("agent_id", as_dict=True).items())
    for k, (_agent, track) in enumerate(agents):
        track = track.sort("t")
        t = track["t"].to_numpy()
        ts = np.arange(0.0, t[-1] + 1e-9, 1 / 25)
        xs, ys = np.interp(ts, t, track["x"].to_numpy()), np.interp(ts, t, track["y"].to_numpy())
        vx, vy = np.gradient(xs, ts), np.gradient(ys, ts)
        lane = (
            track["lane"].fill_null(2).to_numpy() if "lane" in track.columns else np.full(t.size, 2)
        )
        lanes = lane[np.clip(np.searchsorted(t, ts + 1e-9) - 1, 0, t.size - 1)]  # the last frame's
        for f in range(ts.size):
            lines.append(
                f"{f + 1},{k + 1},{xs[f] - 2.25},{-ys[f] - 0.9},4.5,1.8,{vx[f]},{-vy[f]},{lanes[f]}"
            )
    path.write_text("\n".join(lines) + "\n")
    if meta:
        prefix = path.stem.split("_")[0]
        path.with_name(f"{prefix}_recordingMeta.csv").write_text("id,frameRate\n1,25\n")
        rows = "".join(f"{k + 1},Car\n" for k in range(len(agents)))
        path.with_name(f"{prefix}_tracksMeta.csv").write_text("id,class\n" + rows)
    return path
