"""Moving frame → fixed frame: a time-indexed 2-D transform tree from ``/tf`` and odometry.

Objects reported in a vehicle frame (``base_link``, a lidar frame) must be put into one fixed
frame (the method needs global coordinates). The log's poses form a tree: each pose sample says
"frame ``child`` sits at (x, y, yaw) in frame ``parent`` at time t" (``tf2_msgs/TFMessage``
transforms, ``nav_msgs/Odometry`` with ``header.frame_id`` → ``child_frame_id``). A frame that
is nobody's child is a root, taken as fixed. A point in frame F at time t goes to the root by
composing F's chain of parents, each edge interpolated at t (x, y linearly, yaw on the unwrapped
angle); static transforms (``/tf_static``, or one sample only) hold for all times.
Observations outside an edge's time span (no extrapolation) or across a pose gap longer than
``max_gap`` cannot be placed and are dropped and counted by the caller.

Only planar motion is modelled: z, roll and pitch are ignored (ground vehicles on a road).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

#: Frame names that always mean "the vehicle" (REP 105 and common drivers): objects in one of
#: these with no pose in the log cannot be placed in a fixed frame.
MOVING_FRAME_NAMES = frozenset(
    {
        "base_link",
        "base_footprint",
        "ego",
        "ego_vehicle",
        "vehicle",
        "velodyne",
        "lidar",
        "lidar_top",
        "hero",
        "imu_link",
        "camera",
        "radar",
    }
)


@dataclass
class _Edge:
    parent: str
    t: list[int] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    yaw: list[float] = field(default_factory=list)
    static: bool = False
    _arrays: tuple[np.ndarray, ...] | None = None

    def arrays(self) -> tuple[np.ndarray, ...]:
        if self._arrays is None:
            t = np.asarray(self.t, dtype=np.int64)
            order = np.argsort(t, kind="stable")
            yaw = np.unwrap(np.asarray(self.yaw, dtype=float)[order])
            self._arrays = (
                t[order],
                np.asarray(self.x, dtype=float)[order],
                np.asarray(self.y, dtype=float)[order],
                yaw,
            )
        return self._arrays


class FrameTree:
    """Poses of frames relative to their parents over time (see the module docstring)."""

    def __init__(self, max_gap_s: float = 1.0) -> None:
        self.edges: dict[str, _Edge] = {}
        self.max_gap_ns = int(max_gap_s * 1e9)

    def add(
        self,
        child: str,
        parent: str,
        t_ns: int,
        x: float,
        y: float,
        yaw: float,
        static: bool = False,
    ) -> None:
        """Record that ``child`` sits at (x, y, yaw) in ``parent`` at ``t_ns``."""
        child, parent = child.lstrip("/"), parent.lstrip("/")
        if not child or child == parent:
            return
        edge = self.edges.get(child)
        if edge is None or edge.parent != parent:
            # a re-parented frame keeps its latest parent (tf forbids two parents)
            edge = _Edge(parent)
            self.edges[child] = edge
        edge.t.append(int(t_ns))
        edge.x.append(float(x))
        edge.y.append(float(y))
        edge.yaw.append(float(yaw))
        edge.static = edge.static or static
        edge._arrays = None

    def has(self, frame: str) -> bool:
        """True when the frame has a parent pose (it moves and can be transformed)."""
        return frame.lstrip("/") in self.edges

    def root_of(self, frame: str) -> str:
        """The fixed root frame above ``frame``."""
        seen = set()
        f = frame.lstrip("/")
        while f in self.edges and f not in seen:
            seen.add(f)
            f = self.edges[f].parent
        return f

    def to_root(
        self, frame: str, t_ns: np.ndarray, x: np.ndarray, y: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Transform points of ``frame`` at times ``t_ns`` into the root frame.

        Returns:
            (x, y, yaw of the frame in the root, ok) — ``ok`` False where a pose is missing.
        """
        f = frame.lstrip("/")
        ok = np.ones(len(t_ns), dtype=bool)
        xr, yr = np.asarray(x, dtype=float).copy(), np.asarray(y, dtype=float).copy()
        total_yaw = np.zeros(len(t_ns))
        seen: set[str] = set()
        while f in self.edges and f not in seen:
            seen.add(f)
            e = self.edges[f]
            te, xe, ye, we = e.arrays()
            if e.static or len(te) == 1:
                ex = np.full(len(t_ns), xe[-1])
                ey = np.full(len(t_ns), ye[-1])
                ew = np.full(len(t_ns), we[-1])
            else:
                tq = t_ns.astype(np.int64)
                inside = (tq >= te[0]) & (tq <= te[-1])
                hi = np.clip(np.searchsorted(te, tq, side="left"), 1, len(te) - 1)
                gap = te[hi] - te[hi - 1]
                ok &= inside & (gap <= self.max_gap_ns)
                tf = (tq - te[0]).astype(float)
                tef = (te - te[0]).astype(float)
                ex = np.interp(tf, tef, xe)
                ey = np.interp(tf, tef, ye)
                ew = np.interp(tf, tef, we)
            c, s = np.cos(ew), np.sin(ew)
            xr, yr = ex + c * xr - s * yr, ey + s * xr + c * yr
            total_yaw += ew
            f = e.parent
        return xr, yr, total_yaw, ok


def is_known_moving(frame: str) -> bool:
    """True for frame names that mean the vehicle itself (see ``MOVING_FRAME_NAMES``)."""
    return frame.lstrip("/").lower() in MOVING_FRAME_NAMES


def frames_needing_pose(frames: Iterable[str | None], tree: FrameTree) -> list[str]:
    """Moving-named frames among ``frames`` for which the tree has no pose."""
    out = []
    for f in sorted({f for f in frames if f}):
        if not tree.has(f) and is_known_moving(f):
            out.append(f)
    return out
