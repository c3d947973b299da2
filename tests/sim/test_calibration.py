"""The §VI-A calibration loop: loss definition, convergence at the target, iteration table."""

from __future__ import annotations

import itertools

import pytest

from stylepredict.sim.calibration import (
    CALIBRATION_STATS,
    PARAMETER_BOUNDS,
    calibrate,
    calibration_loss,
)
from stylepredict.sim.drivers import AggressiveDriver, ConservativeDriver
from stylepredict.sim.recorder import ScenarioConfig, SimulationError

TINY = ScenarioConfig(vehicles=5, lanes=2, duration=8.0, aggressive_share=0.5)


def test_loss_is_zero_at_target_and_one_at_other_class() -> None:
    target = {s: 1.0 + i for i, s in enumerate(CALIBRATION_STATS)}
    other = {s: v + 2.0 for s, v in target.items()}
    assert calibration_loss(target, target, other) == 0.0
    assert calibration_loss(other, target, other) == pytest.approx(1.0)
    halfway = {s: v + 1.0 for s, v in target.items()}
    assert calibration_loss(halfway, target, other) == pytest.approx(0.5)


def test_paper_parameters_are_converged_immediately() -> None:
    result = calibrate(
        "aggressive", TINY, episodes=1, iterations=3, start=AggressiveDriver.default_params()
    )
    assert result.converged and result.best_loss == 0.0
    assert result.iterations.height == 1  # stops before proposing anything
    # the classes are told apart by the measures (otherwise the loop would have no signal)
    assert result.target_stats["sle_max_overspeeding"] > result.other_stats["sle_max_overspeeding"]


def test_iterations_table_from_a_conservative_start() -> None:
    result = calibrate(
        "aggressive",
        TINY,
        episodes=1,
        iterations=2,
        seed=3,
        start=ConservativeDriver.default_params(),
    )
    table = result.iterations
    assert table["iteration"].to_list() == list(range(table.height))
    assert {f"param_{n}" for n in PARAMETER_BOUNDS} <= set(table.columns)
    assert {f"stat_{s}" for s in CALIBRATION_STATS} <= set(table.columns)
    # each row's loss is the loss of its own measured stats (recomputed independently)
    for row in table.iter_rows(named=True):
        stats = {s: row[f"stat_{s}"] for s in CALIBRATION_STATS}
        loss = calibration_loss(stats, result.target_stats, result.other_stats)
        assert row["loss"] == pytest.approx(loss)
    best = table["best_loss"].to_list()
    assert all(b2 <= b1 for b1, b2 in itertools.pairwise(best))
    assert result.best_loss == min(table["loss"].to_list())
    for name, (lo, hi) in PARAMETER_BOUNDS.items():
        assert table[f"param_{name}"].min() >= lo - 1e-12  # type: ignore[operator]
        assert table[f"param_{name}"].max() <= hi + 1e-12  # type: ignore[operator]


def test_bad_target() -> None:
    with pytest.raises(SimulationError, match="unknown target class"):
        calibrate("reckless", TINY)
