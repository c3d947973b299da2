"""The road-path check: a lateral move every passer makes is the road's, not a lane change."""

from __future__ import annotations

import dataclasses

import numpy as np
import polars as pl
import pytest

from detect.scenes import RATE, smooth_step
from stylepredict.detection import detect
from stylepredict.detection.api import DetectParams
from stylepredict.detection.road_paths import PathRows, RoadPathParams
from stylepredict.errors import ConfigError

WIDTH = 3.7  # [m] lanes 0, 1, 2 at d = 0, 3.7, 7.4; the auxiliary lane at d = −3.7
VIEW_M = 600.0  # [m] the road seen: 0 ≤ s ≤ 600
DURATION = 60.0  # [s]
RAMP_M = 150.0  # [m] the on-ramp converges on the auxiliary lane over its first 150 m
RAMP_OFFSET_M = 9.0  # [m] how far right of the auxiliary lane the ramp enters the view
EXIT_AT_M = 450.0  # [m] the off-ramp leaves lane 0 here, 9 m to the right by the view's end


def _ramp(s: np.ndarray) -> np.ndarray:
    return -WIDTH - RAMP_OFFSET_M * np.clip(1.0 - s / RAMP_M, 0.0, 1.0) ** 2


def _exit(s: np.ndarray) -> np.ndarray:
    return -RAMP_OFFSET_M * np.clip((s - EXIT_AT_M) / (VIEW_M - EXIT_AT_M), 0.0, 1.0) ** 2


def _highway(angle: float = 0.7) -> tuple[pl.DataFrame, dict[str, float]]:
    """A 600 m view of three lanes with an on-ramp (an auxiliary lane) and an off-ramp.

    Keepers in every lane; eight ramp vehicles each converge on the auxiliary lane along the
    same path and merge into lane 0 at their own place (crossing d = −1.85 m); six vehicles of
    lane 0 leave by the off-ramp along one path; four vehicles change from lane 1 to lane 2 at
    different places. Returns the tracks and the crossing time of every lane change.
    """
    t = np.arange(round(DURATION * RATE) + 1) / RATE
    paths: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    crossings: dict[str, float] = {}
    for lane in range(3):
        for j in range(9):
            t0, v = 2.0 * lane + 6.0 * j - 20.0, 20.0 + lane
            s = v * (t - t0)
            paths[f"k{lane}{j}"] = (s, lane * WIDTH + 0.2 * ((j % 3) - 1) + 0 * s)
    for j in range(8):
        t0, v = 5.0 * j - 4.0, 18.0
        s = v * (t - t0)
        t_merge = t0 + (220.0 + 30.0 * j) / v  # the merge starts 220–430 m down the road
        d = _ramp(s) + WIDTH * smooth_step(t, t_merge, 3.0)
        paths[f"r{j}"] = (s, d)
        crossings[f"r{j}"] = t_merge + 1.5
    for j in range(6):
        t0, v = 7.0 * j - 10.0, 19.0
        s = v * (t - t0)
        paths[f"x{j}"] = (s, _exit(s))
    for j in range(4):
        t0, v = 9.0 * j - 6.0, 21.0
        s = v * (t - t0)
        t_change = t0 + (150.0 + 80.0 * j) / v
        paths[f"c{j}"] = (s, WIDTH + WIDTH * smooth_step(t, t_change, 3.0))
        crossings[f"c{j}"] = t_change + 1.5
    return _view(paths, angle, "ramp"), crossings


TAPER_M = (300.0, 360.0)  # [m] the acceleration lane ends: it narrows into lane 0 over these


