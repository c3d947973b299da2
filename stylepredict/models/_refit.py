"""One row's refits for the Table IV comparison (``stylepredict.models.evaluation``).

``fit_predict`` fits a row on every split's training part and predicts the held-out part (the
inner hyper-parameter search on each training part when asked); ``permuted_scores`` does it for
a list of permuted label vectors, the task that spreads a permutation test over workers (a
top-level function, so that a process pool or a Dask worker can run it).
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np

from stylepredict.evaluation.cv import SplitError, outer_splits
from stylepredict.models.base import BEHAVIOURS
from stylepredict.models.registry import PARAM_GRIDS, make_model


def _inner_splits(y: np.ndarray, groups: np.ndarray, seed: int) -> list[Any] | None:
    try:
        return outer_splits(y, groups, 3, seed)[0]
    except SplitError:
        return None


def _fit_one(
    estimator: str,
    X_tr: Any,
    y_tr: np.ndarray,
    g_tr: np.ndarray,
    tune: bool,
    seed: int,
    device: str,
    params: dict[str, Any] | None = None,
) -> tuple[Any, dict[str, Any]]:
    from sklearn.model_selection import GridSearchCV

    model = make_model(estimator, random_state=seed, device=device, **(params or {}))
    grid = PARAM_GRIDS.get(estimator) if tune else None
    splits = _inner_splits(y_tr, g_tr, seed + 1) if grid else None
    if not grid or splits is None:
        return model.fit(X_tr, y_tr), {}
    search = GridSearchCV(model, grid, cv=splits, scoring="balanced_accuracy", refit=True)
    with warnings.catch_warnings():
        # small inner folds: a fold's predictions may hold a class its truth lacks
        warnings.filterwarnings("ignore", category=UserWarning, module="sklearn.metrics")
        search.fit(X_tr, y_tr)
    return search.best_estimator_, dict(search.best_params_)


def _take(X: Any, rows: np.ndarray) -> Any:
    if isinstance(X, list):
        return [X[i] for i in rows]
    return X[rows]


def balanced(y_true: np.ndarray, pred: np.ndarray) -> float:
    """Weighted (balanced) accuracy without input checks (the permutation loop calls it often;
    ``evaluation.scores.classification_scores`` gives the same number, the tests check it)."""
    recalls = [float(np.mean(pred[y_true == c] == c)) for c in BEHAVIOURS if (y_true == c).any()]
    return float(np.mean(recalls))


def fit_predict(
    estimator: str,
    X: Any,
    X_eval: Any,
    splits: list[Any],
    groups: np.ndarray,
    truth: np.ndarray,
    labels: np.ndarray,
    fixed: list[dict[str, Any]] | None,
    extra_params: dict[str, Any],
    tune: bool,
    seed: int,
    device: str,
) -> tuple[np.ndarray, list[float], list[dict[str, Any]]]:
    """Fit one row on every split's training part (``labels``), predict the held-out part.

    Returns:
        The pooled predictions, the weighted accuracy per fold and each fold's chosen
        hyper-parameters.
    """
    pred = np.empty(truth.size, dtype=object)
    fold_wa: list[float] = []
    best_params: list[dict[str, Any]] = []
    for i, (train, held) in enumerate(splits):
        params = {**extra_params, **(fixed[i] if fixed else {})}
        if np.unique(labels[train]).size < 2:  # a permuted fold may lose a class
            pred[held] = labels[train][0]
            fold_wa.append(balanced(truth[held], pred[held].astype(str)))
            best_params.append({})
            continue
        model, best = _fit_one(
            estimator,
            _take(X, train),
            labels[train],
            groups[train],
            tune,
            seed,
            device,
            params,
        )
        pred[held] = model.predict(_take(X_eval, held))
        fold_wa.append(balanced(truth[held], pred[held].astype(str)))
        best_params.append(best)
    return pred.astype(str), fold_wa, best_params


def timed_fit_predict(
    *args: Any,
) -> tuple[np.ndarray, list[float], list[dict[str, Any]], float]:
    """``fit_predict(*args)`` and its wall time [s] (a task of the Table IV comparison)."""
    t0 = time.perf_counter()
    pred, fold_wa, best = fit_predict(*args)
    return pred, fold_wa, best, time.perf_counter() - t0


def permuted_scores(
    estimator: str,
    X: Any,
    X_eval: Any,
    splits: list[Any],
    groups: np.ndarray,
    truth: np.ndarray,
    perms: list[np.ndarray],
    fixed: list[dict[str, Any]],
    extra_params: dict[str, Any],
    seed: int,
    device: str,
    holdout: bool,
) -> list[float]:
    """Weighted accuracy of the row refitted on each of ``perms`` (scored against the permuted
    labels in cross-validation, against ``truth`` on a held-out set), in their order.

    The RBF-SVM row (``estimator == "svm"``) is refitted through ``svm_permuted_predictions``:
    the same support-vector problem on each permutation, with each fold's kernel matrix
    computed once instead of once per permutation.
    """
    if estimator == "svm":
        preds = svm_permuted_predictions(X, X_eval, splits, perms, fixed, extra_params)
        return [
            balanced(truth if holdout else labels, pred)
            for labels, pred in zip(perms, preds, strict=True)
        ]
    out = []
    for labels in perms:
        pred, _, _ = fit_predict(
            estimator, X, X_eval, splits, groups, truth, labels, fixed, extra_params, False,
            seed, device,
        )  # fmt: skip
        out.append(balanced(truth if holdout else labels, pred))
    return out


def svm_permuted_predictions(
    X: Any,
    X_eval: Any,
    splits: list[Any],
    perms: list[np.ndarray],
    fixed: list[dict[str, Any]] | None,
    extra_params: dict[str, Any],
) -> list[np.ndarray]:
    """Pooled held-out predictions of the RBF-SVM row refitted on each label vector of ``perms``.

    What ``fit_predict`` does with ``SVMClassifier`` (standardise on the training part, a
    class-weighted RBF ``SVC`` with the fold's chosen ``C`` and ``gamma``, the sign of its
    decision function), except that the kernel matrices are computed once per fold and handed to
    ``SVC(kernel="precomputed")``: permuting the labels changes neither the training rows nor
    their scaling, so the kernel is the same for every permutation. The SVM problem is the same;
    only the kernel's rounding differs (numpy's instead of libsvm's), and the tests check that the
    predictions equal ``fit_predict``'s. At 10,400 training agents a fold's refit takes ~2.2
    CPU-s instead of 11.7 (docs/BENCHMARKS.md, "Full presets"); the kernel matrices (~1.1 GB
    there) are held while the task runs.
    """
    from sklearn.metrics.pairwise import rbf_kernel
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    from stylepredict.models.base import as_feature_matrix

    X_arr = as_feature_matrix(X, estimator="SVMClassifier")
    X_ev = as_feature_matrix(X_eval, estimator="SVMClassifier")
    n_eval = X_ev.shape[0]
    preds = [np.empty(n_eval, dtype=object) for _ in perms]
    for i, (train, held) in enumerate(splits):
        params = {**extra_params, **(fixed[i] if fixed else {})}
        model = make_model("svm", **params)
        scaler = StandardScaler().fit(X_arr[train])
        A = scaler.transform(X_arr[train])
        B = scaler.transform(X_ev[held])
        gamma = _svc_gamma(model.gamma, A)
        K_train = rbf_kernel(A, A, gamma=gamma)
        K_held = rbf_kernel(B, A, gamma=gamma)
        for pred, labels in zip(preds, perms, strict=True):
            y_tr = labels[train]
            if np.unique(y_tr).size < 2:  # a permuted fold may lose a class
                pred[held] = y_tr[0]
                continue
            svc = SVC(
                C=model.C,
                kernel="precomputed",
                class_weight="balanced",
                cache_size=model.cache_size,
            ).fit(K_train, y_tr)
            pred[held] = svc.predict(K_held)
    return [p.astype(str) for p in preds]


def _svc_gamma(gamma: float | str, A: np.ndarray) -> float:
    """The RBF width ``SVC(gamma=gamma).fit(A, ...)`` uses (scikit-learn's rule for ``"scale"``,
    ``1 / (F · Var A)`` or 1 where ``Var A`` is 0, and ``"auto"``, ``1 / F``)."""
    if gamma == "scale":
        var = float(A.var())
        return 1.0 / (A.shape[1] * var) if var != 0 else 1.0
    if gamma == "auto":
        return 1.0 / float(A.shape[1])
    return float(gamma)
