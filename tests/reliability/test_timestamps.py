"""Timestamp faults in checksum-less logs: bit flips and swaps of header stamps and of the
log times the container keeps (every copy: record, index, chunk bounds), in ROS 1 bags,
ROS 2 sqlite3 bags and MCAP without CRCs. Each ends in a one-line error or a warned, counted
drop; none in tracks whose samples moved in time or changed value.

The judge compares every sample with an ingest of the undamaged log on the absolute time
grid; the control shows that it does see a shifted, reordered or thinned track.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import polars as pl
import pytest

from reliability import faults
from stylepredict.ingest import ingest_file

#: Timestamp faults per format in the default run (header/log × flip/swap, in turn).
RUNS = 16


@pytest.mark.parametrize("fmt", sorted(faults.STAMP_WRITERS))
def test_timestamp_faults_are_never_silently_wrong(fmt: str, tmp_path: Path) -> None:
    details: list[tuple[str, faults.Outcome]] = []
    counts = faults.stamp_campaign(fmt, tmp_path, RUNS, seed=5, details=details)
    assert counts["silently-wrong"] == 0, [d for d in details if d[1].kind == "silently-wrong"]
    assert counts["clean-error"] + counts["caught"] >= RUNS // 3, dict(counts)
    for what, outcome in details:
        if outcome.kind == "clean-error":  # one line naming the file
            assert "\n" not in outcome.detail and "stamp" in outcome.detail, (what, outcome)


def test_control_a_shifted_track_is_judged_wrong(tmp_path: Path) -> None:
    clean = faults.write_mcap_without_crc(tmp_path / "c.mcap", faults.road_scene())
    reference = ingest_file(clean)
    f = pl.col("frame")
    damaged = [
        # one frame late; a warning does not excuse moved data
        replace(
            reference,
            tracks=reference.tracks.with_columns(pl.col("t") + 0.1),
            warnings=["WARNING something was dropped"],
        ),
        # two frames' samples exchanged, as swapped stamps sorted blindly would give
        replace(
            reference,
            tracks=reference.tracks.with_columns(
                pl.when(f == 3).then(4.0).when(f == 40).then(0.3).otherwise(pl.col("t")).alias("t")
            ),
        ),
        # one sample fewer and no warning
        replace(
            reference,
            tracks=reference.tracks.filter(~((f == 30) & (pl.col("agent_id") == "1"))),
        ),
    ]
    for result in damaged:
        assert faults.judge_tracks(reference, lambda r=result: r).kind == "silently-wrong"
    assert faults.judge_tracks(reference, lambda: reference).kind == "harmless"
