"""Overtaking: the moment a vehicle passes a graph neighbour driving in an adjacent lane.

For every pair of graph neighbours (i, j) that both move and head the same way, the
longitudinal separation ``s = (p_i − p_j) · u`` and the lateral one ``l = (p_i − p_j) · n``
are taken in the flow frame (``u`` the mean of both agents' flow directions, ``n`` its left
normal). Agent i overtakes j when ``s`` goes from ≤ 0 to > 0 between two consecutive frames at
both of which ``min_lateral_m ≤ |l| ≤ max_lateral_m`` (an adjacent lane, not the same one and not
two over), provided the pair was at least ``margin_m`` behind before and is ``margin_m`` ahead
after within their shared track (a clean pass, not a queue shuffling at walking pace). The event
time is the zero crossing of ``s``, interpolated; ``direction`` is the side i passes on (left
when j is on its right); ``score`` is the closing speed at the pass [m/s].

Position noise makes ``s`` cross zero several times in one slow pass. The crossings of one
*transit*, with no ``|s| ≥ hysteresis_m`` between them, are one pass, timed at the midpoint of
its first and last crossing instead (``score``, ``direction`` and the span are the first
crossing's). The transit has no time limit: on the rows where the pair is seen, |s| must only
stay below ``hysteresis_m``, so two crossings far apart in a jam (with the pair unseen below
``min_speed`` in between) are one pass, timed between them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from stylepredict.detection.schema import OVERTAKING
from stylepredict.detection.signals import Signals
from stylepredict.errors import ConfigError

DEFAULT_MIN_LATERAL_M = 2.0  # [m] closer sideways is the same lane (about half a lane width)
DEFAULT_MAX_LATERAL_M = 6.0  # [m] further sideways is two lanes over (about 1.7 lane widths)
DEFAULT_MARGIN_M = 5.0  # [m] behind before and ahead after (one car length)
DEFAULT_MIN_SPEED = 2.0  # [m/s] both vehicles move at least this fast at the pass
#: [m] zero crossings of s with no |s| ≥ this between them are one pass: about 5 σ of the pair's
#: separation under σ = 0.3 m of position noise per vehicle (chosen on simulator seed 400, from
#: 0, 0.5, 1 and 2 m; docs/DETECTION.md)
DEFAULT_HYSTERESIS_M = 2.0
DEFAULT_SAME_DIRECTION_COS = 0.9  # [-] cosine of the largest heading difference (~26°)


class PairArrays(Protocol):
    """Per-row arrays ``pair_geometry`` reads (``detection.flow.FlowFrame`` and the live
    ``FrameSignals`` have them)."""

    @property
    def x(self) -> np.ndarray:
        """Position x [m]."""

    @property
    def y(self) -> np.ndarray:
        """Position y [m]."""

    @property
    def hx(self) -> np.ndarray:
        """Heading unit vector, x."""

    @property
    def hy(self) -> np.ndarray:
        """Heading unit vector, y."""

    @property
    def speed(self) -> np.ndarray:
        """Speed [m/s]."""

    @property
    def ux(self) -> np.ndarray:
        """Flow direction unit vector, x."""

    @property
    def uy(self) -> np.ndarray:
        """Flow direction unit vector, y."""


@dataclass(frozen=True)
class OvertakingParams:
    """Parameters of the overtaking decision (see the module docstring)."""

    min_lateral_m: float = DEFAULT_MIN_LATERAL_M
    max_lateral_m: float = DEFAULT_MAX_LATERAL_M
    margin_m: float = DEFAULT_MARGIN_M
    min_speed: float = DEFAULT_MIN_SPEED
    hysteresis_m: float = DEFAULT_HYSTERESIS_M

    def validate(self) -> OvertakingParams:
        """Check the parameters.

        Returns:
            self.

        Raises:
            ConfigError: a parameter out of range.
        """
        if not 0 <= self.min_lateral_m < self.max_lateral_m:
            raise ConfigError("overtaking needs 0 ≤ min_lateral_m < max_lateral_m")
        if self.margin_m < 0 or self.min_speed < 0:
            raise ConfigError("overtaking margin_m and min_speed must be ≥ 0")
        if not 0 <= self.hysteresis_m <= self.margin_m:
            raise ConfigError("overtaking needs 0 ≤ hysteresis_m ≤ margin_m")
        return self


def pair_geometry(
    a: PairArrays, i: np.ndarray, j: np.ndarray, p: OvertakingParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rows ``i`` against neighbour rows ``j`` that may pass each other, on their road axis.

    Keeps the pairs heading the same way (within ``DEFAULT_SAME_DIRECTION_COS``), both at least
    ``min_speed``, and with a finite position on the axis of their summed flow directions.

    Returns:
        ``(i, j, s, lat, adjacent)``: the kept pairs, i's offset ahead of j along the axis and
        sideways [m], and whether that sideways offset is an adjacent lane's.
    """
    with np.errstate(invalid="ignore"):
        same = (a.hx[i] * a.hx[j] + a.hy[i] * a.hy[j]) > DEFAULT_SAME_DIRECTION_COS
    keep = same & (a.speed[i] >= p.min_speed) & (a.speed[j] >= p.min_speed)
    i, j = i[keep], j[keep]
    ux, uy = a.ux[i] + a.ux[j], a.uy[i] + a.uy[j]
    norm = np.hypot(ux, uy)
    with np.errstate(invalid="ignore", divide="ignore"):
        ux, uy = ux / norm, uy / norm
    dx, dy = a.x[i] - a.x[j], a.y[i] - a.y[j]
    s = dx * ux + dy * uy
    lat = -dx * uy + dy * ux
    adjacent = (np.abs(lat) >= p.min_lateral_m) & (np.abs(lat) <= p.max_lateral_m)
    ok = np.isfinite(s) & np.isfinite(lat)
    return i[ok], j[ok], s[ok], lat[ok], adjacent[ok]


