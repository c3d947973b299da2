"""Bootstrap intervals, paired comparison and permutation p-values against direct computations."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
from sklearn.metrics import balanced_accuracy_score

from stylepredict.evaluation.cv import SplitError, outer_splits
from stylepredict.evaluation.stats import (
    MIN_PAIRED_EPISODES,
    bootstrap_ci,
    paired_bootstrap,
    permutation_test,
)
from stylepredict.models import ModelError
from stylepredict.models.evaluation import compare_models

LABELS = ["aggressive", "conservative"]


def _toy(seed: int, n_groups: int = 12, per: int = 10) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    groups = np.repeat([f"g{i}" for i in range(n_groups)], per)
    y = rng.choice(LABELS, size=groups.size)
    pred = np.where(rng.random(groups.size) < 0.8, y, rng.choice(LABELS, size=groups.size))
    return y, pred, groups


def test_bootstrap_matches_a_direct_episode_resampling() -> None:
    y, pred, groups = _toy(0)
    low, high = bootstrap_ci(y, pred, groups, LABELS, n_resamples=300, seed=5)
    # the same resamples, drawn the same way, scored by scikit-learn on concatenated rows
    names = np.unique(groups)
    idx = np.random.default_rng(5).integers(0, names.size, size=(300, names.size))
    scores = []
    for draw in idx:
        rows = np.concatenate([np.flatnonzero(groups == names[i]) for i in draw])
        scores.append(balanced_accuracy_score(y[rows], pred[rows]))
    ref_low, ref_high = np.quantile(scores, [0.025, 0.975])
    assert (low, high) == pytest.approx((ref_low, ref_high))
    assert low <= balanced_accuracy_score(y, pred) <= high


def test_paired_bootstrap_difference_and_direction() -> None:
    y, good, groups = _toy(1)
    rng = np.random.default_rng(2)
    bad = rng.choice(LABELS, size=y.size)
    out = paired_bootstrap(y, good, bad, groups, LABELS, n_resamples=500, seed=0)
    expected = balanced_accuracy_score(y, good) - balanced_accuracy_score(y, bad)
    assert out["diff"] == pytest.approx(expected)
    assert out["ci_low"] > 0 and out["p_value"] < 0.01
    same = paired_bootstrap(y, good, good, groups, LABELS, n_resamples=200, seed=0)
    assert same["diff"] == 0.0 and same["p_value"] == 1.0


def _episodes(misses: list[int]) -> tuple[np.ndarray, ...]:
    """Episodes of 2 aggressive and 2 conservative agents; ``a`` is always right, ``b`` misses
    ``misses[k]`` of episode k's aggressive agents."""
    y, a, b, groups = [], [], [], []
    for k, miss in enumerate(misses):
        truth = ["aggressive", "aggressive", "conservative", "conservative"]
        y += truth
        a += truth
        b += ["conservative"] * miss + truth[miss:]
        groups += [f"e{k}"] * 4
    return np.array(y), np.array(a), np.array(b), np.array(groups)


def test_paired_bootstrap_with_too_few_episodes_judges_nothing() -> None:
    # by hand: a's balanced accuracy is 1; b finds 2 of 4 aggressive agents, all conservative
    # ones: (0.5 + 1) / 2 = 0.75; the difference 0.25 is the same on every resample
    y, a, b, groups = _episodes([1, 1])
    two = paired_bootstrap(y, a, b, groups, LABELS, n_resamples=1000, seed=0)
    assert two["diff"] == pytest.approx(0.25)
    assert np.isnan(two["ci_low"]) and np.isnan(two["ci_high"]) and np.isnan(two["p_value"])
    assert two["n_episodes"] == 2 < MIN_PAIRED_EPISODES
    assert two["not_judged"] == "2 episode(s), fewer than 3"
    # three episodes, no spread between them: still nothing to judge by (p was the 1/R floor)
    flat = paired_bootstrap(*_episodes([1, 1, 1]), LABELS, n_resamples=1000, seed=0)
    assert flat["diff"] == pytest.approx(0.25) and np.isnan(flat["p_value"])
    assert flat["not_judged"] == "the same non-zero difference on every resample"
    # three episodes that differ (b misses 0, 1, 2 of 2): judged; diff (1 - 0.75) by hand
    spread = paired_bootstrap(*_episodes([0, 1, 2]), LABELS, n_resamples=1000, seed=0)
    assert spread["not_judged"] is None and spread["diff"] == pytest.approx(0.25)
    assert 0.0 <= spread["ci_low"] < spread["ci_high"] <= 0.5
    assert 0.0 < spread["p_value"] <= 1.0


