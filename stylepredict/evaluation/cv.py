"""The cross-validation protocol: which splitter runs, and never a silent loss of grouping.

Agents of one episode share traffic, so an episode must never feed both sides of a split.
``outer_splits`` picks, in this order:

1. ``StratifiedGroupKFold`` by episode with k = min(n_splits, smallest class count) folds,
   when there are at least k episodes;
2. **leave-one-episode-out** when there are fewer episodes than k but at least two;
3. an error naming the counts when the labelled agents lie in one episode.

Ungrouped ``StratifiedKFold`` runs only when the caller asks for it (``grouped=False``), and
the description says so. Every training fold must hold both classes, otherwise the error names
the episode(s) left without one.
"""

from __future__ import annotations

import numpy as np

from stylepredict.evaluation.scores import MetricsError

Split = tuple[np.ndarray, np.ndarray]


class SplitError(MetricsError):
    """The labelled agents cannot be split as the protocol requires (too few of something)."""


def outer_splits(
    y: np.ndarray,
    groups: np.ndarray,
    n_splits: int,
    seed: int,
    grouped: bool = True,
) -> tuple[list[Split], str]:
    """The outer splits of the protocol (see the module docstring) and a one-line description.

    Args:
        y: class per agent.
        groups: episode per agent.
        n_splits: folds asked for (reduced to the smallest class count).
        seed: shuffling seed of the k-fold splitters.
        grouped: keep each episode on one side of every split (default); False runs
            ungrouped stratified folds and says so.

    Returns:
        (list of (train rows, test rows), description such as "5-fold stratified, grouped
        by episode" or "leave-one-episode-out (3 episodes < 5 folds)").

    Raises:
        SplitError: a class with fewer than 2 agents, all agents in one episode, or a
            training fold without one of the classes.
    """
    from sklearn.model_selection import LeaveOneGroupOut, StratifiedGroupKFold, StratifiedKFold

    y = np.asarray(y)
    groups = np.asarray(groups)
    classes, counts = np.unique(y, return_counts=True)
    if classes.size < 2 or counts.min() < 2:
        raise SplitError(
            "each behaviour needs at least 2 labelled agents for cross-validation, got "
            + ", ".join(f"{c}: {n}" for c, n in zip(classes.tolist(), counts.tolist(), strict=True))
        )
    k = int(min(n_splits, counts.min()))
    if k < 2:
        raise SplitError(f"cross-validation needs at least 2 folds, got {n_splits}")
    n_groups = int(np.unique(groups).size)
    zeros = np.zeros(y.size)
    if not grouped:
        splitter = StratifiedKFold(n_splits=k, shuffle=True, random_state=seed)
        splits = list(splitter.split(zeros, y))
        description = f"{k}-fold stratified, ungrouped (as asked: an episode may feed both sides)"
    elif n_groups >= k:
        sgk = StratifiedGroupKFold(n_splits=k, shuffle=True, random_state=seed)
        splits = list(sgk.split(zeros, y, groups))
        description = f"{k}-fold stratified, grouped by episode"
    elif n_groups >= 2:
        splits = list(LeaveOneGroupOut().split(zeros, y, groups))
        description = f"leave-one-episode-out ({n_groups} episodes < {k} folds)"
    else:
        raise SplitError(
            f"{y.size} labelled agents lie in {n_groups} episode: grouped cross-validation needs "
            "at least 2 episodes (give more episodes, a test set, or ask for ungrouped folds)"
        )
    for train, _ in splits:
        if np.unique(y[train]).size < classes.size:
            held = sorted(set(groups.tolist()) - set(groups[train].tolist()))
            raise SplitError(
                f"holding out episode(s) {held[:3]} leaves a training fold without one of the "
                f"classes {classes.tolist()}; give more episodes with both classes"
            )
    return splits, description
