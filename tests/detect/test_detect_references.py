"""``stylepredict detect --references``: the user's route to scoring detections on a labelled set.

Two episodes of a hand-built scene (two lane changers among four keepers) on clocks that start
at 1000 s and 50 s (the input's own), scored against a references CSV on those clocks. The
expected figures are computed here from the written events, from the frames and from the
Wilson formula by hand.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from detect.scenes import LANE, RATE, scene, smooth_step
from stylepredict.cli import main
from stylepredict.detection import DETECTORS

ORIGINS_S = {"ep": 1000.0, "ep2": 50.0}  # [s] each episode's clock at its first frame
CROSS_LC, CROSS_LC2 = 6.0, 3.5  # [s] the scene's crossings, on its own clock from 0


def _scene() -> pl.DataFrame:
    t = np.arange(round(12.0 * RATE) + 1) / RATE
    vehicles = {
        "lc": (0.0, 15.0, 0.0, LANE * smooth_step(t, CROSS_LC - 1.5, 3.0)),
        "lc2": (40.0, 15.0, 0.0, LANE * smooth_step(t, CROSS_LC2 - 1.5, 3.0)),
        "a": (18.0, 15.0, 0.0, None),
        "b": (-16.0, 15.0, 0.0, None),
        "c": (-14.0, 15.0, LANE, None),
        "d": (25.0, 15.0, LANE, None),
    }
    return scene(vehicles).drop("frame", "vx", "vy", "lane")


def _tracks_csv(tmp_path: Path, episodes: tuple[str, ...] = ("ep", "ep2")) -> Path:
    base = _scene()
    parts = [
        base.with_columns(pl.lit(ep).alias("episode_id"), pl.col("t") + ORIGINS_S[ep])
        for ep in episodes
    ]
    src = tmp_path / "tracks.csv"
    pl.concat(parts).write_csv(src)
    return src


def _wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


def test_detect_scores_against_references_on_the_inputs_clock(tmp_path: Path, capsys) -> None:
    src = _tracks_csv(tmp_path)
    refs = tmp_path / "refs.csv"
    o1, o2 = ORIGINS_S["ep"], ORIGINS_S["ep2"]
    refs.write_text(
        "episode_id,agent_id,t_cross,confirmed,direction\n"
        f"ep,lc,{CROSS_LC + o1},true,left\n"  # the scene's lane changes are to the left
        f"ep,a,{6.0 + o1},true,left\n"  # a lane keeper: no detection can match it
        f"ep,lc2,{CROSS_LC2 + o1},false,left\n"  # unconfirmed: its detection is neither
        f"ep2,lc,{CROSS_LC + o2},true,right\n"  # the wrong side: matched, but disagrees
    )  # ep2's lc2 has no reference: a false detection
    out, scores, plot = (tmp_path / n for n in ("events.parquet", "scores.json", "t.png"))
    matches = tmp_path / "matches.csv"
    args = ["detect", str(src), "-o", str(out), "--references", str(refs), "--scores", str(scores)]
    assert main([*args, "--plot", str(plot), "--matches", str(matches)]) == 0
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    printed = capsys.readouterr().out
    events = pl.read_parquet(out).filter(pl.col("style") == "lane_change").sort("episode_id")
    assert events.select("episode_id", "agent_id").sort("episode_id", "agent_id").rows() == [
        ("ep", "lc"),
        ("ep", "lc2"),
        ("ep2", "lc"),
        ("ep2", "lc2"),
    ]
    t = {(ep, ag): t for ep, ag, t in events.select("episode_id", "agent_id", "t").rows()}
    dts = [abs(t["ep", "lc"] - CROSS_LC - o1), abs(t["ep2", "lc"] - CROSS_LC - o2)]
    assert max(dts) <= 0.1  # the events are on the input's clock, near the crossings
    (row,) = json.loads(scores.read_text())["scores"]
    assert (row["style"], row["n_reference"], row["n_detected"]) == ("lane_change", 3, 4)
    assert row["n_precision_excluded"] == 1
    assert (row["recall_hits"], row["precision_hits"], row["precision_counted"]) == (2, 2, 3)
    assert row["median_abs_dt"] == pytest.approx(max(dts), abs=1e-9)  # of 0, dt, dt and inf
    assert row["median_abs_dt_matched"] == pytest.approx(np.median(dts), abs=1e-9)
    assert row["recall_ci"] == pytest.approx(_wilson(2, 3))
    assert row["precision_ci"] == pytest.approx(_wilson(2, 3))
    # each window of a reference without a span: its moment ± 2 s, 41 frames at 10 Hz inside
    # the 12 s track, 21 of them within 1 s
    assert row["recall_random"] == pytest.approx(21 / 41)
    assert set(events["direction"]) == {"left"}
    assert (row["n_direction"], row["direction_agreement"]) == (2, 0.5)
    assert "| lane_change | 3 | 4 | 0.67 (2/3) [" in printed
    (line,) = [x for x in printed.splitlines() if "| lane_change |" in x]
    assert line.endswith("| 1/2 |")  # the direction agreement
    assert "1 unconfirmed references neither true nor false" in printed
    # what those figures count, row by row, on the input's clock
    m = pl.read_csv(matches, schema_overrides={"agent_id": pl.String}).filter(
        pl.col("style") == "lane_change"
    )
    assert set(m["detector"]) == {"lanes"}
    got = m.filter(pl.col("kind") == "reference").sort("episode_id", "agent_id")
    assert got.select("episode_id", "agent_id", "t_ref", "outcome").rows() == [
        ("ep", "a", CROSS_LC + o1, "none"),
        ("ep", "lc", CROSS_LC + o1, "found"),
        ("ep2", "lc", CROSS_LC + o2, "found"),
    ]
    assert got["t_detect"].to_list()[1:] == [t["ep", "lc"], t["ep2", "lc"]]
    assert got["direction_ref"].to_list()[1:] == ["left", "right"]
    assert got["direction_detected"].to_list()[1:] == ["left", "left"]
    det = m.filter(pl.col("kind") == "detection").sort("episode_id", "agent_id")
    assert det.select("episode_id", "agent_id", "outcome").rows() == [
        ("ep", "lc", "true"),
        ("ep", "lc2", "ambiguous"),  # near its unconfirmed reference only
        ("ep2", "lc", "true"),
        ("ep2", "lc2", "false"),
    ]
    assert det["t_detect"].to_list() == [t[k] for k in det.select("episode_id", "agent_id").rows()]
    assert "(references: 2 found, 1 none; detections: 2 true, 1 ambiguous, 1 false)" in printed


@pytest.mark.parametrize("mirrored", [False, True])
def test_sides_that_all_disagree_ask_whether_the_axes_are_mirrored(
    tmp_path: Path, capsys, mirrored: bool
) -> None:
    # the scene's lane changes go left; in image axes (y down) the same file reads right
    base = _scene()
    if mirrored:
        base = base.with_columns(-pl.col("y"))
    episodes = [f"e{k}" for k in range(3)]
    src = tmp_path / "tracks.csv"
    pl.concat([base.with_columns(pl.lit(ep).alias("episode_id")) for ep in episodes]).write_csv(src)
    refs = tmp_path / "refs.csv"
    rows = [
        f"{ep},{ag},{t},left" for ep in episodes for ag, t in (("lc", CROSS_LC), ("lc2", CROSS_LC2))
    ]
    refs.write_text("episode_id,agent_id,t_cross,direction\n" + "\n".join(rows) + "\n")
    out = tmp_path / "events.parquet"
    assert main(["detect", str(src), "-o", str(out), "--references", str(refs)]) == 0
    printed = capsys.readouterr().out
    (line,) = [x for x in printed.splitlines() if "| lane_change |" in x]
    assert line.endswith("| 0/6 |" if mirrored else "| 6/6 |")
    assert ("are the tracks' axes mirrored" in printed) is mirrored
    if mirrored:
        assert (
            "the lane_change sides of lanes agree with the references' for only 0 of 6" in printed
        )


def test_references_without_an_episode_column_take_the_only_episode(tmp_path: Path, capsys) -> None:
    src = _tracks_csv(tmp_path, episodes=("ep",))
    refs = tmp_path / "refs.csv"
    refs.write_text(f"agent_id,t_cross\nlc,{CROSS_LC + ORIGINS_S['ep']}\n\n")  # a blank line
    out = tmp_path / "events.parquet"
    assert main(["detect", str(src), "-o", str(out), "--references", str(refs)]) == 0
    assert "| lane_change | 1 | 2 | 1.00 (1/1) [" in capsys.readouterr().out


def test_compare_scores_every_detector(tmp_path: Path, capsys) -> None:
    src = _tracks_csv(tmp_path)
    refs = tmp_path / "refs.csv"
    refs.write_text(f"episode_id,agent_id,t_cross\nep,lc,{CROSS_LC + ORIGINS_S['ep']}\n")
    out = tmp_path / "events.parquet"
    assert main(["detect", str(src), "-o", str(out), "--references", str(refs), "--compare"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if "| lane_change |" in line]
    assert sorted(line.split("|")[1].strip() for line in rows) == sorted(DETECTORS)


def test_track_logs_the_scores_to_mlflow(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    src = _tracks_csv(tmp_path)
    refs = tmp_path / "refs.csv"
    refs.write_text(f"episode_id,agent_id,t_cross\nep,lc,{CROSS_LC + ORIGINS_S['ep']}\n")
    out, scores = tmp_path / "events.parquet", tmp_path / "scores.json"
    args = ["detect", str(src), "-o", str(out), "--references", str(refs), "--scores", str(scores)]
    assert main([*args, "--track", "--detector", "kinematic"]) == 0
    assert "tracked as MLflow run" in capsys.readouterr().out
    (row,) = json.loads(scores.read_text())["scores"]
    client = MlflowClient(uri)
    experiment = client.get_experiment_by_name("stylepredict-detect")
    assert experiment is not None
    (run,) = client.search_runs([experiment.experiment_id])
    metrics = run.data.metrics
    assert metrics["kinematic.lane_change.recall"] == pytest.approx(row["recall"])
    assert metrics["kinematic.lane_change.n_detected"] == row["n_detected"]
    assert metrics["kinematic.lane_change.recall_ci_low"] == pytest.approx(row["recall_ci"][0])
    assert run.data.params["detectors"] == "kinematic"
    assert run.data.params["references"] == str(refs)
    artifacts = {a.path for a in client.list_artifacts(run.info.run_id, "tables")}
    assert artifacts == {"tables/scores.csv", "tables/scores.md"}
    assert [a.path for a in client.list_artifacts(run.info.run_id, "scores")] == [
        "scores/scores.json"
    ]


def test_a_style_without_detections_shows_no_ratio(tmp_path: Path, capsys) -> None:
    src = _tracks_csv(tmp_path)
    refs = tmp_path / "refs.csv"
    refs.write_text(f"episode_id,agent_id,t,style\nep,a,{1004.0},overtaking\n")
    out = tmp_path / "events.parquet"
    args = ["detect", str(src), "-o", str(out), "--references", str(refs), "--style", "overtaking"]
    assert main(args) == 0
    (line,) = [x for x in capsys.readouterr().out.splitlines() if "| overtaking |" in x]
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[2:8] == ["1", "0", "0.00 (0/1) [0.00, 0.79]", "– (0/0)", "inf", "–"]
    assert cells[-1] == "–"  # no detection: no random precision either


@pytest.mark.parametrize(
    ("refs_text", "extra", "message"),
    [
        ("episode_id,agent_id,t_cross\nep,lc,1006\nep,ghost,1001\n", [], r"row 2: .*'ghost' names"),
        # times on the tracks' clock from 0 instead of the input's
        ("episode_id,agent_id,t_cross\nep,lc,6.0\n", [], r"row 1: .*outside its agent's track"),
        ("episode_id,agent_id,t_cross,confirmed\nep,lc,1006,no\n", [], "no confirmed reference"),
        ("episode_id,agent_id,t_cross\nep,lc,soon\n", [], r"row 1: field 't_cross'"),
        ("episode_id,id,vehicle_id,t\nep,lc,lc,1006\n", [], r"'id' and 'vehicle_id' could each"),
        (
            "episode_id,agent_id,t_cross\nep,lc,1006\n",
            ["--style", "overtaking"],
            r"no confirmed reference events of the styles detected \(overtaking\)",
        ),
    ],
)
def test_bad_references_fail_in_one_line_before_anything_is_written(
    tmp_path: Path, capsys, refs_text: str, extra: list[str], message: str
) -> None:
    src = _tracks_csv(tmp_path)
    refs = tmp_path / "refs.csv"
    refs.write_text(refs_text)
    out = tmp_path / "events.parquet"
    assert main(["detect", str(src), "-o", str(out), "--references", str(refs), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refs.csv" in err[0] and re.search(message, err[0]), err
    assert not out.exists()


def test_scores_and_compare_need_references(tmp_path: Path, capsys) -> None:
    src = _tracks_csv(tmp_path)
    out = tmp_path / "events.parquet"
    flags = (["--compare"], ["--scores", "s.json"], ["--plot", "t.png"], ["--track"])
    for flag in (*flags, ["--matches", "m.csv"]):
        assert main(["detect", str(src), "-o", str(out), *flag]) == 2
        assert "need --references" in capsys.readouterr().err
        assert not out.exists()


def test_timing_figure_refuses_nothing_to_draw_and_an_unwritable_path(tmp_path: Path) -> None:
    from stylepredict.report import ReportError
    from stylepredict.report.figures import figure_detection_timing

    with pytest.raises(ReportError, match="no reference events"):
        figure_detection_timing({"lane_change": {}}, {}, tmp_path / "t.png")
    offsets = {"lane_change": {"lanes": np.array([0.1, np.nan, -5.0])}}
    (tmp_path / "file").write_text("")
    with pytest.raises(ReportError, match="cannot write figure"):
        figure_detection_timing(offsets, {"lane_change": 1.5}, tmp_path / "file" / "t.png")
    out = figure_detection_timing(offsets, {"lane_change": 1.5}, tmp_path / "t.png")
    assert out.read_bytes()[:4] == b"\x89PNG"
