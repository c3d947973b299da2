"""The input of the live engine: one time stamp's rows of the tracks schema.

A ``Frame`` holds parallel arrays (what a ROS callback has after decoding one message); a polars
frame of tracks rows converts to it with ``Frame.from_tracks``. NaN velocity means "unknown".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import polars as pl

from stylepredict.errors import StylePredictError


class LiveError(StylePredictError, ValueError):
    """A frame or message the live engine cannot use (the message names what and where)."""


@dataclass
class Frame:
    """One time stamp of tracked agents.

    Attributes:
        frame: the frame number on the episode's grid (``t · rate``).
        t: time [s] on the input's own axis.
        agent_id: one id per agent (unique within the frame).
        x, y: position [m] in a fixed frame.
        vx, vy: velocity [m/s], NaN where unknown.
        episode_id: the episode (a new episode resets the session).
        source: what the frame came from, for error messages (file, topic, message index).
    """

    frame: int
    t: float
    agent_id: list[str]
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    episode_id: str = "live"
    source: str = "frame"

    @classmethod
    def from_tracks(cls, rows: pl.DataFrame, source: str = "frame") -> Frame:
        """The rows of one (episode, frame) of a tracks table.

        Raises:
            LiveError: rows of several frames or episodes, or a required column missing.
        """
        for col in ("episode_id", "frame", "t", "agent_id", "x", "y"):
            if col not in rows.columns:
                raise LiveError(f"{source}: column {col!r} missing")
        if rows.height == 0:
            raise LiveError(f"{source}: a frame needs at least one row")
        frames = rows["frame"].unique()
        episodes = rows["episode_id"].unique()
        if len(frames) != 1 or len(episodes) != 1:
            raise LiveError(f"{source}: a frame holds one episode and one frame number")

        def velocity(name: str) -> np.ndarray:
            if name not in rows.columns:
                return np.full(rows.height, np.nan)
            return rows[name].cast(pl.Float64).fill_null(np.nan).to_numpy()

        return cls(
            frame=int(frames[0]),
            t=float(rows["t"][0]),
            agent_id=[str(a) for a in rows["agent_id"].to_list()],
            x=rows["x"].cast(pl.Float64).to_numpy(),
            y=rows["y"].cast(pl.Float64).to_numpy(),
            vx=velocity("vx"),
            vy=velocity("vy"),
            episode_id=str(episodes[0]),
            source=source,
        )

    def check(self) -> None:
        """Raise ``LiveError`` naming the first bad field (lengths, duplicates, non-finite)."""
        n = len(self.agent_id)
        for name in ("x", "y", "vx", "vy"):
            if len(getattr(self, name)) != n:
                raise LiveError(
                    f"{self.source}: field {name} has {len(getattr(self, name))} "
                    f"values for {n} agents"
                )
        if not np.isfinite(self.t):
            raise LiveError(f"{self.source}: field t is not finite ({self.t})")
        bad = ~(np.isfinite(self.x) & np.isfinite(self.y))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise LiveError(f"{self.source}: agent {self.agent_id[k]!r} has a non-finite position")
        if len(set(self.agent_id)) != n:
            seen: set[str] = set()
            dup = next(a for a in self.agent_id if a in seen or seen.add(a))  # type: ignore[func-returns-value]
            raise LiveError(f"{self.source}: agent {dup!r} appears twice in frame {self.frame}")
