"""Benchmark: the engine's closeness + degree against networkx per frame, in the same run.

Two scenes:

- (a) a dense urban scene: ~150 frames × 85 vehicles on a street grid, r = 20 m;
- (b) a 4-lane highway: 3,000 frames × 100 vehicles, r = 20 m.

The reference builds one networkx graph per frame (edges from a vectorised pairwise-distance
test), calls ``nx.closeness_centrality(G, distance="weight", wf_improved=True)`` and applies the
"new, slower neighbour" degree rule with a set of met pairs. The engine
(``stylepredict.engine.centrality.centrality``) is called once to warm up (numba JIT compile or
load, reported separately) and then timed as the best of a few runs, networkx too. Printed:
times, ratio, agreement (max |Δ closeness| vs networkx, degree mismatches) and peak memory
(tracemalloc peak of the call, which sees numpy but not numba's own allocations, and the
process's peak RSS).

Run: ``.venv/bin/pytest -m benchmark -s benchmarks/bench_engine.py`` or
``.venv/bin/python benchmarks/bench_engine.py``.
"""

from __future__ import annotations

import resource
import time
import tracemalloc
from dataclasses import dataclass

import networkx as nx
import numpy as np
import polars as pl
import pytest

RADIUS_M = 20.0
RATE_HZ = 10.0
TARGETS = {"urban": 100.0, "highway": 50.0}  # ≥ this many times networkx
HIGHWAY_MAX_S = 1.0  # (b) under 1 s


def _table(
    episode: str, x: np.ndarray, y: np.ndarray, vx: np.ndarray, vy: np.ndarray
) -> pl.DataFrame:
    """Tracks rows from (frames × vehicles) arrays."""
    n_frames, n_veh = x.shape
    frames = np.repeat(np.arange(n_frames, dtype=np.int32), n_veh)
    return pl.DataFrame(
        {
            "episode_id": [episode] * (n_frames * n_veh),
            "frame": frames,
            "t": frames / RATE_HZ,
            "agent_id": np.tile(np.array([f"v{k:03d}" for k in range(n_veh)]), n_frames),
            "x": x.ravel(),
            "y": y.ravel(),
            "vx": vx.ravel(),
            "vy": vy.ravel(),
        }
    )


def urban_scene(n_frames: int = 150, n_veh: int = 85, seed: int = 0) -> pl.DataFrame:
    """Vehicles on a 4 × 4 street grid (160 m square, streets every 40 m), 3–12 m/s, wrapping."""
    rng = np.random.default_rng(seed)
    size = 160.0
    street = rng.integers(0, 4, n_veh) * 40.0 + rng.choice([-1.75, 1.75], n_veh)
    along = rng.uniform(0, size, n_veh)
    speed = rng.uniform(3.0, 12.0, n_veh) * rng.choice([-1.0, 1.0], n_veh)
    horizontal = rng.random(n_veh) < 0.5
    t = np.arange(n_frames)[:, None] / RATE_HZ
    pos = np.mod(along + speed * t, size)
    x = np.where(horizontal, pos, street)
    y = np.where(horizontal, street, pos)
    vx = np.broadcast_to(np.where(horizontal, speed, 0.0), x.shape)
    vy = np.broadcast_to(np.where(horizontal, 0.0, speed), x.shape)
    return _table("urban", x, y, vx, vy)


def highway_scene(n_frames: int = 3000, n_veh: int = 100, seed: int = 1) -> pl.DataFrame:
    """A 4-lane highway (3.5 m lanes), 100 vehicles at 20–35 m/s on a 1.5 km ring."""
    rng = np.random.default_rng(seed)
    length = 1500.0
    lane = rng.integers(0, 4, n_veh)
    x0 = rng.uniform(0, length, n_veh)
    speed = rng.uniform(20.0, 35.0, n_veh)
    t = np.arange(n_frames)[:, None] / RATE_HZ
    x = np.mod(x0 + speed * t, length)
    y = np.broadcast_to(lane * 3.5, x.shape).astype(np.float64)
    vx = np.broadcast_to(speed, x.shape)
    vy = np.zeros_like(x)
    return _table("highway", x, y, vx, vy)