def _taper(angle: float = 0.7, through: bool = True) -> tuple[pl.DataFrame, dict[str, float]]:
    """A 600 m view of three lanes and an acceleration lane (d = −3.7 m) that ends in a taper.

    Keepers in every lane (none in lane 0 when ``through`` is False); six vehicles of the
    acceleration lane, 7 s apart, all move into lane 0 along the taper, the same path,
    crossing the lane boundary (d = −1.85 m) half-way along it; lane 0's keepers are 6 s
    apart. Returns the tracks and every crossing time.
    """
    t = np.arange(round(DURATION * RATE) + 1) / RATE
    paths: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    crossings: dict[str, float] = {}
    for lane in range(3) if through else range(1, 3):
        for j in range(9):
            t0, v = 2.0 * lane + 6.0 * j - 20.0, 20.0 + lane
            s = v * (t - t0)
            paths[f"k{lane}{j}"] = (s, lane * WIDTH + 0.2 * ((j % 3) - 1) + 0 * s)
    a, b = TAPER_M
    for j in range(6):
        t0, v = 7.0 * j - 4.0, 18.0
        s = v * (t - t0)
        paths[f"m{j}"] = (s, -WIDTH + WIDTH * smooth_step(s, a, b - a))
        crossings[f"m{j}"] = t0 + 0.5 * (a + b) / v
    return _view(paths, angle, "taper"), crossings


def _view(
    paths: dict[str, tuple[np.ndarray, np.ndarray]], angle: float, episode: str
) -> pl.DataFrame:
    """The tracks of road paths (s, d per frame) seen on 0 ≤ s ≤ 600 m, rotated and moved."""
    t = np.arange(round(DURATION * RATE) + 1) / RATE
    c, sn = np.cos(angle), np.sin(angle)
    frames = []
    for agent, (s, d) in paths.items():
        seen = (s >= 0.0) & (s <= VIEW_M)
        x, y = s[seen], d[seen]
        frames.append(
            pl.DataFrame(
                {
                    "episode_id": episode,
                    "frame": np.flatnonzero(seen).astype(np.int32),
                    "t": t[seen],
                    "agent_id": agent,
                    "x": c * x - sn * y + 1000.0,
                    "y": sn * x + c * y - 400.0,
                }
            )
        )
    return pl.concat(frames).with_columns(
        pl.lit(None, dtype=pl.Float64).alias("vx"), pl.lit(None, dtype=pl.Float64).alias("vy")
    )


def _lane_changes(events: pl.DataFrame) -> pl.DataFrame:
    return events.filter(pl.col("style") == "lane_change")


def _one_left_lane_change_at_each_crossing(
    tracks: pl.DataFrame, crossings: dict[str, float], detector: str, tolerance_s: float
) -> None:
    """One left lane change per crossing, at it within ``tolerance_s``; none for a keeper."""
    lc = _lane_changes(detect(tracks, detector=detector))
    by_agent = {a: g for (a,), g in lc.group_by("agent_id")}
    for agent, t_cross in crossings.items():
        own = by_agent.get(agent, lc.clear())
        assert own.height == 1, (agent, own)
        assert own["t"][0] == pytest.approx(t_cross, abs=tolerance_s), agent
        assert own["direction"][0] == "left"
    assert not [a for a in by_agent if a.startswith("k")]


@pytest.mark.parametrize("detector", ["lanes", "kinematic"])
def test_the_ramp_approach_is_the_road_and_merges_are_lane_changes(detector: str) -> None:
    # every merge and every lane change is one event at its crossing; the ramp approach,
    # which every ramp vehicle makes along one path, is none; no keeper has one (the exits,
    # which leave lane 0 with its through traffic, are not checked here: see
    # docs/DETECTION.md, Limitations)
    _one_left_lane_change_at_each_crossing(*_highway(), detector, tolerance_s=0.3)


def test_without_the_check_the_ramp_approach_gives_lane_changes() -> None:
    # the test above can fail: with the check off, the ramp approach (9 m across the flow at
    # up to 7° off it) is a lateral move the detector takes for a lane change, one per vehicle
    tracks, crossings = _highway()
    off = DetectParams(road_paths=RoadPathParams(share=0.0))
    for detector in ("lanes", "kinematic"):
        lc = _lane_changes(detect(tracks, detector=detector, params=off))
        ramp = lc.filter(pl.col("agent_id").str.starts_with("r"))
        assert ramp.height == 2 * 8, detector  # the approach and the merge
        first = ramp.group_by("agent_id").agg(pl.col("t").min())
        assert (first["t"] < first["agent_id"].replace_strict(crossings) - 2.0).all()


