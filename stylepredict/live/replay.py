"""Replay a tracks table frame by frame, paced like ``ros2 bag play``.

The tracks come from ``stylepredict.ingest.ingest_file`` (any file ``ingest`` reads, with its
adapters and topic selection) or straight from a table; each (episode, frame) becomes one
``Frame``. Pacing: ``speed`` 1 plays in real time, 10 ten times faster, ``None`` as fast as
the engine goes.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import polars as pl

from stylepredict.live.frames import Frame
from stylepredict.tracks import conform_tracks, episode_rates


def tracks_frames(tracks: pl.DataFrame, source: str = "tracks") -> list[Frame]:
    """Every (episode, frame) of a tracks table as a ``Frame``, in episode then frame order."""
    df = conform_tracks(tracks)
    order = df.select("episode_id").unique(maintain_order=True)["episode_id"].to_list()
    out: list[Frame] = []
    for ep in order:
        part = df.filter(pl.col("episode_id") == ep).sort("frame", maintain_order=True)
        for (fr,), rows in part.group_by(["frame"], maintain_order=True):
            out.append(Frame.from_tracks(rows, f"{source}: episode {ep} frame {fr}"))
    return out


def rates_of(tracks: pl.DataFrame) -> dict[str, float]:
    """The grid rate [Hz] of each episode."""
    return episode_rates(conform_tracks(tracks))


def paced(
    frames: list[Frame], speed: float | None, loop: bool = False
) -> Iterator[tuple[Frame, float]]:
    """Yield ``(frame, due)`` at the pace of the frames' times; ``due`` is the
    ``time.perf_counter()`` at which the frame was due (its arrival time).

    Args:
        frames: the frames, in order.
        speed: playback speed factor (1 = real time); None: no waiting.
        loop: start again at the end (forever).
    """
    while True:
        start = time.perf_counter()
        t0 = frames[0].t if frames else 0.0
        prev_t = t0
        base = start
        for f in frames:
            if f.t < prev_t:  # a new episode restarts the clock
                base, t0 = time.perf_counter(), f.t
            prev_t = f.t
            due = base + (f.t - t0) / speed if speed else time.perf_counter()
            wait = due - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            yield f, due
        if not loop or not frames:
            return
