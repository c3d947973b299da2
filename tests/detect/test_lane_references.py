"""Lane changes read off a table's own lane ids (``lane_column_references``, ``detect
--lane-references``): the freeway reference of NGSIM's ``Lane_ID`` and highD's ``laneId``.

Every expected reference below is written by hand from the lane ids the test gives each
frame: the moment is the middle of the two frames the id changes between.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from detect.scenes import LANE, RATE, as_highd_csv, as_ngsim_csv, scene, smooth_step
from stylepredict.cli import main
from stylepredict.detection.reference import lane_column_references
from stylepredict.errors import ConfigError

N = 81  # frames of every track: 8 s at 10 Hz


def _track(agent: str, lanes: list[int | None], y: np.ndarray, episode: str = "ep") -> dict:
    t = np.arange(N) / RATE
    return {
        "episode_id": [episode] * N,
        "agent_id": [agent] * N,
        "frame": np.arange(N),
        "t": t,
        "x": 20.0 * t,
        "y": y,
        "lane": lanes,
    }


def _table(angle: float = 0.0, shift: tuple[float, float] = (0.0, 0.0)) -> pl.DataFrame:
    t = np.arange(N) / RATE
    up = LANE * smooth_step(t, 1.95, 2.0)  # crosses half a lane at 2.95 s
    there_and_back = LANE * (smooth_step(t, 1.2, 1.5) - smooth_step(t, 3.3, 1.5))
    parts = [
        # one lane change at frames 29 -> 30, to the left (+y while driving +x)
        _track("lc", [1] * 30 + [2] * 51, up),
        # to lane 2 for five frames (0.5 s) and back: jitter, both changes ambiguous
        _track("jit", [1] * 20 + [2] * 5 + [1] * 56, np.zeros(N)),
        # lane ids missing over frames 10-14: the change's moment is not known
        _track("gap", [2] * 10 + [None] * 5 + [3] * 66, np.zeros(N)),
        # over and back after 2.1 s: two lane changes, left then right
        _track("two", [1] * 20 + [2] * 21 + [1] * 40, there_and_back),
        # an id that flickers on the line (changes 0.1 s apart) and stays: one lane change,
        # at the middle of the run's first and last change (2.95 and 3.15 s)
        _track("flick", [1] * 30 + [2, 1] + [2] * 49, up),
        # a flicker that ends where it began: every change ambiguous
        _track("flickback", [1] * 30 + [2, 1, 2] + [1] * 48, np.zeros(N)),
        _track("keep", [3] * N, np.full(N, 2 * LANE)),
        # the same agent id in another episode keeps its lane: no reference
        _track("lc", [1] * N, np.zeros(N), episode="ep2"),
    ]
    df = pl.concat(
        [pl.DataFrame(p, schema_overrides={"lane": pl.Int16, "frame": pl.Int32}) for p in parts]
    )
    c, s = np.cos(angle), np.sin(angle)
    x, y = df["x"].to_numpy(), df["y"].to_numpy()
    return df.with_columns(
        pl.Series("x", c * x - s * y + shift[0]), pl.Series("y", s * x + c * y + shift[1])
    ).sample(fraction=1.0, shuffle=True, seed=3)  # the order of the rows is no cue


def _rows(refs: pl.DataFrame) -> list[tuple]:
    return sorted(
        (e, a, round(t, 9), d)
        for e, a, t, d in refs.select("episode_id", "agent_id", "t_ref", "direction").rows()
    )


@pytest.mark.parametrize(("angle", "shift"), [(0.0, (0.0, 0.0)), (3.5, (-812.0, 4410.0))])
def test_lane_changes_at_the_middle_of_the_frames_the_id_changes_between(
    angle: float, shift: tuple[float, float]
) -> None:
    confirmed, ambiguous = lane_column_references(_table(angle, shift))
    assert _rows(confirmed) == [
        ("ep", "flick", 3.05, "left"),
        ("ep", "lc", 2.95, "left"),
        ("ep", "two", 1.95, "left"),
        ("ep", "two", 4.05, "right"),
    ]
    assert set(confirmed["style"]) == {"lane_change"}
    assert confirmed["t_start"].to_list() == confirmed["t_ref"].to_list()
    assert confirmed["t_end"].to_list() == confirmed["t_ref"].to_list()
    # jitter across the line: no side to state (the track never moved across)
    assert _rows(ambiguous) == [
        ("ep", "flickback", 2.95, None),
        ("ep", "flickback", 3.05, None),
        ("ep", "flickback", 3.15, None),
        ("ep", "flickback", 3.25, None),
        ("ep", "gap", 1.2, None),
        ("ep", "jit", 1.95, None),
        ("ep", "jit", 2.45, None),
    ]


def test_a_shorter_hold_keeps_the_quick_return() -> None:
    confirmed, ambiguous = lane_column_references(_table(), hold_s=0.5)
    assert ("ep", "jit", 1.95, None) in _rows(confirmed)
    assert ("ep", "jit", 2.45, None) in _rows(confirmed)
    assert ("ep", "gap", 1.2, None) in _rows(ambiguous)


def _mover(
    duration: float, speed: float, side: int, heading: float, radius: float | None = None
) -> pl.DataFrame:
    """One vehicle changing lanes (``side`` +1 left, −1 right) over ``duration`` s at
    ``speed``, crossing at 10 s of a 20 s track, on a straight road heading ``heading``
    [rad] or one that bends left with ``radius`` [m] (negative: right)."""
    t = np.arange(201) / RATE
    s_along = speed * t
    d = side * LANE * smooth_step(t, 10.0 - duration / 2, duration)
    if radius is None:
        x0, y0 = s_along, d
    else:  # the road's centre line an arc; d to its left
        phi = s_along / radius
        x0 = (radius - d) * np.sin(phi)
        y0 = radius - (radius - d) * np.cos(phi)
    c, sn = np.cos(heading), np.sin(heading)
    lanes = np.where(side * d >= LANE / 2, 2, 1)
    return pl.DataFrame(
        {
            "episode_id": "ep",
            "agent_id": "v",
            "frame": np.arange(201),
            "t": t,
            "x": c * x0 - sn * y0,
            "y": sn * x0 + c * y0,
            "lane": lanes,
        },
        schema_overrides={"lane": pl.Int16},
    )


@pytest.mark.parametrize("duration", [3.0, 5.0, 8.0, 10.0])
@pytest.mark.parametrize("speed", [3.0, 15.0, 30.0])
@pytest.mark.parametrize("radius", [None, 400.0, -400.0])
def test_the_side_of_slow_and_fast_lane_changes_on_straight_and_bent_roads(
    duration: float, speed: float, radius: float | None
) -> None:
    for side, word in ((1, "left"), (-1, "right")):
        for heading in (0.0, 2.2, -1.9):
            confirmed, _ambiguous = lane_column_references(
                _mover(duration, speed, side, heading, radius)
            )
            assert confirmed["direction"].to_list() == [word], (side, heading)


def test_no_lane_ids_is_an_error() -> None:
    df = _table().with_columns(pl.lit(None, dtype=pl.Int16).alias("lane"))
    with pytest.raises(ConfigError, match="no lane column"):
        lane_column_references(df)
    with pytest.raises(ConfigError, match="no lane column"):
        lane_column_references(df.drop("lane"))


def _scene_with_lanes() -> pl.DataFrame:
    """Two lane changers (crossing at 6.0 s and 3.5 s) among four keepers, with the lane id
    each frame's lateral position gives (lane k centred at y = (k − 1) · LANE)."""
    t = np.arange(round(12.0 * RATE) + 1) / RATE
    vehicles = {
        "lc": (0.0, 15.0, 0.0, LANE * smooth_step(t, 4.5, 3.0)),
        "lc2": (40.0, 15.0, 0.0, LANE * smooth_step(t, 2.0, 3.0)),
        "a": (18.0, 15.0, 0.0, None),
        "b": (-16.0, 15.0, 0.0, None),
        "c": (-14.0, 15.0, LANE, None),
        "d": (25.0, 15.0, LANE, None),
    }
    df = scene(vehicles)
    return df.with_columns(((pl.col("y") / LANE + 0.5).floor().cast(pl.Int16) + 1).alias("lane"))


