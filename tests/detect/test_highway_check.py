"""The scene builders of ``scripts/highway_check.py``, whose figures docs/DETECTION.md reports.

Checked against hand-computed cases: the stop-and-go clock against its closed-form integral,
the short scenes against which reference each scene shows, the lane scaling against the
geometry of a straight road.
"""

from __future__ import annotations

import math
from types import ModuleType

import numpy as np
import polars as pl
import pytest
from scipy.optimize import brentq

from detect.scripts import load_script


@pytest.fixture(scope="module")
def hc() -> ModuleType:
    return load_script("highway_check")


def _straight(agent: str, v: float, y: float, t_end: float, episode: str = "ep") -> pl.DataFrame:
    t = np.round(np.arange(0.0, t_end + 1e-9, 0.1), 10)
    return pl.DataFrame(
        {
            "episode_id": episode,
            "frame": np.arange(len(t), dtype=np.int32),
            "t": t,
            "agent_id": agent,
            "x": v * t,
            "y": np.full(len(t), y),
            "vx": np.full(len(t), v),
            "vy": np.zeros(len(t)),
        }
    )


def _refs(rows: list[tuple[str, float, float, float]]) -> pl.DataFrame:
    return pl.DataFrame(
        rows, schema=["agent_id", "t_ref", "t_start", "t_end"], orient="row"
    ).with_columns(pl.lit("ep").alias("episode_id"), pl.lit("lane_change").alias("style"))


def test_stop_and_go_replays_the_path_on_the_warped_clock(hc: ModuleType) -> None:
    period, low, v = 20.0, 0.1, 10.0
    tracks = _straight("a", v, 0.0, 30.0)
    refs = _refs([("a", 12.0, 11.0, 13.0)])
    warped, moved = hc.stop_and_go(tracks, refs, period, low)

    def replayed(t: float) -> float:  # ∫0^t of the pace low + (1 − low)(1 + cos 2πu/T)/2
        w = 2 * math.pi / period
        return low * t + 0.5 * (1 - low) * (t + math.sin(w * t) / w)

    t = warped["t"].to_numpy()
    # the position at new time t is where the vehicle was at replayed time τ(t) (trapezoid
    # integral of a 0.1 s grid: within a few mm)
    want = v * np.array([replayed(u) for u in t])
    np.testing.assert_allclose(warped["x"].to_numpy(), want, atol=0.02)
    assert warped["vx"].null_count() == warped.height  # positions only
    # the path in space is unchanged: the warped track covers the same stretch of road
    assert warped["x"].max() == pytest.approx(tracks["x"].max(), abs=v * 0.1)
    # a reference at original time s moves to the T with τ(T) = s
    for col, s in (("t_ref", 12.0), ("t_start", 11.0), ("t_end", 13.0)):
        target = brentq(lambda u, s=s: replayed(u) - s, 0.0, 200.0)
        assert moved[col][0] == pytest.approx(target, abs=0.01)
    # the slow phase is slow: around t = T/2 the pace is `low`
    mid = warped.filter((pl.col("t") - period / 2).abs() < 0.51).sort("t")
    speed = np.diff(mid["x"].to_numpy()) / 0.1
    assert speed.max() < v * (low + 0.05)


def test_short_scenes_count_a_reference_where_its_span_is_shown(hc: ModuleType) -> None:
    tracks = pl.concat([_straight("a", 10.0, 0.0, 15.9), _straight("b", 12.0, 4.0, 15.9)])
    refs = _refs(
        [
            ("a", 2.0, 1.0, 3.0),  # inside scene 0
            ("a", 7.5, 6.5, 8.5),  # across the 8 s cut: scene 0 shows its moment, not its span
            ("b", 12.0, 11.0, 13.0),  # inside scene 1
            ("b", 8.4, 7.6, 9.2),  # scene 1 shows its moment, the cut its start
        ]
    )
    cut, shown, ambiguous = hc.short_scenes(tracks, refs, 8.0)
    assert set(cut["episode_id"]) == {"ep#0", "ep#1"}
    t_range = dict(
        cut.group_by("episode_id")
        .agg(pl.col("t").min().alias("t0"), pl.col("t").max().alias("t1"))
        .select("episode_id", pl.concat_list("t0", "t1"))
        .iter_rows()
    )
    assert t_range["ep#0"] == pytest.approx([0.0, 7.9]) and t_range["ep#1"] == pytest.approx(
        [8.0, 15.9]
    )
    got = sorted(shown.select("episode_id", "agent_id", "t_ref").iter_rows())
    assert got == [("ep#0", "a", 2.0), ("ep#1", "b", 12.0)]
    assert sorted(ambiguous.select("episode_id", "agent_id", "t_ref").iter_rows()) == [
        ("ep#0", "a", 7.5),
        ("ep#1", "b", 8.4),
    ]
    # the window rows' rule: a span the track cuts is not a reference there
    head = tracks.filter(pl.col("t") <= 8.0)
    assert sorted(hc.visible_refs(head, refs)["t_ref"]) == [2.0]
    assert sorted(hc.cut_refs(head, refs)["t_ref"]) == [7.5]


