"""Uncertainty of a score: episode bootstrap, paired comparison, label permutation, effect sizes.

- ``bootstrap_ci``: the percentile interval of weighted (balanced) accuracy when whole
  episodes are resampled with replacement (agents of one episode are not independent).
- ``paired_bootstrap``: the difference of two predictions' weighted accuracies on the same
  resampled episodes, with its interval, and the two-sided p-value of a paired
  randomization test (``paired_swap_p``: which prediction is which swapped within each
  episode, exact over all 2ⁿ swaps up to ``EXACT_SWAP_EPISODES`` episodes); both undefined
  (NaN) with fewer than ``MIN_PAIRED_EPISODES`` episodes or when every resample gives the
  same non-zero difference (``paired_judgeable``).
- ``mean_ci``: the percentile interval of a mean when its values (e.g. one per evaluation
  episode) are resampled with replacement; with ``weights`` (e.g. the maneuvers each episode's
  value averages) the mean of each resample is weighted, so resampling episodes gives the
  interval of a mean over the maneuvers they hold (a cluster bootstrap).
- ``permutation_test``: refits the whole procedure on permuted labels; p = (1 + #null scores
  ≥ observed) / (1 + R), so R permutations resolve p down to 1 / (1 + R). Labels are permuted
  across all agents by default (the honest noise floor), or within each episode.
- ``cohens_d`` and ``auc``: the separation of two groups of values (Table I).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, Literal

import numpy as np

from stylepredict.evaluation.scores import MetricsError

DEFAULT_BOOTSTRAP = 1000  # resamples of the episode bootstrap
DEFAULT_PERMUTATIONS = 200  # label permutations (p resolution 1/201 ≈ 0.005)
DEFAULT_LEVEL = 0.95  # coverage of the intervals
#: Fewest episodes for a paired bootstrap to judge anything. With 2 there are 3 distinct
#: resamples (AA, AB, BB): the 95 % interval is the smallest and largest of three values, and
#: p falls to its 1/R floor whenever both episodes lean one way, where the exact sign test of
#: two agreeing episodes gives p = 0.5. (A Student t interval likewise needs n ≥ 2 with spread.)
MIN_PAIRED_EPISODES = 3
#: Up to this many episodes the paired p enumerates every swap (2ⁿ ≤ 4096 patterns); beyond,
#: it draws ``n_resamples`` random ones.
EXACT_SWAP_EPISODES = 12
PermutationScheme = Literal["all", "within-episode"]


def _counts(
    y_true: np.ndarray, y_pred: np.ndarray, groups: np.ndarray, labels: Sequence[Any]
) -> tuple[np.ndarray, np.ndarray]:
    """Per episode and class: (agents of that true class, of them predicted right)."""
    t = np.asarray(y_true)
    p = np.asarray(y_pred)
    g = np.asarray(groups)
    if not (t.shape == p.shape == g.shape) or t.ndim != 1:
        raise MetricsError(
            f"y_true, y_pred, groups must be 1-D of one length: {t.shape}, {p.shape}, {g.shape}"
        )
    if t.size == 0:
        raise MetricsError("no samples to score")
    _, gi = np.unique(g, return_inverse=True)
    n_groups = int(gi.max()) + 1
    support = np.zeros((n_groups, len(labels)))
    correct = np.zeros((n_groups, len(labels)))
    for c, label in enumerate(labels):
        is_c = t == label
        support[:, c] = np.bincount(gi[is_c], minlength=n_groups)
        correct[:, c] = np.bincount(gi[is_c & (p == label)], minlength=n_groups)
    return support, correct


def _balanced(support: np.ndarray, correct: np.ndarray) -> np.ndarray:
    """Balanced accuracy per row of summed (support, correct) counts (classes present only)."""
    present = support > 0
    recall = np.divide(correct, support, out=np.zeros_like(correct), where=present)
    balanced: np.ndarray = (recall * present).sum(axis=-1) / np.maximum(present.sum(axis=-1), 1)
    return balanced


def _resample_weights(n_groups: int, n_resamples: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n_groups, size=(n_resamples, n_groups))
    weights = np.zeros((n_resamples, n_groups))
    np.add.at(weights, (np.repeat(np.arange(n_resamples), n_groups), idx.ravel()), 1.0)
    return weights


def bootstrap_ci(
    y_true: Sequence[Any] | np.ndarray,
    y_pred: Sequence[Any] | np.ndarray,
    groups: Sequence[Any] | np.ndarray,
    labels: Sequence[Any] | None = None,
    n_resamples: int = DEFAULT_BOOTSTRAP,
    level: float = DEFAULT_LEVEL,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile interval of weighted accuracy over episode resamples.

    Args:
        y_true: true classes.
        y_pred: predicted classes (e.g. pooled out-of-fold predictions).
        groups: episode per agent (the resampling unit).
        labels: class order (default: the classes of ``y_true``).
        n_resamples: bootstrap resamples.
        level: coverage (0.95: the 2.5 and 97.5 percentiles).
        seed: resampling seed.

    Returns:
        (low, high).

    Raises:
        MetricsError: empty or mismatched inputs, or fewer than 1 resample.
    """
    if n_resamples < 1 or not 0 < level < 1:
        raise MetricsError(f"need n_resamples >= 1 and 0 < level < 1, got {n_resamples}, {level}")
    order = list(labels) if labels is not None else list(np.unique(np.asarray(y_true)))
    support, correct = _counts(np.asarray(y_true), np.asarray(y_pred), np.asarray(groups), order)
    w = _resample_weights(support.shape[0], n_resamples, seed)
    scores = _balanced(w @ support, w @ correct)
    alpha = (1.0 - level) / 2.0
    low, high = np.quantile(scores, [alpha, 1.0 - alpha])
    return float(low), float(high)


