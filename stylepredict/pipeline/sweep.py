"""The robustness sweep: TDE against the simulator's ground truth over a grid of noise ε,
graph radius r and polynomial window T, one row per grid point and style.

The ``robustness_sweep`` flow (``flows/sweep.py``) runs the features tasks of every grid point;
the grid, each point's engine parameters and the sweep table are built here.

Noise scores maneuvers that the noise-free engine leaves unscored (a flat series, e.g. of an
agent with no neighbour in range), so a point's ``n_scored`` and ``mean_tde_s`` with ε > 0
cover other maneuvers than those of ε = 0. Each ε > 0 point is therefore also compared with
the ε = 0 point of the same (r, T), on the same episodes, on the maneuvers both scored
(``paired_points``, ``evaluation.tde.paired_tde_summary``): the ``PAIRED_COLUMNS`` of its rows,
null on the ε = 0 rows and where the grid has no ε = 0 point of that (r, T).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import polars as pl

from stylepredict.engine.features import EngineParams
from stylepredict.evaluation.stats import DEFAULT_BOOTSTRAP
from stylepredict.evaluation.tde import PAIRED_COLUMNS, paired_tde_summary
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


def point_tde(
    features: Sequence[Mapping[str, Any]], annotations: pl.DataFrame
) -> dict[str, pl.DataFrame]:
    """``per_maneuver`` and ``summary`` TDE of one grid point's features results."""
    rates = {k: v for f in features for k, v in f["rates"].items()}
    return tde_step([f["styles"] for f in features], annotations, rates)


def noise_free_point(point: Point, grid: Sequence[Point]) -> Point | None:
    """The ε = 0 point of the same (r, T) that ``point`` is compared with, or None (``point``
    is noise-free, or the grid has no such point)."""
    eps, radius, window = point
    reference = (0.0, radius, window)
    return reference if eps != 0 and reference in grid else None


def paired_points(
    per_maneuver: Mapping[Point, pl.DataFrame],
    seed: int = 0,
    n_resamples: int = DEFAULT_BOOTSTRAP,
) -> dict[Point, pl.DataFrame | None]:
    """Each point's ``paired_tde_summary`` against its noise-free point (None where it has none).

    Args:
        per_maneuver: point → its ``tde_per_maneuver`` table (every point on the same
            episodes and annotations).
        seed: the episode bootstrap's seed.
        n_resamples: its resamples.
    """
    grid = list(per_maneuver)
    out: dict[Point, pl.DataFrame | None] = {}
    for point, table in per_maneuver.items():
        reference = noise_free_point(point, grid)
        out[point] = (
            None
            if reference is None
            else paired_tde_summary(
                per_maneuver[reference], table, n_resamples=n_resamples, seed=seed
            )
        )
    return out


def point_rows(
    point: Point, summary: pl.DataFrame, paired: pl.DataFrame | None = None
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """A grid point as named values, and its sweep table rows (point values + summary row +
    the ``PAIRED_COLUMNS`` of its style in ``paired``, null without it)."""
    eps, radius, window = point
    named = {"epsilon": eps, "radius": radius, "window": window}
    by_style = {} if paired is None else {r["style"]: r for r in paired.iter_rows(named=True)}
    rows = []
    for row in summary.iter_rows(named=True):
        pair = by_style.get(row.get("style"), {})
        rows.append({**named, **row, **{c: pair.get(c) for c in PAIRED_COLUMNS}})
    return named, rows
