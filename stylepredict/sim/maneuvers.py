"""Ground-truth maneuver intervals from recorded simulation arrays (the TDE reference, SPEC §8).

Every function here is pure numpy on per-frame arrays (frames × agents), so it can be checked on
hand-made cases. Styles use the canonical names of ``stylepredict`` (``MANEUVER_STYLES``):

- ``sudden_lane_change`` (SLC): every completed lane change, from the decision (the last frame
  before lateral motion: the frame before the target lane first differs) to settling in the new
  lane (lateral offset from the new lane's centre within ``settle_lateral_m`` and heading within
  ``settle_heading_rad`` of the lane's). A lane change aborted before the centre crosses the
  boundary is not a lane change (the lane index never flips) and is not recorded.
- ``overtaking`` (OT): agent i overtakes j when x_i − x_j goes from ≤ 0 to > 0 between two frames
  at both of which i and j are in adjacent lanes. The interval runs from the frame at which i
  came within ``overtake_margin_m`` behind j to the frame at which it is that far ahead (clipped
  to the track). Recorded for the overtaker, with ``other_agent_id`` = the overtaken.
- ``overspeeding`` (OS): maximal stretches with speed above the posted limit lasting at least
  ``overspeed_min_s``.
- ``weaving`` (W): runs of at least ``weave_min_changes`` consecutive lane changes of one agent in
  alternating directions, each starting within ``weave_window_s`` of the run's first start.
  The interval runs from the first change's start to the last change's end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import polars as pl

from stylepredict.errors import ConfigError

OVERSPEEDING = "overspeeding"
OVERTAKING = "overtaking"
SUDDEN_LANE_CHANGE = "sudden_lane_change"
WEAVING = "weaving"
MANEUVER_STYLES: tuple[str, ...] = (OVERSPEEDING, OVERTAKING, SUDDEN_LANE_CHANGE, WEAVING)
STYLE_ABBREVIATIONS: dict[str, str] = {
    OVERSPEEDING: "OS",
    OVERTAKING: "OT",
    SUDDEN_LANE_CHANGE: "SLC",
    WEAVING: "W",
}

MANEUVERS_SCHEMA: dict[str, pl.DataType] = {
    "episode_id": pl.String(),
    "agent_id": pl.String(),
    "style": pl.String(),
    "start_frame": pl.Int32(),
    "end_frame": pl.Int32(),
    "start_t": pl.Float64(),
    "end_t": pl.Float64(),
    "other_agent_id": pl.String(),
    "lane_from": pl.Int16(),
    "lane_to": pl.Int16(),
}


class ManeuverError(ConfigError):
    """Maneuver-extraction options or arrays are inconsistent."""


@dataclass(frozen=True)
class ManeuverConfig:
    """Thresholds of the ground-truth maneuver definitions (see the module docstring).

    Attributes:
        speed_limit: posted speed limit for overspeeding [m/s] (30 m/s = 108 km/h, highway-v0's
            lane limit, between the conservative 25 ± 10 % and the aggressive 40 m/s).
        overspeed_min_s: shortest stretch above the limit that counts [s].
        settle_lateral_m: |lateral offset| from the new lane's centre that counts as settled [m].
        settle_heading_rad: |heading − lane heading| that counts as settled [rad].
        overtake_margin_m: longitudinal distance behind/ahead that opens/closes an overtaking [m].
        weave_window_s: window from the first lane change's start in which the next ones must
            start [s].
        weave_min_changes: lane changes in a weaving run [-].
    """

    speed_limit: float = 30.0
    overspeed_min_s: float = 0.5
    settle_lateral_m: float = 0.1
    settle_heading_rad: float = 0.01
    overtake_margin_m: float = 5.0
    weave_window_s: float = 8.0
    weave_min_changes: int = 2

    def validate(self) -> ManeuverConfig:
        """Check ranges.

        Returns:
            self.

        Raises:
            ManeuverError: a threshold is out of range.
        """
        for name in ("speed_limit", "settle_lateral_m", "settle_heading_rad", "weave_window_s"):
            if not getattr(self, name) > 0:
                raise ManeuverError(
                    f"maneuver option {name} must be > 0, got {getattr(self, name)}"
                )
        if self.overspeed_min_s < 0 or self.overtake_margin_m < 0:
            raise ManeuverError("overspeed_min_s and overtake_margin_m must be >= 0")
        if self.weave_min_changes < 2:
            raise ManeuverError(f"weave_min_changes must be >= 2, got {self.weave_min_changes}")
        return self


@dataclass(frozen=True)
class Interval:
    """One maneuver of one agent, in frames (inclusive)."""

    agent: int
    style: str
    start_frame: int
    end_frame: int
    other: int | None = None
    lane_from: int | None = None
    lane_to: int | None = None


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (start, end) index pairs of the True runs of a 1-D boolean array."""
    if mask.size == 0:
        return []
    padded = np.concatenate(([False], mask.astype(bool), [False]))
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def lane_changes(
    lane: np.ndarray,
    target_lane: np.ndarray,
    lateral: np.ndarray,
    heading_error: np.ndarray,
    config: ManeuverConfig,
) -> list[Interval]:
    """Completed lane changes per agent.

    Args:
        lane: lane index per (frame, agent), int.
        target_lane: the driver's target lane per (frame, agent) (after its decision that frame).
        lateral: lateral offset from the centre of ``lane`` per (frame, agent) [m].
        heading_error: heading minus the lane's heading per (frame, agent) [rad].
        config: thresholds.

    Returns:
        One ``Interval`` (style ``sudden_lane_change``) per lane flip, sorted by agent and start.
    """
    n_frames, n_agents = lane.shape
    settled = (np.abs(lateral) <= config.settle_lateral_m) & (
        np.abs(heading_error) <= config.settle_heading_rad
    )
    out: list[Interval] = []
    for a in range(n_agents):
        flips = np.flatnonzero(lane[1:, a] != lane[:-1, a]) + 1
        for k, f_flip in enumerate(flips):
            f = int(f_flip)
            new_lane = lane[f, a]
            # Decision: walk back while the target already was the new lane; the frame before the
            # first such frame is the last one without lateral motion towards it.
            start = f
            lower = int(flips[k - 1]) if k > 0 else 0
            while start > lower and target_lane[start - 1, a] == new_lane:
                start -= 1
            start = max(start - 1, 0)
            upper = int(flips[k + 1]) if k + 1 < len(flips) else n_frames
            ok = np.flatnonzero(settled[f:upper, a])
            end = f + int(ok[0]) if ok.size else upper - 1
            out.append(
                Interval(
                    agent=a,
                    style=SUDDEN_LANE_CHANGE,
                    start_frame=int(start),
                    end_frame=int(end),
                    lane_from=int(lane[f - 1, a]),
                    lane_to=int(new_lane),
                )
            )
    return out