def networkx_reference(tracks: pl.DataFrame, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Closeness and degree per row (in the table's row order) with networkx per frame."""
    r2 = radius * radius
    closeness = np.zeros(tracks.height)
    degree = np.zeros(tracks.height, dtype=np.int64)
    counts: dict[str, int] = {}
    met: set[tuple[str, str]] = set()
    df = tracks.with_row_index("_row")
    for _, g in df.group_by(["episode_id", "frame"], maintain_order=True):
        rows = g["_row"].to_numpy()
        ids = g["agent_id"].to_list()
        x = g["x"].to_numpy()
        y = g["y"].to_numpy()
        speed = np.hypot(g["vx"].to_numpy(), g["vy"].to_numpy())
        dx = x[:, None] - x[None, :]
        dy = y[:, None] - y[None, :]
        ii, jj = np.nonzero(np.triu(dx * dx + dy * dy < r2, 1))
        graph = nx.Graph()
        graph.add_nodes_from(range(len(ids)))
        graph.add_weighted_edges_from(
            zip(ii.tolist(), jj.tolist(), np.hypot(dx[ii, jj], dy[ii, jj]).tolist(), strict=True)
        )
        cc = nx.closeness_centrality(graph, distance="weight", wf_improved=True)
        for i, j in zip(ii.tolist(), jj.tolist(), strict=True):
            key = (ids[i], ids[j]) if ids[i] < ids[j] else (ids[j], ids[i])
            if key in met:
                continue
            met.add(key)
            if speed[i] > speed[j]:
                counts[ids[i]] = counts.get(ids[i], 0) + 1
            elif speed[j] > speed[i]:
                counts[ids[j]] = counts.get(ids[j], 0) + 1
        for k, row in enumerate(rows):
            closeness[row] = cc[k]
            degree[row] = counts.get(ids[k], 0)
    return closeness, degree


@dataclass
class CaseResult:
    """Figures of one scene."""

    name: str
    n_frames: int
    n_vehicles: int
    networkx_s: float
    engine_s: float
    warmup_s: float
    max_abs_diff: float
    degree_mismatches: int
    tracemalloc_peak_mib: float
    maxrss_mib: float
    derived_velocity_s: float

    @property
    def ratio(self) -> float:
        return self.networkx_s / self.engine_s

    def lines(self) -> list[str]:
        target = TARGETS[self.name]
        met = self.ratio >= target and (self.name != "highway" or self.engine_s < HIGHWAY_MAX_S)
        return [
            f"[{self.name}] {self.n_frames} frames x {self.n_vehicles} vehicles, r = {RADIUS_M} m",
            f"  networkx per frame : {self.networkx_s:8.3f} s   (best of N)",
            f"  engine (best of N) : {self.engine_s:8.4f} s   (first call incl. JIT/cache load: "
            f"{self.warmup_s:.3f} s)",
            f"  ratio              : {self.ratio:8.1f} x   (target >= {target:.0f} x"
            + (f", under {HIGHWAY_MAX_S} s" if self.name == "highway" else "")
            + f": {'met' if met else 'MISSED'})",
            f"  agreement          : max |closeness diff| = {self.max_abs_diff:.2e}, "
            f"degree mismatches = {self.degree_mismatches}",
            f"  engine, vx/vy null : {self.derived_velocity_s:8.4f} s   (velocities derived from "
            "positions; not a target)",
            f"  memory             : tracemalloc peak {self.tracemalloc_peak_mib:.1f} MiB, "
            f"process peak RSS {self.maxrss_mib:.0f} MiB",
        ]


def run_case(name: str, tracks: pl.DataFrame, repeats: int = 5, nx_repeats: int = 1) -> CaseResult:
    """Time networkx and the engine on one scene (best of a few runs each) and compare."""
    from stylepredict.engine.centrality import centrality

    t0 = time.perf_counter()
    centrality(tracks.head(200), RADIUS_M)
    warmup = time.perf_counter() - t0

    nx_s = np.inf
    for _ in range(nx_repeats):
        t0 = time.perf_counter()
        ref_c, ref_d = networkx_reference(tracks, RADIUS_M)
        nx_s = min(nx_s, time.perf_counter() - t0)

    best = np.inf
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = centrality(tracks, RADIUS_M)
        best = min(best, time.perf_counter() - t0)
    assert out is not None
    tracemalloc.start()
    centrality(tracks, RADIUS_M)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    maxrss_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    no_velocity = tracks.with_columns(pl.lit(None, pl.Float64).alias(c) for c in ("vx", "vy"))
    derived = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        centrality(no_velocity, RADIUS_M)
        derived = min(derived, time.perf_counter() - t0)
    n_frames = tracks["frame"].n_unique()
    return CaseResult(
        name=name,
        n_frames=n_frames,
        n_vehicles=tracks["agent_id"].n_unique(),
        networkx_s=nx_s,
        engine_s=best,
        warmup_s=warmup,
        max_abs_diff=float(np.max(np.abs(out["closeness"].to_numpy() - ref_c))),
        degree_mismatches=int(np.sum(out["degree"].to_numpy() != ref_d)),
        tracemalloc_peak_mib=peak / 2**20,
        maxrss_mib=maxrss_kib / 1024,
        derived_velocity_s=derived,
    )


def _report(result: CaseResult) -> CaseResult:
    print()
    print("\n".join(result.lines()))
    assert result.max_abs_diff <= 1e-9, "engine closeness disagrees with networkx"
    assert result.degree_mismatches == 0, "engine degree disagrees with the networkx-side rule"
    return result


@pytest.mark.benchmark
def test_bench_urban() -> None:
    _report(run_case("urban", urban_scene(), repeats=20, nx_repeats=2))


@pytest.mark.benchmark
def test_bench_highway() -> None:
    _report(run_case("highway", highway_scene(), repeats=5))


def main() -> None:
    """Run both scenes and print the figures."""
    _report(run_case("urban", urban_scene(), repeats=20, nx_repeats=2))
    _report(run_case("highway", highway_scene(), repeats=5))


if __name__ == "__main__":
    main()
