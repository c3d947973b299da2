"""Independent reference implementations the engine tests compare against.

Nothing here imports the engine's graph or centrality code: every reference is written from
SPEC §2–§3 directly, in the slow and obvious way.

- ``networkx_closeness``: closeness per agent-frame by building one networkx graph per frame
  and calling ``nx.closeness_centrality(G, distance="weight", wf_improved=True)``.
- ``dense_eq1_degree``: the paper's Eq. 1 — one dense N×N adjacency per episode, bordered by a
  new row/column (identity on the diagonal) whenever a vehicle appears and updated by the
  rank-2 term δσ(δ)ᵀ with δ = [u, e_i], σ(δ) = [e_i, u] for the new edges u of vehicle i —
  with the "new, slower neighbour" rule of SPEC §3 applied when an entry of A turns on. This is
  the ONLY place in the project where the dense construction exists.
- ``brute_force_accumulated_edges``: every pair ever joined and its first frame, by a triple
  loop over frames and pairs.
- ``reference_velocities``: null ``vx, vy`` filled by finite differences along each run of
  consecutive frames (central inside, one-sided at the ends, 0 for an isolated frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx
import numpy as np
import polars as pl


def _joined(xi: float, yi: float, xj: float, yj: float, r2: float) -> bool:
    """SPEC §2: joined iff ||p_i − p_j||² < μ = r²."""
    dx = xi - xj
    dy = yi - yj
    return dx * dx + dy * dy < r2


def episode_rate(frames: np.ndarray, t: np.ndarray) -> float:
    """The grid rate of an episode from its rows (t = frame / rate): median of frame / t."""
    keep = frames > 0
    if not keep.any():
        return 10.0
    return float(np.median(frames[keep] / t[keep]))


def reference_velocities(tracks: pl.DataFrame) -> dict[tuple[str, int, str], tuple[float, float]]:
    """``(episode, frame, agent) -> (vx, vy)``: the given velocity, or a finite difference."""
    out: dict[tuple[str, int, str], tuple[float, float]] = {}
    for (episode,), ep in tracks.group_by(["episode_id"]):
        rate = episode_rate(ep["frame"].to_numpy(), ep["t"].to_numpy())
        dt = 1.0 / rate
        for (agent,), g in ep.group_by(["agent_id"]):
            g = g.sort("frame")
            frames = g["frame"].to_list()
            xs = g["x"].to_list()
            ys = g["y"].to_list()
            vxs = g["vx"].to_list() if "vx" in g.columns else [None] * g.height
            vys = g["vy"].to_list() if "vy" in g.columns else [None] * g.height
            n = len(frames)
            for k in range(n):
                prev_ok = k > 0 and frames[k - 1] == frames[k] - 1
                next_ok = k < n - 1 and frames[k + 1] == frames[k] + 1
                derived = []
                for p in (xs, ys):
                    if prev_ok and next_ok:
                        derived.append((p[k + 1] - p[k - 1]) / (2.0 * dt))
                    elif next_ok:
                        derived.append((p[k + 1] - p[k]) / dt)
                    elif prev_ok:
                        derived.append((p[k] - p[k - 1]) / dt)
                    else:
                        derived.append(0.0)
                vx = vxs[k] if vxs[k] is not None else derived[0]
                vy = vys[k] if vys[k] is not None else derived[1]
                out[(str(episode), int(frames[k]), str(agent))] = (float(vx), float(vy))
    return out


def _frames(tracks: pl.DataFrame):
    """Yield (episode, frame, agents, xs, ys) per frame, agents sorted."""
    df = tracks.sort("episode_id", "frame", "agent_id")
    for (episode, frame), g in df.group_by(["episode_id", "frame"], maintain_order=True):
        yield (
            str(episode),
            int(frame),
            g["agent_id"].to_list(),
            g["x"].to_list(),
            g["y"].to_list(),
        )


def networkx_closeness(tracks: pl.DataFrame, radius: float) -> dict[tuple[str, int, str], float]:
    """Closeness per ``(episode, frame, agent)`` from networkx on each frame's graph."""
    r2 = radius * radius
    out: dict[tuple[str, int, str], float] = {}
    for episode, frame, agents, xs, ys in _frames(tracks):
        g = nx.Graph()
        g.add_nodes_from(range(len(agents)))
        for i in range(len(agents)):
            for j in range(i + 1, len(agents)):
                if _joined(xs[i], ys[i], xs[j], ys[j], r2):
                    g.add_edge(i, j, weight=float(np.hypot(xs[i] - xs[j], ys[i] - ys[j])))
        cc = nx.closeness_centrality(g, distance="weight", wf_improved=True)
        for i, agent in enumerate(agents):
            out[(episode, frame, str(agent))] = float(cc[i])
    return out