@pytest.mark.parametrize("detector", ["lanes", "kinematic"])
def test_a_merge_at_a_taper_is_a_lane_change(detector: str) -> None:
    # every vehicle of the ending lane makes the same move, so the passers alone take it for
    # the road's; it ends among lane 0's through traffic, which came straight: a lane change
    _one_left_lane_change_at_each_crossing(*_taper(), detector, tolerance_s=0.05)


def test_without_the_arrivals_a_merge_at_a_taper_is_the_roads(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # the test above can fail: read from P0 alone (no arrival counted at P1), every merge is
    # dropped, in both detectors
    from stylepredict.detection.road_paths import RoadPaths

    tracks, _ = _taper()
    monkeypatch.setattr(RoadPaths, "arrivals", lambda self, first, last: (0, 0))
    for detector in ("lanes", "kinematic"):
        assert _lane_changes(detect(tracks, detector=detector)).is_empty(), detector


def test_a_merge_into_an_empty_lane_is_taken_for_the_roads() -> None:
    # the limitation (docs/DETECTION.md): with no through traffic in lane 0, everyone who
    # arrives where the merges end came along the taper, and the merges are dropped; with the
    # check off they are lane changes
    tracks, crossings = _taper(through=False)
    off = DetectParams(road_paths=RoadPathParams(share=0.0))
    for detector in ("lanes", "kinematic"):
        assert _lane_changes(detect(tracks, detector=detector)).is_empty(), detector
        merges = _lane_changes(detect(tracks, detector=detector, params=off))
        assert merges["agent_id"].sort().to_list() == sorted(crossings), detector


def test_passers_that_follow_the_path() -> None:
    # counted directly: of the vehicles that pass where a lane change from lane 1 starts, none
    # makes it (the lane-1 keepers keep their lane); every ramp vehicle follows the approach
    from stylepredict.detection.flow import FlowParams
    from stylepredict.detection.road_paths import RoadPaths, path_rows
    from stylepredict.detection.signals import compute_signals

    tracks, crossings = _highway()
    signals = compute_signals(tracks, FlowParams())
    paths = RoadPaths(path_rows(signals))
    table = signals.table.with_row_index("row")

    def row_at(agent: str, t: float) -> int:
        rows = table.filter(pl.col("agent_id") == agent)
        return int(rows["row"][int(np.argmin(np.abs(rows["t"].to_numpy() - t)))])

    for agent in ("c0", "c1", "c2", "c3"):
        t_cross = crossings[agent]
        passers, same = paths.counts(row_at(agent, t_cross - 1.5), row_at(agent, t_cross + 1.5))
        assert passers >= 3 and same == 0, (agent, passers, same)
    for agent in ("r3", "r4"):
        first = table.filter(pl.col("agent_id") == agent)["t"].min()
        assert isinstance(first, float)
        passers, same = paths.counts(row_at(agent, first), row_at(agent, first + 6.0))
        assert passers >= 3 and same == passers, (agent, passers, same)


def test_bad_road_path_parameters() -> None:
    for bad in (
        RoadPathParams(share=1.5),
        RoadPathParams(min_passers=0),
        RoadPathParams(same_m=0.0),
        RoadPathParams(lateral_m=float("nan")),
    ):
        with pytest.raises(ConfigError, match="road-path"):
            bad.validate()


def _rows_by_hand(runs: list[tuple[np.ndarray, np.ndarray, int]]) -> PathRows:
    """``PathRows`` of straight runs (x, y, vehicle code), the flow along +x, one episode;
    each run heads the way its x goes."""
    xs, ys, hx, run_start, run_end, agent = [], [], [], [], [], []
    for px, py, code in runs:
        start = len(xs)
        xs += list(px)
        ys += list(py)
        hx += [float(np.sign(px[-1] - px[0]))] * len(px)
        run_start += [start] * len(px)
        run_end += [start + len(px)] * len(px)
        agent += [code] * len(px)
    n = len(xs)
    return PathRows(
        x=np.array(xs),
        y=np.array(ys),
        hx=np.array(hx),
        hy=np.zeros(n),
        ux=np.ones(n),
        uy=np.zeros(n),
        run_start=np.array(run_start),
        run_end=np.array(run_end),
        episode=np.zeros(n, dtype=np.int64),
        agent=np.array(agent),
    )


def test_passers_counted_by_hand() -> None:
    # rows built by hand, the flow along +x: a mover from (0, 0) to (50, 3.7); A keeps y = 0.5
    # (a passer, no follower), B drives the mover's path (a follower), C keeps y = 3 (more than
    # 1 m across: no passer), D keeps y = 0 but ends at x = 30 (not seen 50 m on: no passer), E
    # drives the other way along y = 0 (no passer)
    from stylepredict.detection.road_paths import RoadPaths

    x = np.arange(-20.0, 71.0, 2.0)
    ramp = 3.7 * np.clip(x / 50.0, 0.0, 1.0)
    tracks = {
        "mover": (x, ramp),
        "A": (x, np.full_like(x, 0.5)),
        "B": (x - 1.0, 3.7 * np.clip((x - 1.0) / 50.0, 0.0, 1.0)),
        "C": (x, np.full_like(x, 3.0)),
        "D": (x[x <= 30.0], np.zeros(int((x <= 30.0).sum()))),
        "E": (x[::-1], np.zeros_like(x)),
    }
    rows = _rows_by_hand([(px, py, code) for code, (px, py) in enumerate(tracks.values())])
    first, last = int(np.flatnonzero(x == 0.0)[0]), int(np.flatnonzero(x == 50.0)[0])
    paths = RoadPaths(rows, RoadPathParams(min_passers=2))
    assert paths.counts(first, last) == (2, 1)
    assert paths.is_road(first, last)  # one follower of two passers: half
    assert not RoadPaths(rows).is_road(first, last)  # fewer than 3 passers: not decided
    assert not RoadPaths(rows, RoadPathParams(min_passers=2, share=0.6)).is_road(first, last)


def test_arrivals_counted_by_hand() -> None:
    # rows built by hand, the flow along +x: a mover merges from (0, −3.7) to (50, 0). At P1:
    # A keeps y = 0.5 (an arrival that came otherwise), B drives the mover's path a metre
    # behind (came along it), C keeps y = 0 but starts at x = 20 (not seen 50 m earlier: no
    # arrival), D keeps y = 3 (more than 1 m across: no arrival), E drives the other way, and
    # G passes P0 0.9 m right of the mover and drifts 0.9 m further right: it follows the path
    # from P0 (within 1 m) but ends 1.8 m from P1 (no arrival)
    from stylepredict.detection.road_paths import RoadPaths

    x = np.arange(-20.0, 71.0, 2.0)
    merge = -3.7 + 3.7 * np.clip(x / 50.0, 0.0, 1.0)
    tracks = {
        "mover": (x, merge),
        "A": (x, np.full_like(x, 0.5)),
        "B": (x - 1.0, -3.7 + 3.7 * np.clip((x - 1.0) / 50.0, 0.0, 1.0)),
        "C": (x[x >= 20.0], np.zeros(int((x >= 20.0).sum()))),
        "D": (x, np.full_like(x, 3.0)),
        "E": (x[::-1], np.zeros_like(x)),
        "G": (x, merge - 0.9 - 0.9 * np.clip(x / 50.0, 0.0, 1.0)),
    }

    def rows_of(names: list[str]) -> PathRows:
        return _rows_by_hand([(*tracks[name], code) for code, name in enumerate(names)])

    rows = rows_of(list(tracks))
    first, last = int(np.flatnonzero(x == 0.0)[0]), int(np.flatnonzero(x == 50.0)[0])
    paths = RoadPaths(rows)
    assert paths.arrivals(first, last) == (2, 1)  # A and B
    assert paths.counts(first, last) == (2, 2)  # B and G
    # two passers, both following; of the two arrivals one came along: a half leaves it the
    # road's at share 0.5, and not at 0.6; with min_passers 3 nothing is decided
    assert RoadPaths(rows, RoadPathParams(min_passers=2)).is_road(first, last)
    assert not RoadPaths(rows, RoadPathParams(min_passers=2, share=0.6)).is_road(first, last)
    assert not RoadPaths(rows, RoadPathParams(min_passers=3, share=0.6)).is_road(first, last)
    # without A, one arrival, which came along: too few to decide at min_passers 2, so the
    # passers' verdict stands; at min_passers 1 it decides, and agrees
    rows_b = rows_of([name for name in tracks if name != "A"])
    assert RoadPaths(rows_b).arrivals(first, last) == (1, 1)
    assert RoadPaths(rows_b, RoadPathParams(min_passers=2, share=0.6)).is_road(first, last)
    # without B, A alone arrives and came otherwise: at min_passers 2 it is too few and the
    # passers (G alone, too few as well) decide nothing; at min_passers 1 A says lane change
    rows_a = rows_of([name for name in tracks if name != "B"])
    assert RoadPaths(rows_a).arrivals(first, last) == (1, 0)
    assert RoadPaths(rows_a).counts(first, last) == (1, 1)
    assert not RoadPaths(rows_a, RoadPathParams(min_passers=1)).is_road(first, last)
    rows_ab = rows_of([name for name in tracks if name not in ("A", "B")])
    assert RoadPaths(rows_ab, RoadPathParams(min_passers=1)).is_road(first, last)


def test_arrivals_are_the_passers_of_the_scene_played_backwards() -> None:
    # the reversal checked from outside: the tracks with time run backwards go through the
    # signals again, and the passers of each path there are the arrivals of the path here
    from stylepredict.detection.flow import FlowParams
    from stylepredict.detection.road_paths import RoadPaths, path_rows
    from stylepredict.detection.signals import compute_signals

    rng = np.random.default_rng(7)
    for tracks in (_highway(angle=-2.0)[0], _taper()[0]):
        last_frame, last_t = int(tracks["frame"].max()), float(tracks["t"].max())
        backwards = tracks.with_columns(
            (last_frame - pl.col("frame")).alias("frame"), (last_t - pl.col("t")).alias("t")
        ).sort("episode_id", "agent_id", "frame")
        ahead = compute_signals(tracks.sort("episode_id", "agent_id", "frame"), FlowParams())
        behind = compute_signals(backwards, FlowParams())
        paths, mirrored = RoadPaths(path_rows(ahead)), RoadPaths(path_rows(behind))
        keys = zip(behind.table["agent_id"].to_list(), behind.table["frame"].to_list(), strict=True)
        row_of = {key: i for i, key in enumerate(keys)}
        agents, frames = ahead.table["agent_id"].to_list(), ahead.table["frame"].to_list()
        f = ahead.flow
        counted = 0
        for start in rng.choice(len(f.x), size=150, replace=False):
            first = int(start)
            last = min(first + int(rng.integers(20, 60)), int(f.run_end[first]) - 1)
            there = (
                row_of[(agents[last], last_frame - frames[last])],
                row_of[(agents[first], last_frame - frames[first])],
            )
            arrivals = paths.arrivals(first, last)
            assert arrivals == mirrored.counts(*there), (first, last)
            counted += arrivals[0] > 0
        assert counted > 50


def test_counts_at_once_equal_counts_one_passer_at_a_time() -> None:
    # the vectorised count against the plain loop, on every lane change of the ramp scene and
    # on random stretches of its tracks (ramps, keepers, exits; passers on either side)
    from stylepredict.detection.flow import FlowParams
    from stylepredict.detection.road_paths import RoadPaths, path_rows
    from stylepredict.detection.signals import compute_signals

    tracks, _ = _highway(angle=-2.0)
    signals = compute_signals(tracks, FlowParams())
    paths = RoadPaths(path_rows(signals))
    f = signals.flow
    rng = np.random.default_rng(5)
    checked = roads = 0
    for start in rng.choice(len(f.x), size=300, replace=False):
        last = min(int(start) + int(rng.integers(5, 90)), int(f.run_end[start]) - 1)
        fast = paths.counts(int(start), last)
        assert fast == paths.counts_reference(int(start), last), (start, last)
        checked += fast[0] > 0
        # the shortcut of ``is_road`` (followers looked for near the path first) decides as
        # the counts do
        passers, same = fast
        arrivals = paths.arrivals(int(start), last)
        back = paths.backwards()
        n = len(f.x)
        assert arrivals == back.counts_reference(n - 1 - last, n - 1 - int(start))
        forward = passers >= 3 and same >= 0.5 * passers
        against = arrivals[0] >= 3 and arrivals[1] < 0.5 * arrivals[0]
        roads += forward
        assert paths.is_road(int(start), last) == (forward and not against)
    assert checked > 100  # most stretches have passers
    assert roads > 10  # and some are the road's (ramps, exits, keepers)


def test_a_missing_position_is_a_clear_error() -> None:
    # ``detect`` takes tables the commands have not validated: a NaN position made the lane
    # model's fit fail (LinAlgError), the road-path check's KD-tree raise (ValueError) and the
    # kinematic detector return nothing (the NaN spread through its running sums)
    from stylepredict.errors import TracksError

    tracks, _ = _highway()
    row = tracks.with_row_index("i").filter(pl.col("agent_id") == "k10")["i"][40]
    bad = tracks.with_columns(
        pl.when(pl.int_range(pl.len()) == row).then(float("nan")).otherwise(pl.col("x")).alias("x")
    )
    for detector in ("kinematic", "lanes", "learned"):
        expected = r"agent 'k10', field 'x': t = 4.0: nan is not a finite position"
        with pytest.raises(TracksError, match=expected) as err:
            detect(bad, detector=detector)
        assert len(str(err.value).splitlines()) == 1


@pytest.mark.parametrize("column", ["episode_id", "agent_id"])
def test_a_missing_id_is_a_clear_error(column: str) -> None:
    # a null key made the lane model code it as an episode of its own (polars' rank of a null
    # cast to an integer), or numpy's sort of strings and None fail with a TypeError
    from stylepredict.errors import TracksError

    tracks, _ = _highway()
    bad = tracks.with_columns(
        pl.when(pl.int_range(pl.len()) == 40).then(None).otherwise(pl.col(column)).alias(column)
    )
    for detector in ("kinematic", "lanes", "learned", "paper"):
        with pytest.raises(TracksError, match=rf"field '{column}': t = .*: no {column} \(1 such"):
            detect(bad, detector=detector)


def test_the_check_reads_rows_with_a_missing_position() -> None:
    # the check on its own (``RoadPaths`` over rows a caller built) leaves such rows out of its
    # search instead of failing
    from stylepredict.detection.flow import FlowParams
    from stylepredict.detection.road_paths import RoadPaths, path_rows
    from stylepredict.detection.signals import compute_signals

    tracks, _ = _highway()
    rows = path_rows(compute_signals(tracks, FlowParams()))
    x = rows.x.copy()
    x[100] = np.nan
    paths = RoadPaths(dataclasses.replace(rows, x=x))
    assert paths.counts(100, 140) == (0, 0)  # a path through the missing row is not checked
    assert paths.counts(2000, 2040) == paths.counts_reference(2000, 2040)


def test_a_vehicle_passing_in_two_runs_is_counted_once_per_run() -> None:
    # one vehicle, two runs through P0 (a gap in its track), the second too slow to cover the
    # path within the first window of rows: the plain form reads that run alone (it read every
    # run of the vehicle again, counting the first twice)
    from stylepredict.detection.road_paths import PASS_WINDOW, RoadPaths

    mover = np.arange(0.0, 52.0, 2.0)
    fast = np.arange(-10.0, 72.0, 2.0)
    slow = np.arange(-10.0, 72.0, 0.5)
    assert slow.size > PASS_WINDOW
    rows = _rows_by_hand(
        [(mover, 0 * mover, 0), (fast, 0 * fast + 0.2, 1), (slow, 0 * slow + 0.3, 1)]
    )
    paths = RoadPaths(rows)
    assert paths.counts(0, mover.size - 1) == paths.counts_reference(0, mover.size - 1) == (2, 2)