def overspeeding(speed: np.ndarray, rate_hz: float, config: ManeuverConfig) -> list[Interval]:
    """Stretches above the posted speed limit, at least ``overspeed_min_s`` long.

    Args:
        speed: speed per (frame, agent) [m/s].
        rate_hz: frame rate [Hz].
        config: thresholds.

    Returns:
        One ``Interval`` per stretch (inclusive frames), sorted by agent and start.
    """
    out: list[Interval] = []
    for a in range(speed.shape[1]):
        for s, e in _runs(speed[:, a] > config.speed_limit):
            if (e - s + 1) / rate_hz >= config.overspeed_min_s - 1e-9:  # duration of the frames
                out.append(Interval(agent=a, style=OVERSPEEDING, start_frame=s, end_frame=e))
    return out


def overtakings(x: np.ndarray, lane: np.ndarray, config: ManeuverConfig) -> list[Interval]:
    """Order flips between agents in adjacent lanes (see the module docstring).

    Args:
        x: longitudinal position per (frame, agent) [m] (the road runs along +x).
        lane: lane index per (frame, agent).
        config: thresholds.

    Returns:
        One ``Interval`` per flip, for the overtaker, ``other`` = the overtaken.
    """
    n_frames = x.shape[0]
    if n_frames < 2:
        return []
    d = x[:, :, None] - x[:, None, :]  # d[f, i, j] = x_i − x_j
    adjacent = np.abs(lane[:, :, None].astype(np.int64) - lane[:, None, :]) == 1
    flip = (d[:-1] <= 0) & (d[1:] > 0) & adjacent[:-1] & adjacent[1:]
    out: list[Interval] = []
    margin = config.overtake_margin_m
    for f0, i, j in zip(*np.nonzero(flip), strict=True):
        f = int(f0) + 1
        gap = d[:, i, j]
        start = f - 1
        while start > 0 and gap[start - 1] > -margin and gap[start - 1] <= 0:
            start -= 1
        end = f
        while end < n_frames - 1 and gap[end] < margin:
            end += 1
        out.append(
            Interval(agent=int(i), style=OVERTAKING, start_frame=start, end_frame=end, other=int(j))
        )
    out.sort(key=lambda iv: (iv.agent, iv.start_frame, iv.other or 0))
    return out


