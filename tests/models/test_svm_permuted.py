"""The SVM row's permuted refits on a precomputed kernel predict what refitting the row does."""

from __future__ import annotations

import numpy as np

from stylepredict.evaluation.cv import outer_splits
from stylepredict.models._refit import fit_predict, permuted_scores, svm_permuted_predictions

LABELS = np.array(["aggressive", "conservative"])


def _data(n: int = 160, seed: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    groups = np.repeat([f"e{i}" for i in range(10)], n // 10)
    y = LABELS[(rng.random(n) < 0.35).astype(int)]
    X = rng.normal(size=(n, 6)) * [1.0, 2.0, 0.5, 1.0, 3.0, 1.0]
    X[:, 0] += np.where(y == "aggressive", 1.0, 0.0)
    return X, y, groups


def test_precomputed_kernel_refits_equal_the_row_refitted() -> None:
    X, y, groups = _data()
    splits, _ = outer_splits(y, groups, 4, 0, True)
    rng = np.random.default_rng(1)
    perms = [rng.permutation(y) for _ in range(5)]
    # a label vector whose first training part holds one class only (the fold predicts it)
    one_class = np.full(y.size, "conservative", dtype=object)
    one_class[splits[0][1]] = "aggressive"
    perms.append(one_class.astype(str))
    fixed = [{"C": c} for c in (1.0, 10.0, 1.0, 10.0)]  # each fold's chosen C travels
    fast = svm_permuted_predictions(X, X, splits, perms, fixed, {})
    for labels, got in zip(perms, fast, strict=True):
        want, _, _ = fit_predict("svm", X, X, splits, groups, y, labels, fixed, {}, False, 0, "cpu")
        np.testing.assert_array_equal(got, want)
    # and the scores permuted_scores gives for the svm row are the scores of those predictions
    scores = permuted_scores("svm", X, X, splits, groups, y, perms, fixed, {}, 0, "cpu", False)
    for labels, got, s in zip(perms, fast, scores, strict=True):
        recalls = [np.mean(got[labels == c] == c) for c in LABELS if (labels == c).any()]
        assert s == float(np.mean(recalls))


def test_precomputed_kernel_refits_on_a_held_out_set() -> None:
    X, y, groups = _data()
    X_test, _, _ = _data(seed=9)
    splits = [(np.arange(y.size), np.arange(X_test.shape[0]))]
    perms = [np.random.default_rng(2).permutation(y)]
    got = svm_permuted_predictions(X, X_test, splits, perms, [{"C": 1.0}], {"gamma": 0.2})
    want, _, _ = fit_predict(
        "svm", X, X_test, splits, groups, y, perms[0], [{"C": 1.0}], {"gamma": 0.2}, False, 0,
        "cpu",
    )  # fmt: skip
    np.testing.assert_array_equal(got[0], want)


def test_rounds_by_estimator_reach_only_that_estimators_rows() -> None:
    import polars as pl
    import pytest

    from stylepredict.models.base import ModelError
    from stylepredict.models.evaluation import compare_models

    X, y, groups = _data(n=80)
    features = pl.DataFrame(
        {
            "episode_id": groups,
            "agent_id": [f"a{i}" for i in range(y.size)],
            **{f"closeness_f{k}": X[:, k] for k in range(X.shape[1])},
        }
    )
    labels = pl.DataFrame({"episode_id": groups, "agent_id": features["agent_id"], "behavior": y})
    kw = {"models": ["lr", "svm"], "n_splits": 3, "tune": False, "references": False}
    table = compare_models(
        features, labels, permutation_rounds=6, permutation_rounds_by_estimator={"svm": 3},
        n_bootstrap=0, **kw,
    ).table  # fmt: skip
    rounds = dict(zip(table["model"], table["n_permutations"], strict=True))
    assert rounds["svm"] == 3 and rounds["lr"] == 6
    off = compare_models(
        features, labels, permutation_rounds=6, permutation_rounds_by_estimator={"svm": 0},
        n_bootstrap=0, **kw,
    )  # fmt: skip
    assert off.details["svm"]["permutation"] == {
        "not_run": "permutation_rounds_by_estimator: 0 for 'svm'"
    }
    assert off.details["lr"]["permutation"]["n_permutations"] == 6
    with pytest.raises(ModelError, match="permutation rounds by estimator"):
        compare_models(features, labels, permutation_rounds_by_estimator={"svn": 3}, **kw)


def test_precomputed_kernel_gamma_follows_scikit_learn() -> None:
    # "auto", and "scale" on features with no variance at all (scikit-learn then uses 1)
    X, y, groups = _data(n=80)
    splits, _ = outer_splits(y, groups, 3, 0, True)
    perms = [np.random.default_rng(4).permutation(y)]
    for X_case, extra in ((X, {"gamma": "auto"}), (np.ones_like(X), {})):
        got = svm_permuted_predictions(X_case, X_case, splits, perms, None, extra)
        want, _, _ = fit_predict(
            "svm", X_case, X_case, splits, groups, y, perms[0], None, extra, False, 0, "cpu"
        )
        np.testing.assert_array_equal(got[0], want)
