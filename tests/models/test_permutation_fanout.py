"""Permuted refits spread over worker processes give the same p-values as in one process."""

from __future__ import annotations

import multiprocessing
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from typing import Any

import numpy as np
import polars as pl

from stylepredict.models.evaluation import PERMUTATION_CHUNKS, compare_models

LABELS = ["aggressive", "conservative"]
ROUNDS = 16  # permutations per row


class CountingExecutor(Executor):
    """Forwards to a process pool and counts the tasks submitted."""

    def __init__(self, pool: ProcessPoolExecutor) -> None:
        self.pool = pool
        self.submitted = 0

    def submit(self, fn: Any, /, *args: Any, **kwargs: Any) -> Future[Any]:
        self.submitted += 1
        return self.pool.submit(fn, *args, **kwargs)


def _data() -> tuple[pl.DataFrame, pl.DataFrame]:
    rng = np.random.default_rng(7)
    n = 72
    episodes = np.repeat([f"e{i}" for i in range(8)], n // 8)
    y = np.array(LABELS * (n // 2))
    weak = rng.normal(size=n) + np.where(y == "aggressive", 0.6, 0.0)  # p neither 1/(R+1) nor 1
    features = pl.DataFrame(
        {
            "episode_id": episodes,
            "agent_id": [f"a{i}" for i in range(n)],
            "closeness_mean": weak,
            "closeness_std": rng.normal(size=n),
            "degree_mean": rng.normal(size=n),
        }
    )
    labels = pl.DataFrame({"episode_id": episodes, "agent_id": features["agent_id"], "behavior": y})
    return features, labels


def test_permutations_on_worker_processes_match_one_process() -> None:
    features, labels = _data()
    kw: dict[str, Any] = {
        "models": ["lr"],
        "n_splits": 3,
        "tune": True,  # the refits reuse each fold's chosen C: that must travel too
        "permutation_rounds": ROUNDS,
        "references": False,
        "n_bootstrap": 50,
        "random_state": 3,
    }
    here = compare_models(features, labels, **kw)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=2, mp_context=context) as pool:
        counting = CountingExecutor(pool)
        spread = compare_models(features, labels, executor=counting, **kw)
    permuted_rows = 2  # lr and majority
    assert counting.submitted >= permuted_rows * PERMUTATION_CHUNKS
    drop = ["fit_seconds"]
    assert spread.table.drop(drop).equals(here.table.drop(drop))
    p = here.table.filter(pl.col("model") == "lr")["p_value"][0]
    assert 1 / (ROUNDS + 1) < p < 1  # a p-value that an off-by-one permutation would move
    for name in ("lr", "majority"):
        a = here.details[name]["permutation"]
        b = spread.details[name]["permutation"]
        assert a == b and a["n_permutations"] == ROUNDS


def test_without_an_executor_each_row_is_refitted_before_the_next_is_reported(
    monkeypatch: Any,
) -> None:
    import stylepredict.models.evaluation as evaluation

    features, labels = _data()
    log: list[str] = []
    real = evaluation.permuted_scores

    def logged(estimator: str, *args: Any) -> list[float]:
        log.append(f"refit {estimator}")
        return real(estimator, *args)

    monkeypatch.setattr(evaluation, "permuted_scores", logged)
    compare_models(
        features, labels, models=["lr"], n_splits=3, tune=False, permutation_rounds=1,
        references=False, n_bootstrap=0, progress=lambda done, total: log.append(f"row {done}"),
    )  # fmt: skip
    # lr's permuted refits, its row reported, then majority's (not every refit first)
    assert log == ["refit lr", "row 1", "refit majority", "row 2"]