def _pair_order(
    pair_i: np.ndarray, pair_j: np.ndarray, frame: np.ndarray, n_rows: int
) -> np.ndarray:
    """``np.lexsort((frame, pair_j, pair_i))``: one stable argsort of a combined integer key
    where it fits in 62 bits (a third of the time of the three-key sort at highway scale),
    else the lexsort itself. ``pair_i``, ``pair_j``: rows in ``0 … n_rows − 1``."""
    if frame.size == 0:
        return np.zeros(0, dtype=np.int64)
    f = frame - frame.min()
    n_frames = int(f.max()) + 1
    if n_rows * n_rows * n_frames < (1 << 62):
        key = (pair_i.astype(np.int64) * n_rows + pair_j) * n_frames + f
        return np.argsort(key, kind="stable")
    return np.lexsort((frame, pair_j, pair_i))


def overtaking_events(
    signals: Signals, params: OvertakingParams | None = None, detector: str = "kinematic"
) -> list[dict[str, Any]]:
    """Overtakes as event rows (one per pass, for the overtaker).

    Args:
        signals: the per-frame signals (their flow frame holds the graph's edges).
        params: the decision parameters.
        detector: the name written in the ``detector`` column.

    Returns:
        Row dicts of the events schema, ``other_agent_id`` = the overtaken agent.
    """
    p = (params or OvertakingParams()).validate()
    f = signals.flow
    if f.edge_dst.size == 0:
        return []
    table = signals.table
    t = table["t"].to_numpy()
    frame = table["frame"].to_numpy().astype(np.int64)
    episodes, agents = f.episodes, f.agents
    i, j, s, lat, adjacent = pair_geometry(f, f.edge_dst, f.edge_src, p)
    # one series per ordered pair: the row of j's agent start identifies the agent
    pair_i = f.run_start[i]
    pair_j = f.run_start[j]
    order = _pair_order(pair_i, pair_j, frame[i], len(frame))
    i, j, s, lat, adjacent = i[order], j[order], s[order], lat[order], adjacent[order]
    pi, pj = pair_i[order], pair_j[order]
    fr = frame[i]
    same_pair = (pi[1:] == pi[:-1]) & (pj[1:] == pj[:-1])
    step = same_pair & (fr[1:] == fr[:-1] + 1)
    cross = np.flatnonzero(step & (s[:-1] <= 0) & (s[1:] > 0) & adjacent[:-1] & adjacent[1:])
    if cross.size == 0:
        return []
    new_pair = np.concatenate([[True], ~same_pair])
    group = np.cumsum(new_pair) - 1
    starts = np.flatnonzero(new_pair)
    ends = np.append(starts[1:], len(s))
    far = np.abs(s) >= p.hysteresis_m
    n_far = np.cumsum(far)  # rows with |s| ≥ hysteresis_m up to each row
    out: list[dict[str, Any]] = []
    last_k = -1
    for k in cross:
        g = group[k]
        a, b = starts[g], ends[g]
        before, after = s[a : k + 1], s[k + 1 : b]
        if before.min() > -p.margin_m or after.max() < p.margin_m:
            continue
        w = s[k] / (s[k] - s[k + 1])
        t_pass = float(t[i[k]] + w * (t[i[k + 1]] - t[i[k]]))
        if out and group[last_k] == g and n_far[k] == n_far[last_k]:
            # the same transit as the pair's previous crossing: one pass
            out[-1]["_t_last"] = t_pass
            last_k = int(k)
            continue
        dt = t[i[k + 1]] - t[i[k]]
        behind = np.flatnonzero(before <= -p.margin_m)
        ahead = np.flatnonzero(after >= p.margin_m)
        out.append(
            {
                "episode_id": episodes[i[k]],
                "agent_id": agents[i[k]],
                "style": OVERTAKING,
                "t": t_pass,
                "t_start": float(t[i[a + behind[-1]]]),
                "t_end": float(t[i[k + 1 + ahead[0]]]),
                "score": float((s[k + 1] - s[k]) / dt) if dt > 0 else 0.0,
                "direction": "left" if lat[k] > 0 else "right",
                "detector": detector,
                "other_agent_id": agents[j[k]],
                "_t_first": t_pass,
                "_t_last": t_pass,
            }
        )
        last_k = int(k)
    for row in out:
        row["t"] = 0.5 * (row.pop("_t_first") + row.pop("_t_last"))
    return out
