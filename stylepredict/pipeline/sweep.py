"""The robustness sweep: TDE against the simulator's ground truth over a grid of noise ε,
graph radius r and polynomial window T, one row per grid point and style.

The ``robustness_sweep`` flow (``flows/sweep.py``) runs the features tasks of every grid point;
the grid, each point's engine parameters and the sweep table are built here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import polars as pl

from stylepredict.engine.features import EngineParams
from stylepredict.pipeline.steps import tde_step

SWEEP_SHARE = 0.3  # aggressive share of the simulated drivers

#: One grid point: (ε, r [m], T [frames]).
Point = tuple[float, float, int]


def sweep_grid(
    epsilons: list[float] | None, radii: list[float] | None, windows: list[int] | None
) -> tuple[list[float], list[float], list[int], list[Point]]:
    """The grid's axes (defaults: ε = 0 and the paper's, r = 20 m, T = 15) and its points.

    Returns:
        ε values, r values, T values, and every (ε, r, T) point (ε slowest, T fastest).
    """
    from stylepredict.engine.noise import PAPER_EPSILONS

    eps_grid = epsilons if epsilons is not None else [0.0, *PAPER_EPSILONS]
    radius_grid = radii or [20.0]
    window_grid = windows or [15]
    grid = [(e, r, w) for e in eps_grid for r in radius_grid for w in window_grid]
    return eps_grid, radius_grid, window_grid, grid


def point_params(point: Point, seed: int) -> EngineParams:
    """The engine parameters of one grid point (the noise seeded with ``seed``)."""
    eps, radius, window = point
    return EngineParams(radius=radius, window=window, centrality_noise=eps, seed=seed)


def point_summary(features: Sequence[Mapping[str, Any]], annotations: pl.DataFrame) -> pl.DataFrame:
    """The ``tde_summary`` of one grid point's features results against the annotations."""
    rates = {k: v for f in features for k, v in f["rates"].items()}
    return tde_step([f["styles"] for f in features], annotations, rates)["summary"]


def point_rows(point: Point, summary: pl.DataFrame) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """A grid point as named values, and its sweep table rows (point values + summary row)."""
    eps, radius, window = point
    named = {"epsilon": eps, "radius": radius, "window": window}
    return named, [{**named, **row} for row in summary.iter_rows(named=True)]