@dataclass
class DenseEpisode:
    """The dense Eq. 1 state of one episode.

    Attributes:
        index: vehicle id -> row/column of A (in order of first appearance).
        adjacency: A, N×N, identity on the diagonal, symmetric 0/1 off it.
        counted: C, N×N, C[i, j] = 1 iff j counts as a new slower neighbour of i.
    """

    index: dict[str, int]
    adjacency: np.ndarray
    counted: np.ndarray

    def border(self, agent: str) -> None:
        """A_{t+1} = [[A_t, 0], [0, 1]]: a new vehicle gets a new row/column."""
        n = len(self.index)
        self.index[agent] = n
        a = np.zeros((n + 1, n + 1))
        a[:n, :n] = self.adjacency
        a[n, n] = 1.0
        self.adjacency = a
        c = np.zeros((n + 1, n + 1))
        c[:n, :n] = self.counted
        self.counted = c

    def rank2_update(self, i: int, new_neighbours: list[int]) -> None:
        """A += δσ(δ)ᵀ with δ = [u, e_i], σ(δ) = [e_i, u], u the indicator of new edges of i."""
        n = self.adjacency.shape[0]
        u = np.zeros(n)
        u[new_neighbours] = 1.0
        e = np.zeros(n)
        e[i] = 1.0
        delta = np.stack([u, e], axis=1)  # N×2
        sigma = np.stack([e, u], axis=1)  # columns swapped
        self.adjacency = self.adjacency + delta @ sigma.T


def dense_eq1_degree(tracks: pl.DataFrame, radius: float) -> dict[tuple[str, int, str], int]:
    """Degree per ``(episode, frame, agent)`` by the dense Eq. 1 construction (SPEC §2–§3)."""
    r2 = radius * radius
    vel = reference_velocities(tracks)
    states: dict[str, DenseEpisode] = {}
    out: dict[tuple[str, int, str], int] = {}
    for episode, frame, agents, xs, ys in _frames(tracks):
        st = states.setdefault(episode, DenseEpisode({}, np.zeros((0, 0)), np.zeros((0, 0))))
        for agent in agents:
            if agent not in st.index:
                st.border(agent)
        speed = [float(np.hypot(*vel[(episode, frame, str(a))])) for a in agents]
        idx = [st.index[a] for a in agents]
        for p in range(len(agents)):
            new = []
            for q in range(p + 1, len(agents)):
                if _joined(xs[p], ys[p], xs[q], ys[q], r2) and st.adjacency[idx[p], idx[q]] == 0:
                    new.append(q)
            if not new:
                continue
            st.rank2_update(idx[p], [idx[q] for q in new])
            for q in new:  # the first frame p and q are joined: the faster one counts the other
                if speed[p] > speed[q]:
                    st.counted[idx[p], idx[q]] = 1.0
                elif speed[q] > speed[p]:
                    st.counted[idx[q], idx[p]] = 1.0
        degree = st.counted.sum(axis=1)
        for a, i in zip(agents, idx, strict=True):
            out[(episode, frame, str(a))] = int(degree[i])
    for st in states.values():  # the construction's invariants: symmetric 0/1, unit diagonal
        assert np.array_equal(st.adjacency, st.adjacency.T)
        assert set(np.unique(st.adjacency)) <= {0.0, 1.0}
        assert np.all(np.diag(st.adjacency) == 1.0)
    return out


def brute_force_accumulated_edges(tracks: pl.DataFrame, radius: float) -> pl.DataFrame:
    """``episode_id, agent_i, agent_j, first_frame, distance`` of every pair ever joined."""
    r2 = radius * radius
    first: dict[tuple[str, str, str], tuple[int, float]] = {}
    for episode, frame, agents, xs, ys in _frames(tracks):
        for p in range(len(agents)):
            for q in range(len(agents)):
                if p == q or not _joined(xs[p], ys[p], xs[q], ys[q], r2):
                    continue
                a, b = sorted((str(agents[p]), str(agents[q])))
                key = (episode, a, b)
                if key not in first:
                    first[key] = (frame, float(np.hypot(xs[p] - xs[q], ys[p] - ys[q])))
    rows = [
        {"episode_id": e, "agent_i": a, "agent_j": b, "first_frame": f, "distance": d}
        for (e, a, b), (f, d) in first.items()
    ]
    schema = {
        "episode_id": pl.String,
        "agent_i": pl.String,
        "agent_j": pl.String,
        "first_frame": pl.Int64,
        "distance": pl.Float64,
    }
    return pl.DataFrame(rows, schema=schema).sort("episode_id", "first_frame", "agent_i", "agent_j")
