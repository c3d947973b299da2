"""The per-cell study: cell tasks on worker processes, and per-cell engine results joined into
the engine's result on all cells (compared with the engine run on the stacked tracks)."""

from __future__ import annotations

import polars as pl
import pytest

from stylepredict.engine.features import EngineParams, EngineResult, run_engine
from stylepredict.pipeline.sim_study import cell_study, combined_result
from stylepredict.sim.batch import scenario_jobs, simulate_batch
from stylepredict.sim.recorder import ScenarioConfig

TABLES = ("centrality", "polynomials", "styles", "summary", "features")


@pytest.fixture(scope="module")
def cells(tmp_path_factory: pytest.TempPathFactory) -> list[list[dict[str, object]]]:
    out = tmp_path_factory.mktemp("cells")
    jobs = []
    for n, lanes in ((6, 2), (9, 3)):  # two cells, two episodes each
        config = ScenarioConfig(vehicles=n, lanes=lanes, duration=6.0, name="cells")
        jobs += scenario_jobs(config, 2, 5)
    index = simulate_batch(jobs, out, workers=1, progress=False).sort("episode_id")
    by_cell: dict[tuple[int, int], list[dict[str, object]]] = {}
    for row in index.iter_rows(named=True):
        by_cell.setdefault((row["vehicles"], row["lanes"]), []).append(row)
    return list(by_cell.values())


def _assert_same(a: EngineResult, b: EngineResult) -> None:
    for name in TABLES:
        x, y = getattr(a, name), getattr(b, name)
        assert x.height > 0, name
        assert x.equals(y), name
    assert a.rates == b.rates and a.alpha == b.alpha and a.params == b.params


@pytest.mark.parametrize("alpha", ["auto", "gcv"])
def test_joined_cell_results_equal_the_engine_on_all_cells(
    cells: list[list[dict[str, object]]], alpha: str
) -> None:
    params = EngineParams(alpha=alpha)
    parts = [cell_study(rows, params, True) for rows in cells]
    tracks = [p[0] for p in parts]
    assert all(t is not None for t in tracks)
    stacked = pl.concat([t for t in tracks if t is not None], how="vertical_relaxed")
    reference = run_engine(stacked, params)
    joined = combined_result([p[3] for p in parts], [t for t in tracks if t is not None], params)
    _assert_same(joined, reference)
    # the segment ids really were renumbered: the second cell's start after the first's
    assert joined.polynomials["segment"].n_unique() == reference.polynomials["segment"].n_unique()


def test_cell_study_without_data_returns_only_the_result(
    cells: list[list[dict[str, object]]],
) -> None:
    params = EngineParams()
    tracks, labels, maneuvers, result = cell_study(cells[0], params, False)
    assert tracks is None and labels is None and maneuvers is None
    _assert_same(result, cell_study(cells[0], params, True)[3])