def _swap_reference(y: np.ndarray, a: np.ndarray, b: np.ndarray, groups: np.ndarray) -> float:
    """The exact paired randomization p by brute force: every way of swapping ``a`` and
    ``b`` within episodes, each scored by scikit-learn on the swapped rows."""
    import itertools

    names = np.unique(groups)
    observed = abs(balanced_accuracy_score(y, a) - balanced_accuracy_score(y, b))
    hits = 0
    for pattern in itertools.product([False, True], repeat=names.size):
        pa, pb = a.copy(), b.copy()
        for name, swapped in zip(names, pattern, strict=True):
            if swapped:
                rows = groups == name
                pa[rows], pb[rows] = b[rows], a[rows]
        d = balanced_accuracy_score(y, pa) - balanced_accuracy_score(y, pb)
        hits += abs(d) >= observed - 1e-12
    return hits / 2**names.size


@pytest.mark.parametrize("misses", [[0, 1, 2], [1, 2, 1, 0], [0, 1, 2, 1, 2, 1]])
def test_the_paired_p_is_the_exact_swap_test(misses: list[int]) -> None:
    """Few episodes that all lean one way: the bootstrap's p fell to its 1/R floor (0.001 on
    the README's 4 episodes); the swap test's cannot fall below 2 / 2ⁿ."""
    y, a, b, groups = _episodes(misses)
    out = paired_bootstrap(y, a, b, groups, LABELS, n_resamples=1000, seed=0)
    assert out["p_value"] == pytest.approx(_swap_reference(y, a, b, groups))
    assert out["p_value"] >= 2 / 2 ** len(misses)


def test_the_paired_p_of_many_episodes_draws_random_swaps() -> None:
    """14 episodes (beyond the exact enumeration): random swaps estimate the exact p."""
    from stylepredict.evaluation.stats import EXACT_SWAP_EPISODES

    rng = np.random.default_rng(4)
    misses = list(rng.integers(0, 3, size=14))
    misses[0] = 0  # some episodes where b is as good as a
    y, a, b, groups = _episodes(misses)
    assert len(misses) > EXACT_SWAP_EPISODES
    # a wrong on every 5th agent, b on some conservative ones too: a p far from 0 and 1
    other = np.where(y == "aggressive", "conservative", "aggressive")
    a = np.where(np.arange(a.size) % 5 == 0, other, a)
    b = np.where((np.arange(b.size) % 9 == 0) & (y == "conservative"), "aggressive", b)
    # the exact p, row by row over all 2¹⁴ patterns (scikit-learn per pattern takes a minute)
    names, episode = np.unique(groups, return_inverse=True)
    patterns = ((np.arange(2**names.size)[:, None] >> np.arange(names.size)) & 1).astype(bool)
    swapped = patterns[:, episode]  # (pattern, row)
    right_a, right_b = np.where(swapped, b == y, a == y), np.where(swapped, a == y, b == y)

    def balanced(right: np.ndarray) -> np.ndarray:
        return np.mean([right[:, y == c].mean(axis=1) for c in LABELS], axis=0)

    d = balanced(right_a) - balanced(right_b)
    observed = abs(balanced_accuracy_score(y, a) - balanced_accuracy_score(y, b))
    assert abs(d[0]) == pytest.approx(observed)  # pattern 0 swaps nothing
    exact = float(np.mean(np.abs(d) >= observed - 1e-12))
    out = paired_bootstrap(y, a, b, groups, LABELS, n_resamples=4000, seed=1)
    assert 0.1 < exact < 0.3 and out["p_value"] == pytest.approx(exact, abs=0.02)


def _centroid_cv(X: np.ndarray, groups: np.ndarray) -> object:
    """A cheap refit-per-permutation score: 3-fold grouped nearest-centroid balanced accuracy."""
    names = np.unique(groups)
    folds = [np.isin(groups, names[k::3]) for k in range(3)]

    def score(labels: np.ndarray) -> float:
        pred = np.empty(labels.size, dtype=object)
        for held in folds:
            c = {v: X[~held & (labels == v)].mean(axis=0) for v in LABELS}
            d = np.stack([np.linalg.norm(X[held] - c[v], axis=1) for v in LABELS])
            pred[held] = np.array(LABELS)[d.argmin(axis=0)]
        return float(balanced_accuracy_score(labels, pred.astype(str)))

    return score


