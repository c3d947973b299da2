"""The shared chance references against hand-computed values, and their use by both scorers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stylepredict.detection import scoring
from stylepredict.detection.chance import random_frame_expectation, window_centre_error
from stylepredict.evaluation import tde


def test_random_frame_hand_computed() -> None:
    # frames 0..4 at 1 Hz, reference at frame 1: |d| = 1, 0, 1, 2, 3 → mean 7/5, 3 of 5 within 1 s
    mean, within = random_frame_expectation(np.arange(5), 1.0, rate=1.0)
    assert mean == pytest.approx(1.4)
    assert within == pytest.approx(0.6)
    # the same window in frames at 10 Hz is 0.4 s long: every frame is within 1 s
    mean, within = random_frame_expectation(np.arange(5), 1.0, rate=10.0)
    assert mean == pytest.approx(0.14)
    assert within == 1.0
    # seconds with a tighter tolerance: |d| = 0.5, 0, 0.5 → 3 of 3 within 0.5 s, 1 of 3 within 0.2
    assert random_frame_expectation(np.array([0.0, 0.5, 1.0]), 0.5, tol_s=0.2)[1] == pytest.approx(
        1 / 3
    )


def test_window_centre_hand_computed() -> None:
    assert window_centre_error(np.array([2.0, 3.0, 10.0]), 4.0) == pytest.approx(2.0)
    assert window_centre_error(np.arange(20, 41), 25.0, rate=10.0) == pytest.approx(0.5)


def test_bad_window_refused() -> None:
    with pytest.raises(ValueError, match="empty"):
        random_frame_expectation(np.zeros(0), 0.0)
    with pytest.raises(ValueError, match="rate"):
        window_centre_error(np.arange(3), 0.0, rate=0.0)


def test_one_helper_for_both_scorers() -> None:
    assert tde.random_frame_expectation is random_frame_expectation
    assert scoring.random_frame_expectation is random_frame_expectation
    assert scoring.window_centre_error is window_centre_error


@pytest.mark.parametrize(("k", "n"), [(0, 14), (7, 14), (9, 14), (14, 14), (3, 50)])
def test_wilson_interval_matches_scipy(k: int, n: int) -> None:
    from scipy.stats import binomtest

    ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = scoring.wilson_interval(k, n)
    assert lo == pytest.approx(ref.low, abs=1e-9)
    assert hi == pytest.approx(ref.high, abs=1e-9)


def test_wilson_interval_refuses_bad_counts() -> None:
    with pytest.raises(scoring.ConfigError, match="0 ≤ k ≤ n"):
        scoring.wilson_interval(5, 4)
    assert all(math.isnan(v) for v in scoring.wilson_interval(0, 0))


def test_score_cells_show_counts_and_wilson_intervals() -> None:
    from scipy.stats import binomtest

    # 14 references, 10 found; 29 detections of which 9 left out, 10 of the other 20 true
    s = scoring.EventScore(
        style="lane_change",
        n_reference=14,
        n_detected=29,
        recall=10 / 14,
        precision=10 / 20,
        n_precision_excluded=9,
        median_abs_dt=0.4,
        median_abs_dt_matched=0.3,
        mean_signed_dt=0.0,
        n_matched=10,
        recall_random=0.4,
        median_abs_dt_random=1.5,
        recall_centre=0.7,
        median_abs_dt_centre=0.75,
        precision_random=0.2,
    )
    r = binomtest(10, 14).proportion_ci(method="wilson")
    p = binomtest(10, 20).proportion_ci(method="wilson")
    assert scoring.score_cells(s) == (
        f"0.71 (10/14) [{r.low:.2f}, {r.high:.2f}]",
        f"0.50 (10/20) [{p.low:.2f}, {p.high:.2f}]",
    )
    ci = scoring.score_intervals(s)
    assert ci["precision_ci"] == pytest.approx((p.low, p.high))
    empty = scoring.EventScore(**{**s.__dict__, "n_reference": 0, "recall": math.nan})
    assert scoring.score_cells(empty)[0] == "– (0/0)"
