"""Table III's detector rows on a hand-built scene: the aggressive vehicle of the example
episode changes lanes at known moments; recall, precision and the chance references by hand."""

from __future__ import annotations

import polars as pl
import pytest

from stylepredict.examples import example_episode
from stylepredict.report.builders import table_iii_detector_rows

RATE_HZ = 10.0
PAD_S = 2.0  # the scoring window pads each reference span by this on both sides


def test_detector_rows_against_hand_computed_references() -> None:
    # lane changes start at 8 and 13 s and take 2 s: centre-to-centre, crossing at 9 and 14 s
    tracks, _ = example_episode(
        duration_s=20.0, vehicles_per_lane=3, lane_change_times_s=(8.0, 13.0), episode_id="e"
    )
    refs = pl.DataFrame(
        {
            "episode_id": ["e", "e"],
            "agent_id": ["aggressive", "aggressive"],
            "style": ["lane_change", "lane_change"],
            "t_ref": [9.0, 14.0],
            "t_start": [8.0, 13.0],
            "t_end": [10.0, 15.0],
        }
    )
    rows = table_iii_detector_rows("hand", tracks, refs, "crossing", styles=("lane_change",))
    assert rows["detector"].to_list()[:2] == ["kinematic", "paper"]
    kin = rows.filter(pl.col("detector") == "kinematic").row(0, named=True)
    assert kin["n_reference"] == 2
    assert kin["recall"] == 1.0 and kin["precision"] == 1.0
    # Wilson 95 % interval of 2 of 2, by hand: centre (1 + z²/4) / (1 + z²/2), half-width
    # z √(z²/16) / (1 + z²/2), so the upper end is 1 and the lower 1 / (1 + z²/2)
    z2 = 1.959963984540054**2
    assert kin["recall_ci_low"] == pytest.approx(1 / (1 + z2 / 2))
    assert kin["recall_ci_high"] == pytest.approx(1.0)
    assert kin["precision_ci_low"] == pytest.approx(1 / (1 + z2 / 2))
    assert kin["median_abs_dt_s"] <= 0.1
    # window [t_start − 2, t_end + 2] = t_ref ± 3 s: 61 frames at 10 Hz, 21 within 1 s
    assert kin["recall_random"] == pytest.approx(21 / 61)
    # mean |k| / 10 over k = −30..30
    assert kin["median_abs_dt_random_s"] == pytest.approx(2 * sum(range(31)) / 61 / RATE_HZ)
    assert kin["recall_centre"] == 1.0 and kin["median_abs_dt_centre_s"] == pytest.approx(0.0)
    paper = rows.filter(pl.col("detector") == "paper").row(0, named=True)
    # the paper's detector fires once per agent and style (the argmax of SLE over the track)
    assert paper["n_detected"] == tracks.select("episode_id", "agent_id").n_unique()
    assert paper["recall_random"] == kin["recall_random"]  # chance depends on the windows only
