"""The flow frame's and the overtaking detector's sorts against numpy's own (median, lexsort)."""

from __future__ import annotations

import numpy as np
import pytest

from stylepredict.detection._flow_kernels import group_medians
from stylepredict.detection.overtaking import _pair_order


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_group_medians_equal_numpys_median_of_each_group(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 300
    group = rng.integers(0, n - 20, size=5_000)  # the last 20 groups stay empty
    values = rng.uniform(-0.35, 0.35, size=group.size)
    values[rng.random(group.size) < 0.3] = 0.0  # ties, as straight-driving neighbours give
    values[:50] = values[50:100]  # and exact repeats across groups
    med = group_medians(group, values, n)
    for g in range(n):
        own = values[group == g]
        # numpy's median is the mean of the two middle values: exact in both (a power of 2)
        assert med[g] == (np.median(own) if own.size else 0.0), g
    counts = np.bincount(group, minlength=n)
    assert ((counts % 2 == 0) & (counts > 0)).any()  # even counts were covered


def test_group_medians_of_one_value_and_of_none() -> None:
    assert group_medians(np.array([2, 2, 0]), np.array([0.5, -0.5, 0.25]), 4).tolist() == [
        0.25,
        0.0,
        0.0,
        0.0,
    ]


def test_group_medians_of_no_values_are_zero() -> None:
    assert group_medians(np.zeros(0, dtype=np.int64), np.zeros(0), 3).tolist() == [0.0, 0.0, 0.0]
    assert group_medians(np.zeros(0, dtype=np.int64), np.zeros(0), 0).size == 0


@pytest.mark.parametrize("bad", [-1, 3])
def test_group_medians_rejects_a_group_outside_the_range(bad: int) -> None:
    # unchecked, -1 wraps to the last group and 3 writes past the end of the counts
    with pytest.raises(ValueError, match="outside"):
        group_medians(np.array([0, bad]), np.array([1.0, 2.0]), 3)


@pytest.mark.parametrize("n_rows", [500, 1 << 30])  # a packed key, and the lexsort fallback
def test_pair_order_is_the_three_key_lexsort(n_rows: int) -> None:
    rng = np.random.default_rng(3)
    size = 20_000
    pair_i = rng.integers(0, 500, size)  # with repeated (pair, frame) keys: ties keep their order
    pair_j = rng.integers(0, 500, size)
    frame = rng.integers(7, 40, size)
    expected = np.lexsort((frame, pair_j, pair_i))
    assert np.array_equal(_pair_order(pair_i, pair_j, frame, n_rows), expected)
