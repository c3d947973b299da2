"""``stylepredict detect --references``: the user's route to scoring detections on a labelled set.

A hand-built lane change on a clock that starts at 1000 s (the input's own), scored against a
references CSV on that clock: one true crossing and one reference no detector can find. The
expected figures are computed here from the written events and from the frames by hand.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import polars as pl
import pytest

from detect.scenes import lane_change_scene
from stylepredict.cli import main
from stylepredict.detection import DETECTORS

ORIGIN_S = 1000.0  # [s] the input's clock at the scene's first frame


def _inputs(tmp_path: Path) -> tuple[Path, Path, float]:
    tracks, t_cross = lane_change_scene()
    src = tmp_path / "tracks.csv"
    tracks.drop("frame", "vx", "vy", "lane").with_columns(pl.col("t") + ORIGIN_S).write_csv(src)
    refs = tmp_path / "refs.csv"
    refs.write_text(
        "episode_id,agent_id,t_cross,confirmed\n"
        f"ep,lc,{t_cross + ORIGIN_S},true\n"
        f"ep,a,{6.0 + ORIGIN_S},true\n"  # a lane keeper: no detection can match it
        f"ep,d,{3.0 + ORIGIN_S},false\n"  # unconfirmed: neither true nor false
    )
    return src, refs, t_cross + ORIGIN_S


def test_detect_scores_against_references_on_the_inputs_clock(tmp_path: Path, capsys) -> None:
    src, refs, t_cross = _inputs(tmp_path)
    out, scores = tmp_path / "events.parquet", tmp_path / "scores.json"
    args = ["detect", str(src), "-o", str(out), "--references", str(refs), "--scores", str(scores)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    events = pl.read_parquet(out).filter(pl.col("style") == "lane_change")
    assert events["agent_id"].to_list() == ["lc"]  # on the input's clock, near the crossing
    dt = abs(events["t"][0] - t_cross)
    assert dt <= 0.1
    (row,) = json.loads(scores.read_text())["scores"]
    assert (row["style"], row["n_reference"], row["n_detected"]) == ("lane_change", 2, 1)
    assert (row["recall_hits"], row["precision_hits"], row["precision_counted"]) == (1, 1, 1)
    assert row["median_abs_dt"] is None  # one of two references missed: infinite
    assert row["median_abs_dt_matched"] == pytest.approx(dt, abs=1e-9)
    # the window of a reference without a span: its moment ± 2 s, 41 frames at 10 Hz inside
    # the 12 s track, 21 of them within 1 s
    assert row["recall_random"] == pytest.approx(21 / 41)
    assert row["recall_ci"][0] < 0.5 < row["recall_ci"][1]
    assert "| lane_change | 2 | 1 | 0.50 (1/2) [" in printed
    assert "1 unconfirmed references neither true nor false" in printed


def test_compare_scores_every_detector(tmp_path: Path, capsys) -> None:
    src, refs, _ = _inputs(tmp_path)
    out = tmp_path / "events.parquet"
    assert main(["detect", str(src), "-o", str(out), "--references", str(refs), "--compare"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if "| lane_change |" in line]
    assert sorted(line.split("|")[1].strip() for line in rows) == sorted(DETECTORS)


@pytest.mark.parametrize(
    ("refs_text", "message"),
    [
        ("episode_id,agent_id,t_cross\nep,ghost,1001.0\n", "name an agent the tracks do not hold"),
        ("episode_id,agent_id,t_cross,confirmed\nep,lc,1004,no\n", "no confirmed reference"),
        ("episode_id,agent_id,t_cross\nep,lc,soon\n", r"row 1: field 't_cross'"),
    ],
)
def test_bad_references_fail_in_one_line_before_anything_is_written(
    tmp_path: Path, capsys, refs_text: str, message: str
) -> None:
    src, refs, _ = _inputs(tmp_path)
    refs.write_text(refs_text)
    out = tmp_path / "events.parquet"
    assert main(["detect", str(src), "-o", str(out), "--references", str(refs)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refs.csv" in err[0] and re.search(message, err[0])
    assert not out.exists()


def test_scores_and_compare_need_references(tmp_path: Path, capsys) -> None:
    src, _, _ = _inputs(tmp_path)
    out = tmp_path / "events.parquet"
    assert main(["detect", str(src), "-o", str(out), "--compare"]) == 2
    assert "need --references" in capsys.readouterr().err
    assert not out.exists()
