"""Detecting groups of whole episodes on an executor gives the events of the whole table."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import polars as pl
import pytest
from polars.testing import assert_frame_equal

from detect.scenes import lane_change_scene
from stylepredict.detection import DETECTORS, detect, detect_on


def _episodes() -> pl.DataFrame:
    parts = []
    for k, (angle, t0) in enumerate([(0.0, 3.0), (1.1, 4.5), (2.5, 5.5), (-0.7, 4.0)]):
        tracks, _ = lane_change_scene(t0=t0, angle=angle, shift=(100.0 * k, -40.0 * k))
        parts.append(tracks.with_columns(pl.lit(f"e{k}").alias("episode_id")))
    return pl.concat(parts)


@pytest.mark.parametrize("detector", DETECTORS)
def test_detect_on_an_executor_equals_detect(detector: str) -> None:
    tracks = _episodes()
    whole = detect(tracks, detector=detector)
    assert whole.filter(pl.col("style") == "lane_change").height >= (
        0 if detector == "paper" else 4
    )  # something to compare: one lane change per episode
    with ThreadPoolExecutor(2) as pool:
        spread = detect_on(pool, tracks, detector, chunks=3)
    # the same groups in this process: the same events to the bit (the tables rely on it)
    assert_frame_equal(detect_on(None, tracks, detector, chunks=3), spread, check_exact=True)
    # and the events of the whole table, up to rounding
    assert_frame_equal(spread, whole, check_exact=False, rel_tol=1e-9, abs_tol=1e-9)


def test_detect_on_refuses_a_row_without_an_episode() -> None:
    # the groups are built from the episode ids, so a null one would fall out of every group
    # and its rows be lost without a word
    from stylepredict.errors import TracksError

    tracks = _episodes()
    bad = tracks.with_columns(
        pl.when(pl.int_range(pl.len()) == 7).then(None).otherwise("episode_id").alias("episode_id")
    )
    with pytest.raises(TracksError, match=r"field 'episode_id': .*no episode_id \(1 such"):
        detect_on(None, bad, "kinematic", chunks=2)
