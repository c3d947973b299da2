"""Metrics against hand-computed cases, scikit-learn's own functions and direct formulas."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn import metrics as skm

from stylepredict.evaluation.annotations import (
    AnnotationError,
    annotation_distribution,
    expected_annotation_time,
    read_annotations,
    validate_annotations,
)
from stylepredict.evaluation.scores import (
    MetricsError,
    classification_scores,
    robustness_curve,
    weighted_accuracy,
)
from stylepredict.evaluation.tde import tde_per_maneuver, tde_summary, time_deviation_error

labels_strategy = st.lists(st.sampled_from(["aggressive", "conservative"]), min_size=2, max_size=60)


@pytest.mark.filterwarnings("ignore::UserWarning")
@settings(max_examples=60, deadline=None)
@given(labels_strategy, st.integers(0, 2**31 - 1))
def test_scores_match_sklearn(y_true: list[str], seed: int) -> None:
    rng = np.random.default_rng(seed)
    y_pred = rng.choice(["aggressive", "conservative"], size=len(y_true))
    s = classification_scores(y_true, y_pred, labels=["aggressive", "conservative"])
    assert s.weighted_accuracy == pytest.approx(skm.balanced_accuracy_score(y_true, y_pred))
    assert s.accuracy == pytest.approx(skm.accuracy_score(y_true, y_pred))
    f1 = skm.f1_score(
        y_true, y_pred, average="macro", labels=["aggressive", "conservative"], zero_division=0
    )
    assert s.macro_f1 == pytest.approx(f1)
    ref = skm.confusion_matrix(y_true, y_pred, labels=["aggressive", "conservative"])
    np.testing.assert_array_equal(s.confusion, ref)


def test_weighted_accuracy_hand_case() -> None:
    # recall(a) = 2/3, recall(c) = 1/1 -> (2/3 + 1) / 2 = 5/6; plain accuracy 3/4
    y_true = ["a", "a", "a", "c"]
    y_pred = ["a", "a", "c", "c"]
    assert weighted_accuracy(y_true, y_pred) == pytest.approx(5 / 6)
    assert classification_scores(y_true, y_pred).accuracy == pytest.approx(0.75)


def test_majority_baseline_scores_half_on_imbalanced_labels() -> None:
    y = ["conservative"] * 73 + ["aggressive"] * 27
    s = classification_scores(y, ["conservative"] * 100)
    assert s.weighted_accuracy == pytest.approx(0.5)
    assert s.accuracy == pytest.approx(0.73)
    assert s.majority_class == "conservative"
    assert s.majority_weighted_accuracy == pytest.approx(0.5)
    assert s.majority_accuracy == pytest.approx(0.73)


def test_scores_reject_bad_input() -> None:
    with pytest.raises(MetricsError):
        classification_scores([], [])
    with pytest.raises(MetricsError):
        classification_scores(["a", "b"], ["a"])


def _expected_by_loop(intervals: list[tuple[int, int]]) -> float:
    counts: dict[int, int] = {}
    for s, e in intervals:
        for t in range(s, e + 1):
            counts[t] = counts.get(t, 0) + 1
    total = sum(counts.values())
    return sum(t * c for t, c in counts.items()) / total


def test_expected_time_hand_cases() -> None:
    # c_t = 2,2,2,1,1,1 on frames 0..5: Σ t c_t = 18, Σ c_t = 9 -> E[T] = 2 (the paper's
    # unnormalised line 10 would give 18, outside the annotated span)
    assert expected_annotation_time([(0, 2), (0, 5)]) == pytest.approx(2.0)
    assert expected_annotation_time([(0, 4), (2, 6)]) == pytest.approx(3.0)
    assert expected_annotation_time([(7, 7)]) == pytest.approx(7.0)
    frames, prob = annotation_distribution([(0, 2), (0, 5)])
    np.testing.assert_allclose(prob, np.array([2, 2, 2, 1, 1, 1]) / 9)
    assert frames.tolist() == list(range(6))


interval = st.tuples(st.integers(0, 500), st.integers(0, 60)).map(lambda p: (p[0], p[0] + p[1]))


@settings(max_examples=100, deadline=None)
@given(st.lists(interval, min_size=1, max_size=8))
def test_expected_time_normalised_inside_span(intervals: list[tuple[int, int]]) -> None:
    value = expected_annotation_time(intervals)
    assert min(s for s, _ in intervals) <= value <= max(e for _, e in intervals)
    assert value == pytest.approx(_expected_by_loop(intervals))
    assert annotation_distribution(intervals)[1].sum() == pytest.approx(1.0)


def test_expected_time_rejects_bad_intervals() -> None:
    with pytest.raises(MetricsError):
        expected_annotation_time([])
    with pytest.raises(MetricsError):
        expected_annotation_time([(5, 3)])


def _series(n: int, peaks: dict[int, float], style: str = "sudden_lane_change") -> pl.DataFrame:
    sle = np.zeros(n)
    for f, v in peaks.items():
        sle[f] = v
    return pl.DataFrame(
        {
            "episode_id": ["e"] * n,
            "agent_id": ["a"] * n,
            "frame": np.arange(n, dtype=np.int32),
            "t": np.arange(n) / 10.0,
            f"sle_{style}": sle,
        }
    )


def _ann(rows: list[tuple[str, str, int, int]]) -> pl.DataFrame:
    return validate_annotations(
        pl.DataFrame(
            {
                "annotator": [r[0] for r in rows],
                "episode_id": ["e"] * len(rows),
                "agent_id": ["a"] * len(rows),
                "style": [r[1] for r in rows],
                "start_frame": [r[2] for r in rows],
                "end_frame": [r[3] for r in rows],
            }
        )
    )


def test_tde_zero_when_prediction_equals_expected_time() -> None:
    ann = _ann([("x", "SLC", 40, 60), ("y", "SLC", 45, 55)])  # symmetric about 50
    assert expected_annotation_time([(40, 60), (45, 55)]) == pytest.approx(50.0)
    per = tde_per_maneuver(_series(200, {50: 1.0}), ann, rate=10.0)
    assert per.height == 1
    assert per["scored"][0]
    assert per["tde_s"][0] == pytest.approx(0.0)
    assert time_deviation_error(50, 50.0, 10.0) == 0.0


def test_each_maneuver_scored_in_its_own_window() -> None:
    # two lane changes; the second peak is larger, yet the first maneuver is scored against the
    # first peak: windows are the reference spans padded by 2 s (20 frames)
    ann = _ann([("x", "sudden_lane_change", 20, 30), ("x", "sudden_lane_change", 120, 130)])
    per = tde_per_maneuver(_series(200, {27: 1.0, 124: 5.0}), ann, rate=10.0).sort("start_frame")
    assert per.height == 2
    assert per["t_sle_frame"].to_list() == [27, 124]
    np.testing.assert_allclose(per["tde_s"].to_numpy(), [abs(27 - 25) / 10, abs(124 - 125) / 10])


def test_maneuver_without_frames_is_unscored_not_zero() -> None:
    ann = _ann([("x", "OS", 500, 520), ("x", "OS", 10, 20)])
    per = tde_per_maneuver(_series(100, {15: 1.0}, style="overspeeding"), ann, rate=10.0)
    unscored = per.filter(~pl.col("scored"))
    assert unscored.height == 1 and unscored["tde_s"][0] is None
    summary = tde_summary(per)
    os_row = summary.filter(pl.col("abbreviation") == "OS").row(0, named=True)
    assert os_row["n_scored"] == 1 and os_row["n_unscored"] == 1
    assert os_row["mean_tde_s"] == pytest.approx(0.0)
    ot_row = summary.filter(pl.col("abbreviation") == "OT").row(0, named=True)
    assert ot_row["mean_tde_s"] is None


def test_read_annotations_csv_and_errors(tmp_path: Path) -> None:
    good = tmp_path / "a.csv"
    good.write_text("annotator,episode_id,agent_id,style,start_frame,end_frame\nann1,e,7,OT,3,9\n")
    df = read_annotations(good)
    assert df.row(0, named=True) == {
        "annotator": "ann1",
        "episode_id": "e",
        "agent_id": "7",
        "style": "overtaking",
        "start_frame": 3,
        "end_frame": 9,
        "event_frame": None,
    }
    # ids as written, as the tracks' are: a padded id stays padded
    padded = tmp_path / "p.csv"
    padded.write_text(
        "annotator,episode_id,agent_id,style,start_frame,end_frame\na,01,007,OT,3,9\n"
    )
    assert read_annotations(padded).select("episode_id", "agent_id").row(0) == ("01", "007")
    bad = tmp_path / "b.csv"
    bad.write_text(
        "annotator,episode_id,agent_id,style,start_frame,end_frame\nx,e,7,OT,3,9\n"
        "x,e,7,drifting,3,9\n"
    )
    with pytest.raises(AnnotationError, match=r"row 1: field 'style'"):
        read_annotations(bad)
    backwards = tmp_path / "c.parquet"
    pl.DataFrame(
        {
            "episode_id": ["e"],
            "agent_id": ["1"],
            "style": ["W"],
            "start_frame": [9],
            "end_frame": [3],
        }
    ).write_parquet(backwards)
    with pytest.raises(AnnotationError, match=r"row 0: field 'end_frame'"):
        read_annotations(backwards)


def test_robustness_curve_orders_levels_and_checks_names() -> None:
    curve = robustness_curve(lambda e: {"wa": 1.0 - e}, levels=[0.1, 0.0, 0.01])
    assert curve.table["noise_level"].to_list() == [0.0, 0.01, 0.1]
    np.testing.assert_allclose(curve.table["wa"].to_numpy(), [1.0, 0.99, 0.9])
    with pytest.raises(MetricsError):
        robustness_curve(lambda e: {"a": 1.0} if e == 0 else {"b": 1.0}, levels=[0.0, 1.0])