def weaving(changes: list[Interval], rate_hz: float, config: ManeuverConfig) -> list[Interval]:
    """Runs of lane changes in alternating directions (see the module docstring).

    Args:
        changes: lane changes (``lane_changes`` output).
        rate_hz: frame rate [Hz].
        config: thresholds.

    Returns:
        One ``Interval`` (style ``weaving``) per run.
    """
    window = config.weave_window_s * rate_hz
    by_agent: dict[int, list[Interval]] = {}
    for c in changes:
        by_agent.setdefault(c.agent, []).append(c)
    out: list[Interval] = []
    for agent, items in sorted(by_agent.items()):
        items = sorted(items, key=lambda c: c.start_frame)
        k = 0
        while k < len(items):
            run = [items[k]]
            for nxt in items[k + 1 :]:
                prev = run[-1]
                prev_dir = np.sign((prev.lane_to or 0) - (prev.lane_from or 0))
                dir_ = np.sign((nxt.lane_to or 0) - (nxt.lane_from or 0))
                if dir_ == -prev_dir and nxt.start_frame - run[0].start_frame <= window:
                    run.append(nxt)
                else:
                    break
            if len(run) >= config.weave_min_changes:
                out.append(
                    Interval(
                        agent=agent,
                        style=WEAVING,
                        start_frame=run[0].start_frame,
                        end_frame=max(c.end_frame for c in run),
                        lane_from=run[0].lane_from,
                        lane_to=run[-1].lane_to,
                    )
                )
                k += len(run)
            else:
                k += 1
    return out


def maneuvers_table(
    intervals: list[Interval], episode_id: str, agent_ids: list[str], rate_hz: float
) -> pl.DataFrame:
    """The maneuvers table (``MANEUVERS_SCHEMA``) of one episode, sorted by agent, style, start.

    Args:
        intervals: maneuvers with agent indices.
        episode_id: the episode.
        agent_ids: agent id per index.
        rate_hz: frame rate [Hz] (``t = frame / rate``).

    Returns:
        The table.
    """
    rows = {
        "episode_id": [episode_id] * len(intervals),
        "agent_id": [agent_ids[iv.agent] for iv in intervals],
        "style": [iv.style for iv in intervals],
        "start_frame": [iv.start_frame for iv in intervals],
        "end_frame": [iv.end_frame for iv in intervals],
        "start_t": [iv.start_frame / rate_hz for iv in intervals],
        "end_t": [iv.end_frame / rate_hz for iv in intervals],
        "other_agent_id": [None if iv.other is None else agent_ids[iv.other] for iv in intervals],
        "lane_from": [iv.lane_from for iv in intervals],
        "lane_to": [iv.lane_to for iv in intervals],
    }
    return pl.DataFrame(rows, schema=MANEUVERS_SCHEMA).sort(
        "agent_id", "style", "start_frame", "other_agent_id", nulls_last=True
    )
