"""Table I's statistics and Tables I–III's layout against direct computations."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.metrics import roc_auc_score

from stylepredict.engine.styles import STYLES
from stylepredict.evaluation.scores import MetricsError
from stylepredict.evaluation.stats import auc, cohens_d, mean_ci
from stylepredict.report.builders import TABLE_III_COLUMNS, table_i, table_iii_rows
from stylepredict.report.paper import PAPER_TABLE_III

values = st.lists(st.integers(-5, 5).map(float), min_size=1, max_size=30)


@settings(max_examples=60, deadline=None)
@given(values, values)
def test_auc_matches_sklearn(pos: list[float], neg: list[float]) -> None:
    y = np.r_[np.ones(len(pos)), np.zeros(len(neg))]
    expected = roc_auc_score(y, np.r_[pos, neg])
    assert auc(np.array(pos), np.array(neg)) == pytest.approx(expected)


def test_auc_by_pair_counting() -> None:
    a, b = np.array([3.0, 1.0, 2.0]), np.array([1.0, 0.0])
    pairs = [(x > y) + 0.5 * (x == y) for x in a for y in b]
    assert auc(a, b) == pytest.approx(sum(pairs) / len(pairs))
    assert math.isnan(auc(a, np.array([])))


def test_cohens_d_hand_computed() -> None:
    a, b = np.array([2.0, 4.0, 6.0]), np.array([1.0, 2.0, 3.0])
    # var(a) = 4, var(b) = 1 (ddof 1), pooled = (2*4 + 2*1) / 4 = 2.5
    assert cohens_d(a, b) == pytest.approx(2.0 / math.sqrt(2.5))
    assert math.isnan(cohens_d(np.array([1.0]), b))
    assert math.isnan(cohens_d(np.ones(3), np.ones(3)))


def _features(rng: np.random.Generator, n: int) -> pl.DataFrame:
    data: dict[str, object] = {"episode_id": ["e"] * n, "agent_id": [str(i) for i in range(n)]}
    for s in STYLES:
        data[f"sle_max_{s}"] = rng.random(n)
    return pl.DataFrame(data)


def test_table_i_measures_each_style_directly() -> None:
    rng = np.random.default_rng(3)
    feats = _features(rng, 40)
    behavior = ["aggressive" if i % 3 == 0 else "conservative" for i in range(40)]
    labels = pl.DataFrame(
        {"episode_id": ["e"] * 40, "agent_id": feats["agent_id"], "behavior": behavior}
    )
    t = table_i(feats, labels)
    assert t.height == 6
    agg = np.array([b == "aggressive" for b in behavior])
    for row in t.iter_rows(named=True):
        col = row["series"]
        x = feats[col].to_numpy()
        assert row["sle_mean_aggressive"] == pytest.approx(x[agg].mean())
        assert row["sle_mean_conservative"] == pytest.approx(x[~agg].mean())
        assert row["auc"] == pytest.approx(roc_auc_score(agg, x))
        assert row["n_aggressive"] == agg.sum()
    assert set(t["style"]) >= set(STYLES)


def test_table_iii_shares_and_paper_columns() -> None:
    summary = pl.DataFrame(
        {
            "style": [*STYLES, "overall"],
            "abbreviation": ["OS", "OT", "SLC", "W", "all"],
            "mean_tde_s": [0.1, 0.2, None, 0.4, 0.2],
            "median_tde_s": [0.1, 0.2, None, 0.4, 0.2],
            "n_scored": [1, 3, 0, 4, 8],
            "n_unscored": [0, 0, 2, 0, 2],
            **{c: [None] * 5 for c in TABLE_III_COLUMNS},
        }
    )
    rows = table_iii_rows("x", summary)
    assert rows["style"].to_list()[-1] == "overall"
    rows = rows.head(4)
    assert rows["share"].to_list()[:2] == pytest.approx([1 / 8, 3 / 8])
    assert rows.filter(pl.col("style") == "sudden_lane_change")["tde_s"][0] is None
    assert rows["paper_argoverse_tde_s"].to_list() == [
        PAPER_TABLE_III["argoverse"][s] for s in STYLES
    ]
    # SPEC §11's Table III row for India (TRAF), typed in independently
    assert rows["paper_traf_tde_s"].to_list() == [0.81, 0.38, 0.19, 0.06]


def test_mean_ci_matches_scipy_percentile_bootstrap() -> None:
    from scipy.stats import bootstrap

    rng = np.random.default_rng(5)
    x = rng.gamma(2.0, 5.0, size=40)  # skewed, like episode returns
    low, high = mean_ci(x, n_resamples=20_000, seed=1)
    ref = bootstrap((x,), np.mean, n_resamples=20_000, method="percentile", rng=2)
    sem = x.std(ddof=1) / math.sqrt(x.size)
    assert low == pytest.approx(ref.confidence_interval.low, abs=0.05 * sem)
    assert high == pytest.approx(ref.confidence_interval.high, abs=0.05 * sem)
    assert low < x.mean() < high
    assert mean_ci(x, seed=3) == mean_ci(x, seed=3)
    assert mean_ci([4.0]) == (4.0, 4.0)
    for bad in ([], [1.0, float("nan")]):
        with pytest.raises(MetricsError):
            mean_ci(bad)
    with pytest.raises(MetricsError):
        mean_ci(x, n_resamples=0)


def test_mean_ci_weighted_is_the_pooled_mean_of_the_resampled_units() -> None:
    # two units, x = (0, 1), weights (1, 3): the resamples (both unit 0, one each, both unit 1)
    # have probabilities 1/4, 1/2, 1/4 and pooled means 0, 3/4, 1; the 40 % and 60 % quantiles
    # fall in the middle one (the unweighted mean there is 1/2)
    assert mean_ci([0.0, 1.0], weights=[1.0, 3.0], level=0.2) == pytest.approx((0.75, 0.75))
    assert mean_ci([0.0, 1.0], level=0.2) == pytest.approx((0.5, 0.5))
    for bad in ([1.0], [1.0, 0.0], [1.0, float("inf")]):
        with pytest.raises(MetricsError, match="weights"):
            mean_ci([0.0, 1.0], weights=bad)


def test_mean_ci_weighted_matches_scipy_cluster_bootstrap() -> None:
    """Episodes as units, each with its maneuvers' mean and count: scipy's paired bootstrap of
    (sum, count) per episode with the statistic Σ sum / Σ count is the same interval."""
    from scipy.stats import bootstrap

    rng = np.random.default_rng(7)
    counts = rng.integers(1, 30, size=25).astype(float)
    means = rng.normal(0.3, 1.0, size=25) + 2.0 / counts  # small episodes lean high
    low, high = mean_ci(means, n_resamples=20_000, seed=4, weights=counts)
    ref = bootstrap(
        (means * counts, counts),
        lambda s, n, axis=-1: s.sum(axis=axis) / n.sum(axis=axis),
        paired=True,
        n_resamples=20_000,
        method="percentile",
        rng=3,
    )
    pooled = (means * counts).sum() / counts.sum()
    width = ref.confidence_interval.high - ref.confidence_interval.low
    assert low == pytest.approx(ref.confidence_interval.low, abs=0.03 * width)
    assert high == pytest.approx(ref.confidence_interval.high, abs=0.03 * width)
    assert low < pooled < high