def test_lane_width_scales_the_road_across(hc: ModuleType) -> None:
    tracks = pl.concat([_straight("a", 20.0, 0.0, 2.0), _straight("b", 20.0, 8.0, 2.0)])
    tracks = tracks.with_columns(
        pl.col("vy") + 1.0, pl.arctan2(pl.col("vy") + 1.0, pl.col("vx")).alias("heading")
    )
    scaled = hc.lane_width(tracks, 3.7)
    k = 3.7 / hc.SIM_LANE_WIDTH_M
    np.testing.assert_allclose(scaled["y"].to_numpy(), tracks["y"].to_numpy() * k)
    np.testing.assert_allclose(scaled["x"].to_numpy(), tracks["x"].to_numpy())
    np.testing.assert_allclose(scaled["vy"].to_numpy(), k * 1.0)
    # the heading stays the direction of the scaled velocity
    np.testing.assert_allclose(
        np.tan(scaled["heading"].to_numpy()), scaled["vy"].to_numpy() / scaled["vx"].to_numpy()
    )
    assert hc.lane_width(tracks, hc.SIM_LANE_WIDTH_M) is tracks


def test_two_carriageways_mirror_the_oncoming_beyond_the_median(hc: ModuleType) -> None:
    # 2 lanes of 4 m: the forward carriageway's left lane edge at y = 6; with a 3 m median the
    # oncoming lanes' edge nearest it lies at y = 9, their centres at 11 and 15
    forward = pl.concat([_straight("a", 10.0, 0.0, 10.0), _straight("b", 12.0, 4.0, 10.0)])
    forward = forward.with_columns(pl.lit(0.0).alias("heading"))
    oncoming = _straight("a", 20.0, 0.0, 5.0, episode="other").with_columns(
        pl.lit(0.3).alias("heading")
    )
    both = hc.two_carriageways(forward, oncoming, lanes=2, width=4.0, median_m=3.0)
    assert both.columns == forward.columns and both.height == forward.height + oncoming.height
    on = both.filter(pl.col("agent_id") == "oa")
    assert set(on["episode_id"]) == {"ep"}
    along = 0.0 + 120.0  # the forward x from 0 to 120 m: x' = 120 − x over the same stretch
    np.testing.assert_allclose(on["x"], along - oncoming["x"].to_numpy())
    np.testing.assert_allclose(on["y"], 15.0)  # lane 0 of the oncoming, outermost
    np.testing.assert_allclose(on["vx"], -20.0)
    np.testing.assert_allclose(on["heading"], 0.3 + math.pi)
    assert both.filter(pl.col("agent_id").is_in(["a", "b"])).equals(forward)
    inner_lane = _straight("a", 20.0, 4.0, 5.0).with_columns(pl.lit(0.0).alias("heading"))
    inner = hc.two_carriageways(forward, inner_lane, 2, 4.0, 3.0)
    assert inner.filter(pl.col("agent_id") == "oa")["y"].unique().to_list() == [11.0]


@pytest.mark.parametrize("sigma", [0.3, 0.5])
def test_positions_only_adds_noise_of_the_given_sigma(hc: ModuleType, sigma: float) -> None:
    # --sigma reaches the noisy scenes through positions_only: the error of every coordinate
    # has the s.d. asked for (20 tracks of 200 rows: 8,000 draws, s.e. of the s.d. 0.8 %)
    tracks = pl.concat([_straight(f"a{k}", 20.0, 4.0 * k, 19.9) for k in range(20)])
    noisy = hc.positions_only(tracks, sigma=sigma)
    err = np.concatenate(
        [
            noisy["x"].to_numpy() - tracks["x"].to_numpy(),
            noisy["y"].to_numpy() - tracks["y"].to_numpy(),
        ]
    )
    assert np.std(err) == pytest.approx(sigma, rel=0.05)
    assert abs(np.mean(err)) < 0.05 * sigma
    assert noisy["vx"].null_count() == noisy.height  # velocities are derived from positions
    assert noisy["vy"].null_count() == noisy.height


@pytest.mark.parametrize(
    "argv",
    [
        ["--sigma", "0"],
        ["--sigma", "-0.3"],
        ["--repeats", "0"],
        ["--scene-s", "-1"],
        # --two-way-only with no two-way scenes to score (before: ran, scoring none or two)
        ["--two-way-only", "--median", "-1"],
        ["--two-way-only", "--skip-scores"],
        ["--two-way-only", "--windows-only"],
    ],
)
def test_bad_arguments_stop_before_any_simulation(
    hc: ModuleType,
    argv: list[str],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setattr("sys.argv", ["highway_check.py", *argv])
    with pytest.raises(SystemExit) as exit_info:
        hc.main()
    assert exit_info.value.code == 2  # argparse's usage error
    assert argv[0] in capsys.readouterr().err