@pytest.mark.parametrize("layout", ["generic", "ngsim_api"])
def test_detect_scores_against_the_inputs_own_lane_ids(tmp_path: Path, capsys, layout: str) -> None:
    df = _scene_with_lanes()
    if layout == "generic":
        src = tmp_path / "tracks.csv"
        df.drop("vx", "vy").write_csv(src)
    else:  # NGSIM as data.transportation.gov exports it: Lane_ID in lower case, feet
        src = functools.partial(as_ngsim_csv, api_export=True)(df, tmp_path / "i80.csv")
    out, scores = tmp_path / "events.parquet", tmp_path / "scores.json"
    args = ["detect", str(src), "-o", str(out), "--lane-references", "--scores", str(scores)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "2 lane changes in the lane ids, and 0 ambiguous" in printed
    assert f"Detections against the lane ids of {src.name}" in printed
    events = pl.read_parquet(out).filter(pl.col("style") == "lane_change")
    # as_ngsim_csv numbers the vehicles in the order of their names: lc is 5, lc2 is 6
    assert sorted(events["agent_id"]) == (["lc", "lc2"] if layout == "generic" else ["5", "6"])
    payload = json.loads(scores.read_text())
    assert payload["references"] == "lane ids"
    (row,) = payload["scores"]
    # the id flips at the first frame past half a lane: 5.95 and 3.45 s, 0.05 s before the
    # crossings the detector times
    assert (row["n_reference"], row["n_detected"], row["recall_hits"]) == (2, 2, 2)
    assert row["precision_hits"] == 2
    assert row["median_abs_dt"] <= 0.15
    assert (row["n_direction"], row["direction_agreement"]) == (2, 1.0)
    # a moment without a span: the window is centred on the answer, so no centre reference
    assert row["recall_centre"] is None and row["median_abs_dt_centre"] is None
    (line,) = [x for x in printed.splitlines() if "| lane_change |" in x]
    assert "| – / – |" in line


def _oncoming_carriageway(median: float) -> pl.DataFrame:
    """Keepers and one lane changer driving toward −x over the same stretch as
    ``_scene_with_lanes``, their lanes ``median`` m beyond its left lane's edge (right-hand
    traffic: each carriageway has the other on its left). ``olc`` moves to its left (toward
    −y) from the outer lane to the inner one, crossing at 5.0 s."""
    t = np.arange(round(12.0 * RATE) + 1) / RATE
    inner = 1.5 * LANE + median + LANE / 2  # the inner oncoming lane's centre
    vehicles = {
        "olc": (-10.0, 14.0, -(inner + LANE), LANE * smooth_step(t, 3.5, 3.0)),
        "oa": (10.0, 14.0, -(inner + LANE), None),
        "ob": (-30.0, 14.0, -inner, None),
        "oc": (20.0, 14.0, -inner, None),
    }
    # laid out driving +x at d = −y', then turned through 180° about the stretch's middle
    df = scene(vehicles).with_columns((100.0 - pl.col("x")).alias("x"), -pl.col("y"))
    outer = pl.col("y") > inner + LANE / 2
    return df.with_columns(pl.when(outer).then(2).otherwise(3).cast(pl.Int16).alias("lane"))


def test_a_highd_recording_of_two_carriageways(tmp_path: Path, capsys) -> None:
    # highD films both carriageways of a divided highway in one file: the upper one (in the
    # image) drives left, its lanes numbered 2, 3 from the top, the lower one's 5, 6. The
    # oncoming traffic beside a carriageway changes none of its events, and the lane ids of
    # both give the three lane changes, each to its driver's left
    forward = _scene_with_lanes().with_columns(
        pl.when(pl.col("lane") == 1).then(6).otherwise(5).cast(pl.Int16).alias("lane")
    )
    both = pl.concat([forward, _oncoming_carriageway(median=3.0)])
    runs = {}
    for name, tracks in (("01_tracks.csv", both), ("02_tracks.csv", forward)):
        src = as_highd_csv(tracks, tmp_path / name, meta=True)
        out, scores = tmp_path / f"{name}.parquet", tmp_path / f"{name}.json"
        args = ["detect", str(src), "-o", str(out), "--lane-references", "--scores", str(scores)]
        matches = tmp_path / f"{name}.matches.parquet"
        assert main([*args, "--style", "lane_change", "--matches", str(matches)]) == 0
        ids = {str(k + 1): a for k, a in enumerate(sorted(set(tracks["agent_id"])))}
        events = pl.read_parquet(out).with_columns(pl.col("agent_id").replace_strict(ids))
        runs[name] = (events, json.loads(scores.read_text()), capsys.readouterr().out)
    events, payload, printed = runs["01_tracks.csv"]
    m = pl.read_parquet(tmp_path / "01_tracks.csv.matches.parquet")
    det = m.filter(pl.col("kind") == "detection").sort("t_detect")
    assert det["t_detect"].to_list() == sorted(events["t"])  # on the events file's clock
    assert m["outcome"].to_list().count("found") == 3 and set(det["outcome"]) == {"true"}
    assert "3 lane changes in the lane ids, and 0 ambiguous" in printed
    assert sorted(events["agent_id"]) == ["lc", "lc2", "olc"]
    assert set(events["direction"]) == {"left"}
    (row,) = payload["scores"]
    assert (row["n_reference"], row["n_detected"], row["recall_hits"]) == (3, 3, 3)
    assert row["precision_hits"] == 3 and row["median_abs_dt"] <= 0.15
    assert (row["n_direction"], row["direction_agreement"]) == (3, 1.0)
    # t = frame / 25 from frame 1: the crossings at 6.0, 3.5 and 5.0 s come 0.04 s later
    crossing = {"lc": 6.0, "lc2": 3.5, "olc": 5.0}
    for agent, t in events.select("agent_id", "t").rows():
        assert abs(t - 0.04 - crossing[agent]) <= 0.1, agent
    alone, _, _ = runs["02_tracks.csv"]
    assert alone.height == 2
    key = ["agent_id", "t", "direction"]
    with_oncoming = events.filter(pl.col("agent_id") != "olc").sort("agent_id").select(key)
    assert np.allclose(with_oncoming["t"], alone.sort("agent_id")["t"], atol=0.02)
    assert with_oncoming["direction"].to_list() == alone.sort("agent_id")["direction"].to_list()


def test_lane_references_refuse_a_table_without_lane_ids_and_a_references_file(
    tmp_path: Path, capsys
) -> None:
    df = _scene_with_lanes()
    src = tmp_path / "tracks.csv"
    df.drop("vx", "vy", "lane").write_csv(src)
    out = tmp_path / "events.parquet"
    assert main(["detect", str(src), "-o", str(out), "--lane-references"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tracks.csv" in err[0] and "no lane column" in err[0], err
    assert not out.exists()
    refs = tmp_path / "refs.csv"
    refs.write_text("agent_id,t_cross\nlc,6.0\n")
    args = ["detect", str(src), "-o", str(out), "--lane-references", "--references", str(refs)]
    assert main(args) == 2
    assert "give one of them" in capsys.readouterr().err
    args = ["detect", str(src), "-o", str(out), "--lane-references", "--style", "overtaking"]
    assert main(args) == 2
    assert "--style lane_change" in capsys.readouterr().err


def test_lane_id_references_are_the_simulators_lane_changes() -> None:
    # two independent readings of one simulated episode: the simulator's ground truth (its
    # lane-change maneuvers, each at its lane-index flip) and the lane ids alone
    from stylepredict.detection.reference import simulator_references
    from stylepredict.sim.episode import ScenarioConfig
    from stylepredict.sim.recorder import simulate_episode

    ep = simulate_episode(ScenarioConfig(vehicles=20, lanes=4, duration=30.0), 7)
    truth = simulator_references(ep.tracks, ep.maneuvers).filter(pl.col("style") == "lane_change")
    confirmed, ambiguous = lane_column_references(ep.tracks)
    assert truth.height >= 20 and confirmed.height >= 20

    def keyed(refs: pl.DataFrame) -> dict[tuple[str, float], str | None]:
        return {
            (a, round(t, 6)): d for a, t, d in refs.select("agent_id", "t_ref", "direction").rows()
        }

    want, got, unsure = keyed(truth), keyed(confirmed), keyed(ambiguous)
    # every confirmed lane-id change is one of the simulator's lane changes, and every one of
    # those is a lane-id change, confirmed or (the simulator's chatter) ambiguous
    assert set(got) <= set(want)
    assert set(want) <= set(got) | set(unsure)
    # the side, read from the path's turn, is the simulator's wherever it states one
    stated = {k: d for k, d in got.items() if d is not None}
    assert len(stated) >= 0.6 * len(got)
    assert all(want[k] == d for k, d in stated.items())