def test_permutation_p_shuffled_labels_high_planted_signal_low() -> None:
    rng = np.random.default_rng(0)
    groups = np.repeat([f"g{i}" for i in range(10)], 8)
    y = np.array(LABELS * 40)
    planted = rng.normal(size=(80, 3)) + np.where(y == "aggressive", 1.5, 0.0)[:, None]
    result = permutation_test(_centroid_cv(planted, groups), y, 200, seed=1)
    assert result["p_value"] < 0.01 and result["n_permutations"] == 200
    assert result["p_value"] == pytest.approx(1 / 201)  # no permuted score reaches it
    large = []
    for seed in range(10):
        noise = np.random.default_rng(100 + seed).normal(size=(80, 3))
        large.append(permutation_test(_centroid_cv(noise, groups), y, 200, seed=seed)["p_value"])
    assert sum(p > 0.05 for p in large) >= 7  # ~95 % expected under the null
    within = permutation_test(
        _centroid_cv(planted, groups), y, 50, seed=1, groups=groups, scheme="within-episode"
    )
    assert within["scheme"] == "within-episode" and within["p_value"] < 0.05


def test_compare_models_p_values_planted_and_shuffled() -> None:
    rng = np.random.default_rng(4)
    n = 60
    episodes = np.repeat([f"e{i}" for i in range(6)], n // 6)
    y = np.array(LABELS * (n // 2))
    signal = rng.normal(size=n) + np.where(y == "aggressive", 2.0, 0.0)
    features = pl.DataFrame(
        {
            "episode_id": episodes,
            "agent_id": [f"a{i}" for i in range(n)],
            "closeness_mean": signal,
            "closeness_std": rng.normal(size=n),
        }
    )
    labels = pl.DataFrame({"episode_id": episodes, "agent_id": features["agent_id"], "behavior": y})
    kw = {"models": ["lr"], "n_splits": 2, "tune": False}
    planted = compare_models(features, labels, permutation_rounds=120, **kw)
    lr = planted.table.filter(pl.col("model") == "lr").row(0, named=True)
    assert lr["p_value"] < 0.01 and lr["n_permutations"] == 120
    assert lr["ci_low"] <= lr["weighted_accuracy"] <= lr["ci_high"]
    assert lr["baseline"] == "majority" and lr["diff_ci_low"] > 0
    shuffled = labels.with_columns(pl.Series("behavior", rng.permutation(y)))
    null = compare_models(
        features.with_columns(pl.Series("closeness_mean", rng.normal(size=n))), shuffled, **kw
    )
    assert null.table.filter(pl.col("model") == "lr")["p_value"][0] > 0.05


def test_fewer_episodes_than_folds_runs_leave_one_episode_out() -> None:
    y = np.array(LABELS * 12)
    groups = np.repeat(["e0", "e1", "e2"], 8)
    splits, description = outer_splits(y, groups, n_splits=5, seed=0)
    assert description.startswith("leave-one-episode-out") and len(splits) == 3
    for train, held in splits:
        assert np.unique(groups[held]).size == 1
        assert not set(groups[held]) & set(groups[train])
    with pytest.raises(SplitError, match="24 labelled agents lie in 1 episode"):
        outer_splits(y, np.full(y.size, "only"), n_splits=5, seed=0)
    ungrouped, why = outer_splits(y, np.full(y.size, "only"), 5, 0, grouped=False)
    assert "ungrouped" in why and len(ungrouped) == 5


def test_compare_models_one_episode_is_an_error_not_ungrouped_cv() -> None:
    n = 20
    features = pl.DataFrame(
        {
            "episode_id": ["e"] * n,
            "agent_id": [f"a{i}" for i in range(n)],
            "closeness_mean": np.arange(n, dtype=float),
        }
    )
    labels = features.select("episode_id", "agent_id").with_columns(
        pl.Series("behavior", LABELS * (n // 2))
    )
    with pytest.raises(ModelError, match="1 episode"):
        compare_models(features, labels, models=["lr"], tune=False, permutation_rounds=0)


def test_observation_length_columns_are_dropped_and_listed() -> None:
    rng = np.random.default_rng(0)
    n = 40
    y = np.array(LABELS * (n // 2))
    features = pl.DataFrame(
        {
            "episode_id": np.repeat([f"e{i}" for i in range(4)], n // 4),
            "agent_id": [f"a{i}" for i in range(n)],
            # a perfect leak: aggressive agents observed twice as long
            "n_frames": np.where(y == "aggressive", 200.0, 100.0),
            "duration_s": np.where(y == "aggressive", 20.0, 10.0),
            "closeness_mean": rng.normal(size=n),
        }
    )
    labels = features.select("episode_id", "agent_id").with_columns(pl.Series("behavior", y))
    result = compare_models(
        features, labels, models=["lr"], n_splits=2, tune=False, permutation_rounds=0
    )
    assert result.protocol["dropped_columns"] == ["n_frames", "duration_s"]
    assert result.protocol["feature_columns"] == ["closeness_mean"]
    lr = result.table.filter(pl.col("model") == "lr")["weighted_accuracy"][0]
    assert lr < 0.8  # the leak did not reach the model