def mean_ci(
    values: Sequence[float] | np.ndarray,
    n_resamples: int = DEFAULT_BOOTSTRAP,
    level: float = DEFAULT_LEVEL,
    seed: int = 0,
    weights: Sequence[float] | np.ndarray | None = None,
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` (each value one resampling unit).

    Args:
        values: one value per unit (e.g. an episode's return), finite.
        n_resamples: bootstrap resamples.
        level: coverage (0.95: the 2.5 and 97.5 percentiles).
        seed: resampling seed.
        weights: one positive weight per unit, or None (every unit alike). Each resample's
            statistic is then Σ k_i w_i x_i / Σ k_i w_i (k_i: the times unit i was drawn): with
            x_i an episode's mean over its w_i maneuvers, the pooled mean over the resampled
            episodes' maneuvers.

    Returns:
        (low, high); both equal the value when there is one.

    Raises:
        MetricsError: no values, a non-finite value, bad ``n_resamples`` / ``level``, or
            weights that are not one positive finite number per value.
    """
    if n_resamples < 1 or not 0 < level < 1:
        raise MetricsError(f"need n_resamples >= 1 and 0 < level < 1, got {n_resamples}, {level}")
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size == 0:
        raise MetricsError("no values to bootstrap")
    if not np.isfinite(x).all():
        raise MetricsError("values to bootstrap must be finite")
    w = _resample_weights(x.size, n_resamples, seed)
    if weights is None:
        means = (w @ x) / x.size
    else:
        u = np.asarray(weights, dtype=np.float64).ravel()
        if u.shape != x.shape or not (np.isfinite(u).all() and (u > 0).all()):
            raise MetricsError("weights must be one positive finite number per value")
        means = (w @ (u * x)) / (w @ u)
    alpha = (1.0 - level) / 2.0
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    return float(low), float(high)


def paired_bootstrap(
    y_true: Sequence[Any] | np.ndarray,
    pred_a: Sequence[Any] | np.ndarray,
    pred_b: Sequence[Any] | np.ndarray,
    groups: Sequence[Any] | np.ndarray,
    labels: Sequence[Any] | None = None,
    n_resamples: int = DEFAULT_BOOTSTRAP,
    level: float = DEFAULT_LEVEL,
    seed: int = 0,
) -> dict[str, Any]:
    """Weighted accuracy of ``pred_a`` minus that of ``pred_b`` on the same episode resamples.

    Returns:
        ``diff`` (on the full data), ``ci_low``, ``ci_high`` (the episode bootstrap's
        percentile interval), ``p_value`` (two-sided, ``paired_swap_p``: no smaller than
        2 / 2ⁿ for n episodes, so 0.25 with 3 and 0.125 with 4; a bootstrap p fell to its
        1 / R floor whenever the few episodes leaned one way), ``n_episodes`` and
        ``not_judged`` (None, or why not). The interval and p are NaN (too few to judge,
        ``paired_judgeable``) with fewer than
        ``MIN_PAIRED_EPISODES`` episodes, or when every resample gives the same non-zero
        difference: the bootstrap then saw no spread between episodes, its interval has zero
        width and its p is only the 1 / R floor.

    Raises:
        MetricsError: empty or mismatched inputs.
    """
    order = list(labels) if labels is not None else list(np.unique(np.asarray(y_true)))
    t, g = np.asarray(y_true), np.asarray(groups)
    sa, ca = _counts(t, np.asarray(pred_a), g, order)
    _, cb = _counts(t, np.asarray(pred_b), g, order)
    diff = float(_balanced(sa.sum(0), ca.sum(0)) - _balanced(sa.sum(0), cb.sum(0)))
    w = _resample_weights(sa.shape[0], n_resamples, seed)
    s = w @ sa
    d = _balanced(s, w @ ca) - _balanced(s, w @ cb)
    alpha = (1.0 - level) / 2.0
    n_episodes = int(sa.shape[0])
    why_not = paired_judgeable(n_episodes, d)
    out: dict[str, Any] = {"diff": diff, "n_episodes": n_episodes, "not_judged": why_not}
    if why_not is not None:
        return {**out, "ci_low": math.nan, "ci_high": math.nan, "p_value": math.nan}
    low, high = np.quantile(d, [alpha, 1.0 - alpha])
    p = paired_swap_p(sa, ca, cb, n_resamples=n_resamples, seed=seed)
    return {**out, "ci_low": float(low), "ci_high": float(high), "p_value": p}


def paired_swap_p(
    support: np.ndarray,
    correct_a: np.ndarray,
    correct_b: np.ndarray,
    n_resamples: int = DEFAULT_BOOTSTRAP,
    seed: int = 0,
) -> float:
    """Two-sided p of a paired randomization test of two predictions' weighted accuracies.

    Under the null hypothesis the two predictions are exchangeable within each episode, so
    each episode's correct counts may be swapped between them. p is the share of swap
    patterns whose |difference| (pooled over episodes, as the observed one) reaches the
    observed |difference|: over all 2ⁿ patterns for n ≤ ``EXACT_SWAP_EPISODES`` episodes
    (exact; the pattern that swaps nothing and the one that swaps all count, so p ≥ 2 / 2ⁿ),
    else (1 + hits) / (1 + ``n_resamples``) over random patterns.

    Args:
        support: per episode and class, the agents of that true class.
        correct_a: per episode and class, those ``a`` predicted right.
        correct_b: the same for ``b``.
        n_resamples: random patterns beyond ``EXACT_SWAP_EPISODES`` episodes.
        seed: their seed.
    """
    n = support.shape[0]
    if n <= EXACT_SWAP_EPISODES:
        swap = ((np.arange(2**n)[:, None] >> np.arange(n)) & 1).astype(float)
    else:
        rng = np.random.default_rng([seed, 1])
        swap = rng.integers(0, 2, size=(n_resamples, n)).astype(float)
    keep = 1.0 - swap
    total = np.broadcast_to(support.sum(0), (swap.shape[0], support.shape[1]))
    d = _balanced(total, keep @ correct_a + swap @ correct_b) - _balanced(
        total, keep @ correct_b + swap @ correct_a
    )
    observed = abs(
        float(_balanced(support.sum(0), correct_a.sum(0)))
        - float(_balanced(support.sum(0), correct_b.sum(0)))
    )
    hits = int((np.abs(d) >= observed - 1e-12).sum())
    if n <= EXACT_SWAP_EPISODES:
        return hits / int(swap.shape[0])
    return (1 + hits) / (1 + int(swap.shape[0]))


def paired_judgeable(n_episodes: int, resampled: np.ndarray) -> str | None:
    """Why a paired bootstrap cannot judge a difference, or None when it can.

    Args:
        n_episodes: the resampling units (episodes).
        resampled: the difference on every resample.

    Returns:
        ``"N episode(s), fewer than 3"``, ``"the same non-zero difference on every resample"``
        (no spread between episodes to judge it by), or None. Two predictions that agree on
        every episode (a difference of 0 on every resample) are judged: interval [0, 0], p 1.
    """
    if n_episodes < MIN_PAIRED_EPISODES:
        return f"{n_episodes} episode(s), fewer than {MIN_PAIRED_EPISODES}"
    if resampled.size == 0:
        return "no resamples"
    if float(np.ptp(resampled)) == 0.0 and float(resampled[0]) != 0.0:
        return "the same non-zero difference on every resample"
    return None


def permute_labels(
    y: np.ndarray,
    rng: np.random.Generator,
    groups: np.ndarray | None = None,
    scheme: PermutationScheme = "all",
) -> np.ndarray:
    """One permutation of ``y``: across all agents, or within each episode.

    Raises:
        MetricsError: an unknown scheme, or ``within-episode`` without groups.
    """
    if scheme == "all":
        return rng.permutation(y)
    if scheme != "within-episode" or groups is None:
        raise MetricsError(
            f"permutation scheme must be 'all' or 'within-episode' (with groups), got {scheme!r}"
        )
    out = np.array(y, copy=True)
    for g in np.unique(groups):
        rows = np.flatnonzero(groups == g)
        out[rows] = y[rng.permutation(rows)]
    return out


def permutation_test(
    score: Callable[[np.ndarray], float],
    y: np.ndarray,
    n_permutations: int = DEFAULT_PERMUTATIONS,
    seed: int = 0,
    groups: np.ndarray | None = None,
    scheme: PermutationScheme = "all",
    observed: float | None = None,
    score_all: Callable[[list[np.ndarray]], Sequence[float]] | None = None,
) -> dict[str, Any]:
    """Label-permutation p-value of a whole procedure.

    Args:
        score: labels → score of the procedure refitted on them (higher is better).
        y: the true labels.
        n_permutations: permutations R.
        seed: permutation seed.
        groups: episode per agent (for ``within-episode``).
        scheme: ``"all"`` (default) or ``"within-episode"``.
        observed: the score on the true labels, when already known (else ``score(y)``).
        score_all: scores of a list of permuted label vectors, in their order (e.g. spread
            over worker processes); default ``[score(p) for p in perms]``. The permutations
            are drawn first, in the same order either way, so the p-value is the same.

    Returns:
        ``score, p_value, n_permutations, scheme, null_mean``.

    Raises:
        MetricsError: R < 1 or a bad scheme.
    """
    y = np.asarray(y)
    perms = draw_permutations(y, n_permutations, seed, groups, scheme)
    true_score = float(score(y)) if observed is None else float(observed)
    null = score_all(perms) if score_all is not None else [score(p) for p in perms]
    return permutation_result(true_score, null, scheme)


def draw_permutations(
    y: np.ndarray,
    n_permutations: int,
    seed: int = 0,
    groups: np.ndarray | None = None,
    scheme: PermutationScheme = "all",
) -> list[np.ndarray]:
    """The label vectors ``permutation_test`` scores, in its order (for callers that score
    them elsewhere and finish with ``permutation_result``).

    Raises:
        MetricsError: R < 1 or a bad scheme.
    """
    if n_permutations < 1:
        raise MetricsError(f"n_permutations must be >= 1, got {n_permutations}")
    rng = np.random.default_rng(seed)
    return [permute_labels(np.asarray(y), rng, groups, scheme) for _ in range(n_permutations)]


def permutation_result(
    observed: float, null: Sequence[float], scheme: PermutationScheme = "all"
) -> dict[str, Any]:
    """``permutation_test``'s result from the observed score and the permuted ones:
    p = (1 + #(null ≥ observed)) / (1 + R)."""
    values = np.asarray(null, dtype=float)
    p = (1.0 + float((values >= observed - 1e-12).sum())) / (1.0 + values.size)
    return {
        "score": float(observed),
        "p_value": p,
        "n_permutations": int(values.size),
        "scheme": scheme,
        "null_mean": float(values.mean()),
    }


def cohens_d(a: np.ndarray, b: np.ndarray) -> float:
    """Cohen's d of ``a`` against ``b``: (mean a − mean b) / pooled standard deviation.

    Returns:
        d, or NaN when either group has fewer than 2 values or the pooled deviation is 0.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.size < 2 or b.size < 2:
        return math.nan
    pooled = ((a.size - 1) * a.var(ddof=1) + (b.size - 1) * b.var(ddof=1)) / (a.size + b.size - 2)
    if not pooled > 0:
        return math.nan
    return float((a.mean() - b.mean()) / math.sqrt(pooled))


def auc(positive: np.ndarray, negative: np.ndarray) -> float:
    """P(X_pos > X_neg) + ½ P(X_pos = X_neg), from ranks (the Mann–Whitney U / (n_p n_n)).

    Returns:
        The AUC, or NaN when a group is empty.
    """
    from scipy.stats import rankdata

    p = np.asarray(positive, dtype=np.float64)
    n = np.asarray(negative, dtype=np.float64)
    if p.size == 0 or n.size == 0:
        return math.nan
    ranks = rankdata(np.concatenate([p, n]))
    u = ranks[: p.size].sum() - p.size * (p.size + 1) / 2.0
    return float(u / (p.size * n.size))
