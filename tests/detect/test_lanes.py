"""The lane model learned from the traffic and the ``lanes`` detector, on hand-built scenes."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from detect.scenes import RATE, scene, smooth_step
from stylepredict.detection import detect
from stylepredict.detection import lanes as lanes_module
from stylepredict.detection.api import DetectParams
from stylepredict.detection.flow import FlowParams
from stylepredict.detection.lane_change import LaneChangeParams, TurnVeto, _held_stretches
from stylepredict.detection.lanes import LaneModelParams, Lanes, _phase_shift, lane_model
from stylepredict.detection.signals import compute_signals
from stylepredict.engine.noise import add_position_noise
from stylepredict.errors import ConfigError

T = np.arange(round(12.0 * RATE) + 1) / RATE


def _keepers(width: float, lanes: int = 3, offsets: tuple[float, ...] = (-0.2, 0.0, 0.2)) -> dict:
    """Lane keepers: per lane three vehicles slightly off its centre, spread along the road."""
    out = {}
    for k in range(lanes):
        for j, off in enumerate(offsets):
            out[f"k{k}{j}"] = (-30.0 + 22.0 * j + 7.0 * k, 14.0, k * width + off, None)
    return out


def _lane_changes(events: pl.DataFrame, agent: str) -> pl.DataFrame:
    return events.filter((pl.col("style") == "lane_change") & (pl.col("agent_id") == agent))


def _crossing(d0: float, move: float, t0: float, duration: float, boundary: float) -> float:
    """Where d0 + move · smooth_step(t) reaches ``boundary``: the half-cosine solved exactly."""
    share = (boundary - d0) / move
    return t0 + duration * math.acos(1.0 - 2.0 * share) / math.pi


def test_lane_model_finds_the_lanes_of_the_traffic() -> None:
    # three lanes of 3.6 m centred at 0, 3.6, 7.2 (left offsets): boundaries at 1.8 and 5.4
    tracks = scene(_keepers(3.6), angle=0.7, shift=(300.0, -120.0))
    model = lane_model(compute_signals(tracks))
    lanes = [ln for ln in model.lanes if ln.confident]
    assert len(lanes) == 1
    ln = lanes[0]
    assert ln.width == pytest.approx(3.6, abs=0.05)
    # offsets are about the group's mean, so compare the differences with the geometry
    assert np.allclose(np.diff(ln.centres), [3.6, 3.6], atol=0.05)
    assert np.allclose(np.diff(ln.boundaries), 3.6, atol=0.05)
    assert ln.resultant > 0.95


def test_lane_model_follows_a_curve() -> None:
    # the same lanes on an arc of 600 m: the reference line must take out the bend
    tracks = scene(_keepers(3.6), curve_radius=600.0)
    model = lane_model(compute_signals(tracks))
    (ln,) = [ln for ln in model.lanes if ln.confident]
    assert np.allclose(np.diff(ln.centres), [3.6, 3.6], atol=0.15)
    # every keeper (0.2 m or less off its lane's centre) stays within 0.35 m of the learned
    # centre over its whole track, which crosses 40° of the arc
    lane_of = [ln.lane_of(v) for v in model.d]
    assert None not in lane_of
    assert np.all(np.abs(model.d - ln.centres[np.array(lane_of)]) < 0.35)


def test_a_crossing_move_of_one_metre_from_next_to_the_boundary_is_found() -> None:
    # lanes of 3.5 m (centres 0, 3.5, 7): boundary at 1.75. The vehicle rides 0.7 m right of
    # it (d = 1.05) and moves 1.2 m left over 2 s, ending 0.5 m past it: the crossing is where
    # the half-cosine reaches 0.7 m of its 1.2 m
    width, d0, move, t0, dur = 3.5, 1.05, 1.2, 4.0, 2.0
    vehicles = _keepers(width)
    vehicles["lc"] = (5.0, 14.0, d0, move * smooth_step(T, t0, dur))
    tracks = scene(vehicles, angle=2.1)
    t_cross = _crossing(d0, move, t0, dur, 1.75)
    lc = _lane_changes(detect(tracks, detector="lanes"), "lc")
    assert lc.height == 1
    assert lc["direction"][0] == "left"
    assert lc["t"][0] == pytest.approx(t_cross, abs=0.1)
    # the check can fail: without the lanes, 1.2 m is below the displacement threshold
    assert _lane_changes(detect(tracks, detector="kinematic"), "lc").height == 0


def test_a_lane_change_is_timed_at_the_learned_boundary() -> None:
    # a full lane change from 0.8 m right of lane 0's centre (d = -0.8) to lane 1's centre: the
    # crossing of the boundary at 1.75 m comes late in the move, not half-way
    width, d0, move, t0, dur = 3.5, -0.8, 4.3, 3.0, 3.0
    vehicles = _keepers(width)
    vehicles["lc"] = (5.0, 14.0, d0, move * smooth_step(T, t0, dur))
    tracks = scene(vehicles)
    t_cross = _crossing(d0, move, t0, dur, 1.75)
    lc = _lane_changes(detect(tracks, detector="lanes"), "lc")
    assert lc.height == 1
    assert lc["t"][0] == pytest.approx(t_cross, abs=0.1)


@pytest.mark.parametrize("drift", [1.5, 1.8])
def test_drift_inside_a_wide_lane_is_no_lane_change(drift: float) -> None:
    # lanes of 4.5 m; the vehicle drifts from drift/2 right of lane 0's centre to drift/2 left
    # of it, inside the lane [−2.25, 2.25]
    width = 4.5
    vehicles = _keepers(width)
    vehicles["dr"] = (5.0, 14.0, -drift / 2, drift * smooth_step(T, 4.0, 1.5))
    tracks = scene(vehicles, angle=4.0)
    assert _lane_changes(detect(tracks, detector="lanes"), "dr").height == 0
    if drift >= 1.8:
        # the check can fail: the kinematic detector alone takes this move for a lane change
        assert _lane_changes(detect(tracks, detector="kinematic"), "dr").height == 1


def test_without_lane_structure_the_events_are_the_kinematic_ones() -> None:
    # vehicles at scattered offsets (no lattice of lane widths fits them) and one lane change
    offsets = [0.0, 1.3, 2.1, 4.6, 5.3, 6.9, 8.2, 9.9, 11.6]
    vehicles = {f"v{j}": (-40.0 + 9.0 * j, 14.0, off, None) for j, off in enumerate(offsets)}
    vehicles["lc"] = (0.0, 14.0, 3.0, 3.5 * smooth_step(T, 4.0, 2.5))
    tracks = scene(vehicles, angle=1.0)
    model = lane_model(compute_signals(tracks))
    assert not any(ln.confident for ln in model.lanes)
    lanes = detect(tracks, detector="lanes").drop("detector")
    kinematic = detect(tracks, detector="kinematic").drop("detector")
    assert lanes.height >= 1
    assert lanes.equals(kinematic)


@settings(max_examples=10, deadline=None)
@given(angle=st.floats(0.0, 2 * math.pi), dx=st.floats(-1e4, 1e4), dy=st.floats(-1e4, 1e4))
def test_lanes_detector_is_rotation_and_translation_invariant(
    angle: float, dx: float, dy: float
) -> None:
    vehicles = _keepers(3.5)
    vehicles["lc"] = (5.0, 14.0, 1.05, 1.2 * smooth_step(T, 4.0, 2.0))
    vehicles["lc2"] = (-20.0, 14.0, 7.0, -3.5 * smooth_step(T, 5.0, 3.0))
    ref = detect(scene(vehicles), detector="lanes")
    moved = detect(scene(vehicles, angle=angle, shift=(dx, dy)), detector="lanes")
    cols = ["agent_id", "style", "direction"]
    assert ref.select(cols).rows() == moved.select(cols).rows()
    assert np.allclose(ref["t"].to_numpy(), moved["t"].to_numpy(), atol=1e-6)


def test_lane_model_needs_offline_signals_and_good_parameters() -> None:
    tracks = scene(_keepers(3.5))
    with pytest.raises(ConfigError, match="offline"):
        lane_model(compute_signals(tracks, FlowParams(causal=True)))
    with pytest.raises(ConfigError, match="widths"):
        LaneModelParams(min_width_m=2.0, max_width_m=5.0).validate()
    with pytest.raises(ConfigError, match="min_resultant"):
        LaneModelParams(min_resultant=1.5).validate()
    with pytest.raises(ConfigError, match="hold_m"):
        LaneModelParams(hold_m=-0.5).validate()
    with pytest.raises(ConfigError, match=r"phase_window_m must be 0 \(off\) or ≥ 10 m"):
        LaneModelParams(phase_window_m=1e-3).validate()
    LaneModelParams(phase_window_m=0.0).validate()  # off
    with pytest.raises(ConfigError, match="hold_s"):
        detect(
            tracks, detector="lanes", params=DetectParams(lanes=LaneModelParams(hold_s=math.nan))
        )


def test_lane_model_follows_a_kilometre_of_curving_highway() -> None:
    # a highway-like stretch: five lanes of 3.7 m on 0.9 km of an arc of radius 1 km (the road
    # turns through 52°), 50 keepers spread along it. A slope fit of degree 2 leaves metres of
    # error across the stretch, and offsets across the group's axis instead of the road stretch
    # the lane spacing by 1 / cos toward the ends; both would blur the lattice
    width = 3.7
    vehicles: dict[str, tuple[float, float, float, np.ndarray | None]] = {
        f"k{k}{j}": (20.0 * j + 4.0 * k, 25.0, k * width + 0.15 * ((j % 3) - 1), None)
        for k in range(5)
        for j in range(0, 35, 5)
    }
    vehicles.update(
        {
            f"m{k}{j}": (20.0 * j + 4.0 * k, 25.0, k * width, None)
            for k in range(5)
            for j in (3, 17, 31)
        }
    )
    tracks = scene(vehicles, angle=2.1, shift=(-4_000.0, 900.0), curve_radius=1_000.0)
    model = lane_model(compute_signals(tracks))
    (ln,) = [ln for ln in model.lanes if ln.confident]
    assert ln.width == pytest.approx(width, abs=0.05)
    assert np.allclose(np.diff(ln.centres), width, atol=0.1)
    lane_of = np.array([ln.lane_of(v) for v in model.d])
    assert None not in lane_of
    assert np.all(np.abs(model.d - ln.centres[lane_of.astype(int)]) < 0.35)


def test_the_lattice_phase_follows_a_slow_drift_along_the_road() -> None:
    # steady rows of four lanes of 3.6 m on 3 km of road whose lanes drift sideways by
    # 2.5 (s / 3 km)² m: more than half a lane, so the phases of the stretches must be unwrapped.
    # The phase found along the road is that drift up to a constant (the median is taken out)
    rng = np.random.default_rng(3)
    width, n = 3.6, 6000
    s = rng.uniform(0.0, 3000.0, n)
    run = (s // 250.0).astype(np.int64) * 4 + rng.integers(0, 4, n)  # runs of 250 m per lane
    lane = run % 4
    drift = 2.5 * (s / 3000.0) ** 2
    d = lane * width + drift + rng.normal(0.0, 0.15, n)
    _, counts = np.unique(run, return_counts=True)
    weight = 1.0 / counts[np.searchsorted(np.unique(run), run)]
    p = LaneModelParams(phase_window_m=200.0)
    shift = _phase_shift(s, d, weight, run, s, p)
    assert shift is not None
    inner = (s > 200.0) & (s < 2800.0)  # the ends are held constant beyond the last stretch
    err = (shift - drift)[inner]
    # a window's mean of the quadratic is off its centre by (2.5 / 3000²) · 200² / 3 = 0.004 m
    assert np.ptp(err) < 0.08
    # a road shorter than one stretch (runs of 30 m, 20 of them): every stretch holds the same
    # rows, so no correction
    short = s < 150.0
    s_short, lane_short = s[short], lane[short]
    run_short = (s_short // 30.0).astype(np.int64) * 4 + lane_short
    _, inverse, counts = np.unique(run_short, return_inverse=True, return_counts=True)
    w_short = 1.0 / counts[inverse]
    flat = _phase_shift(s_short, d[short], w_short, run_short, s_short, p)
    assert flat is not None and np.abs(flat).max() < 1e-9
    # too few runs for any stretch (five are needed): none
    few = run_short < 4  # the four runs of the first 30 m
    assert np.unique(run_short[few]).size < 5
    assert _phase_shift(s_short[few], d[short][few], w_short[few], run_short[few], s, p) is None


@pytest.mark.parametrize("passes", [1, lanes_module.PHASE_PASSES])
def test_the_lattice_width_is_taken_again_from_the_corrected_offsets(
    passes: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    # 20 km of 4 m lanes drifting 20 m sideways, lanes 0-2 occupied on the first half and 1-3
    # on the second. The width of the drifting offsets is 4.38 m; phases measured on it are
    # off by the width's error times the lane index, which jumps where the lanes change. The
    # width is then taken again from the corrected offsets: one pass leaves 4.12 m
    rng = np.random.default_rng(5)
    n = 40_000
    s = rng.uniform(0.0, 20_000.0, n)
    run = (s // 250.0).astype(np.int64) * 3 + rng.integers(0, 3, n)
    lane = run % 3 + (s > 10_000.0)
    drift = 20.0 * s / 20_000.0
    d = lane * 4.0 + drift + rng.normal(0.0, 0.15, n)
    _, inverse, counts = np.unique(run, return_inverse=True, return_counts=True)
    weight = 1.0 / counts[inverse]
    monkeypatch.setattr(lanes_module, "PHASE_PASSES", passes)
    p = LaneModelParams()
    shift = _phase_shift(s, d, weight, run, s, p)
    assert shift is not None
    ln = lanes_module._lanes(d - shift, weight, float(np.unique(run).size), p)
    if passes == 1:
        assert abs(ln.width - 4.0) > 0.08  # the control: the blurred width stays off
    else:
        assert ln.width == pytest.approx(4.0, abs=0.03)
        assert ln.resultant > 0.95
        inner = (s > 300.0) & (s < 19_700.0)
        assert np.ptp((shift - drift)[inner]) < 0.15


def _wandering_road(width: float) -> tuple[pl.DataFrame, float]:
    """Three lanes of ``width`` on 4 km of a road that wanders ±1.3 m sideways (a sine of
    2 km: no cubic slope follows it) with 30 keepers at 30 m/s, and agent ``lc``, 0.7 m right
    of the boundary, moving 1.2 m left over 2 s from t = 30 s (ending 0.5 m past it)."""
    t = np.arange(round(60.0 * RATE) + 1) / RATE
    vehicles: dict[str, tuple[float, float, np.ndarray]] = {
        f"k{k}{j}": (400.0 * j + 130.0 * k, k * width + 0.2 * ((j % 3) - 1), np.zeros_like(t))
        for k in range(3)
        for j in range(10)
    }
    d0, move = 0.5 * width - 0.7, 1.2
    vehicles["lc"] = (1500.0, d0, move * smooth_step(t, 30.0, 2.0))
    rows = []
    for agent, (s0, d, extra) in vehicles.items():
        x = s0 + 30.0 * t
        y = d + extra + 1.3 * np.sin(2.0 * np.pi * x / 2000.0)
        rows += [("ep", k, float(t[k]), agent, float(x[k]), float(y[k])) for k in range(len(t))]
    tracks = pl.DataFrame(
        rows, schema=["episode_id", "frame", "t", "agent_id", "x", "y"], orient="row"
    ).with_columns(pl.col("frame").cast(pl.Int32))
    return tracks, _crossing(d0, move, 30.0, 2.0, 0.5 * width)


def test_lanes_that_wander_along_a_long_road_are_followed() -> None:
    tracks, t_cross = _wandering_road(3.6)
    # one phase for the whole road: the wander blurs the lattice (not confident), and the
    # 1.2 m crossing move is below the kinematic detector's 1.5 m: no event at all
    flat = DetectParams(lanes=LaneModelParams(phase_window_m=0.0))
    (ln,) = lane_model(compute_signals(tracks), flat.lanes).lanes
    assert not ln.confident
    assert _lane_changes(detect(tracks, detector="lanes", params=flat), "lc").height == 0
    # the phase measured along the road (the default): the lanes are found, and the move is
    # one lane change at the crossing. The ±200 m windows average the sine's bend, which
    # leaves the learned boundary up to about 0.1 m off (0.12 s at this lateral speed)
    (ln,) = lane_model(compute_signals(tracks)).lanes
    assert ln.confident and ln.resultant > 0.8  # one phase for the road: about 0.2
    assert ln.width == pytest.approx(3.6, abs=0.05)
    events = detect(tracks, detector="lanes")
    lc = events.filter(pl.col("style") == "lane_change")
    assert lc.filter(pl.col("agent_id") != "lc").height == 0
    (t,) = _lane_changes(lc, "lc")["t"].to_list()
    assert t == pytest.approx(t_cross, abs=0.2)


SHIFT_AT_M, SHIFT_M = 400.0, 40.0  # [m] the lanes shift sideways over 400–440 m


def _shifted_road(shift: float) -> tuple[pl.DataFrame, dict[str, float]]:
    """800 m of three 3.7 m lanes that all shift ``shift`` to the left over 40 m at 400 m (a
    lane shift at roadworks, lanes that do not line up across an intersection), 42 keepers
    and 16 lane changers (lane 0 → 1 and 1 → 2, 4 s moves starting at 150–650 m). Returns the
    tracks and each lane change's crossing time."""
    width = 3.7
    rng = np.random.default_rng(0)
    t = np.arange(round(90.0 * RATE) + 1) / RATE
    paths: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    crossings: dict[str, float] = {}
    for lane in range(3):
        for j in range(14):
            s = (20.0 + lane) * (t - (2.0 * lane + 6.0 * j - 25.0))
            paths[f"k{lane}{j}"] = (s, lane * width + 0.15 * rng.standard_normal() + 0 * s)
    for k, (at, lane) in enumerate(
        (at, lane)
        for at in (150.0, 250.0, 330.0, 380.0, 420.0, 470.0, 550.0, 650.0)
        for lane in (0, 1)
    ):
        s = 21.0 * (t - 3.0 * k)
        t_start = 3.0 * k + at / 21.0
        paths[f"c{k}"] = (s, lane * width + width * smooth_step(t, t_start, 4.0))
        crossings[f"c{k}"] = t_start + 2.0
    frames = []
    for agent, (s, d) in paths.items():
        seen = (s >= 0.0) & (s <= 800.0)
        d = d + shift * smooth_step(s, SHIFT_AT_M, SHIFT_M)
        x, y = s[seen], d[seen]
        frames.append(
            pl.DataFrame(
                {
                    "episode_id": "shift",
                    "frame": np.flatnonzero(seen).astype(np.int32),
                    "t": t[seen],
                    "agent_id": agent,
                    "x": np.cos(0.5) * x - np.sin(0.5) * y,
                    "y": np.sin(0.5) * x + np.cos(0.5) * y,
                }
            )
        )
    return pl.concat(frames), crossings


def test_a_sharp_lane_shift_costs_timing_near_it_not_lane_changes() -> None:
    # the phase along the road is measured on ± 200 m stretches, so a shift of half a lane
    # over 40 m is smoothed: the lanes stay confident and every lane change is found within
    # 1 s, but those that cross within about 50 m of the shift are timed off by up to half a
    # second (docs/DETECTION.md, Limitations); without the shift every one is within 0.05 s
    for shift, near, far in ((0.0, 0.05, 0.05), (1.85, 0.7, 0.3)):
        tracks, crossings = _shifted_road(shift)
        (ln,) = lane_model(compute_signals(tracks)).lanes
        assert ln.confident, shift
        lc = detect(tracks, detector="lanes").filter(pl.col("style") == "lane_change")
        assert not lc.filter(pl.col("agent_id").str.starts_with("k")).height, shift
        for agent, t_cross in crossings.items():
            own = _lane_changes(lc, agent)
            assert own.height == 1, (shift, agent)
            assert own["direction"][0] == "left"
            crossing_at = 21.0 * (t_cross - 3.0 * int(agent[1:]))  # [m] along the road
            close = abs(crossing_at - (SHIFT_AT_M + 0.5 * SHIFT_M)) < 60.0
            assert own["t"][0] == pytest.approx(t_cross, abs=near if close else far), agent
    # the control: one phase for the road puts the lattice between the two sides, and lane
    # changes far from the shift are off by more than 0.3 s (up to 0.7 s)
    tracks, crossings = _shifted_road(1.85)
    flat = DetectParams(lanes=LaneModelParams(phase_window_m=0.0))
    lc = detect(tracks, detector="lanes", params=flat).filter(pl.col("style") == "lane_change")
    worst = max(abs(float(_lane_changes(lc, a)["t"][0]) - t) for a, t in crossings.items())
    assert worst > 0.5


def test_merges_from_an_auxiliary_lane_are_timed_at_the_crossing() -> None:
    # a highway on-ramp: three lanes of 3.7 m with 24 keepers; six vehicles come in from the
    # ramp 8 m to the right (tangent to the auxiliary lane after 100 m) and merge from the
    # auxiliary lane into the rightmost lane at different moments. Each merge is one left lane
    # change at the boundary crossing; no keeper has an event. (The ramp approach itself, 8 m
    # across at up to 9° off the flow, also gives an event near the track's start; not asserted.)
    width = 3.7
    t = np.arange(round(30.0 * RATE) + 1) / RATE
    vehicles: dict[str, tuple[float, float, float, np.ndarray | None]] = {
        f"k{k}{j}": (-200.0 + 60.0 * j + 13.0 * k, 22.0, k * width + 0.2 * ((j % 3) - 1), None)
        for k in range(3)
        for j in range(8)
    }
    crossings = {}
    for j in range(6):
        s0, v, t_merge = -150.0 + 50.0 * j, 20.0, 8.0 + 2.0 * j
        s = s0 + v * t
        approach = np.where(s < s0 + 100.0, -8.0 * (1.0 - (s - s0) / 100.0) ** 2, 0.0)
        vehicles[f"r{j}"] = (s0, v, -width, approach + width * smooth_step(t, t_merge, 3.0))
        crossings[f"r{j}"] = t_merge + 1.5
    tracks = scene(vehicles, duration=30.0, angle=1.1, shift=(500.0, -300.0))
    events = detect(tracks, detector="lanes", styles=("lane_change",))
    lc = events.filter(pl.col("style") == "lane_change")
    assert lc.filter(pl.col("agent_id").str.starts_with("k")).height == 0
    for agent, t_cross in crossings.items():
        own = _lane_changes(lc, agent).filter((pl.col("t") - t_cross).abs() <= 1.0)
        assert own.height == 1, agent
        assert own["t"][0] == pytest.approx(t_cross, abs=0.1)
        assert own["direction"][0] == "left"


def _lanes_without_flips() -> DetectParams:
    return DetectParams(lanes=LaneModelParams(hold_m=0.0))


def test_a_slow_lane_change_is_found_where_the_held_lane_changes() -> None:
    # lanes of 3.5 m; a vehicle moves from lane 0's centre to lane 1's over 28 s, at a peak
    # lateral speed of π · 3.5 / 56 ≈ 0.2 m/s, below the lateral-speed on-level: no move is
    # found, but its held lane changes, and the half-cosine crosses the boundary (1.75 m) at
    # its middle, t = 6 + 14 s
    t = np.arange(round(40.0 * RATE) + 1) / RATE
    vehicles = _keepers(3.5)
    vehicles["slow"] = (5.0, 14.0, 0.0, 3.5 * smooth_step(t, 6.0, 28.0))
    tracks = scene(vehicles, duration=40.0, angle=1.1, shift=(-80.0, 40.0))
    lc = _lane_changes(detect(tracks, detector="lanes"), "slow")
    assert lc.height == 1
    assert lc["direction"][0] == "left"
    assert lc["t"][0] == pytest.approx(20.0, abs=0.1)
    assert detect(tracks, detector="lanes").filter(pl.col("agent_id") != "slow").height == 0
    # the checks can fail: without the held lanes, or without lanes at all, nothing is found
    assert _lane_changes(detect(tracks, "lanes", params=_lanes_without_flips()), "slow").is_empty()
    assert _lane_changes(detect(tracks, detector="kinematic"), "slow").is_empty()


def test_a_lane_change_on_a_tight_curve_is_not_a_turn() -> None:
    # on an arc of 200 m at 14 m/s the road itself turns 24° over the ± 3 s turn span, more
    # than the 20° that makes a turn; the vehicle holds lane 0, then lane 1, driving along the
    # learned road (lane 0's centre to lane 1's in 3 s, crossing at the middle, t = 5.5 s)
    vehicles = _keepers(3.5)
    vehicles["lc"] = (5.0, 14.0, 0.0, 3.5 * smooth_step(T, 4.0, 3.0))
    tracks = scene(vehicles, curve_radius=200.0, angle=0.4)
    lc = _lane_changes(detect(tracks, detector="lanes"), "lc")
    assert lc.height == 1
    assert lc["t"][0] == pytest.approx(5.5, abs=0.1)
    # the check can fail: the moves' own decision vetoes it as a turn
    assert _lane_changes(detect(tracks, "lanes", params=_lanes_without_flips()), "lc").is_empty()


def test_a_turn_off_the_road_gives_no_lane_change() -> None:
    # a vehicle in lane 0 turns left through 90° on an arc of 25 m at 8 m/s (a turn at an
    # intersection) and drives on across the lanes: its offset crosses the learned
    # boundaries, but its heading leaves the road's
    keepers = scene(_keepers(3.5))
    v, t_turn, radius = 8.0, 3.0, 25.0
    phi = np.clip(v * (T - t_turn) / radius, 0.0, None)
    on_arc = np.minimum(phi, np.pi / 2)
    beyond = np.maximum(phi - np.pi / 2, 0.0) * radius  # straight on after the quarter circle
    x = -20.0 + v * np.minimum(T, t_turn) + radius * np.sin(on_arc)
    y = radius * (1.0 - np.cos(on_arc)) + beyond
    turner = keepers.filter(pl.col("agent_id") == "k00").with_columns(
        pl.lit("turn").alias("agent_id"), pl.Series("x", x), pl.Series("y", y)
    )
    tracks = pl.concat([keepers, turner])
    assert _lane_changes(detect(tracks, detector="lanes"), "turn").is_empty()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_under_position_noise_the_lane_change_is_found_once(seed: int) -> None:
    # σ = 0.3 m on every position (velocities from the noisy positions): one lane change at
    # the crossing (lane 0's centre to lane 1's in 2 s, crossing at t = 5 s), no keeper event
    vehicles = _keepers(3.5)
    vehicles["lc"] = (5.0, 14.0, 0.0, 3.5 * smooth_step(T, 4.0, 2.0))
    tracks = add_position_noise(scene(vehicles, angle=0.9), 0.3, seed=seed)
    lc = detect(tracks, detector="lanes").filter(pl.col("style") == "lane_change")
    assert lc["agent_id"].to_list() == ["lc"]
    assert lc["t"][0] == pytest.approx(5.0, abs=0.2)


def test_a_sharp_lane_change_in_slow_traffic_is_not_a_turn() -> None:
    # queue-speed traffic at 4 m/s; one vehicle changes lane in 1.5 s, at a peak lateral speed
    # of π · 3.5 / 3 ≈ 3.7 m/s, 42° off the flow (more than the 30° that makes a turn), as the
    # simulator's slow lane changes do; it holds lane 0, then lane 1, driving along the road:
    # one lane change at the crossing, the half-cosine's middle, t = 4 + 0.75 s
    vehicles = {
        f"k{k}{j}": (-12.0 + 9.0 * j + 3.0 * k, 4.0, k * 3.5 + off, None)
        for k in range(3)
        for j, off in enumerate((-0.2, 0.0, 0.2))
    }
    vehicles["lc"] = (4.5, 4.0, 0.0, 3.5 * smooth_step(T, 4.0, 1.5))
    tracks = scene(vehicles, angle=5.0)
    lc = _lane_changes(detect(tracks, detector="lanes"), "lc")
    assert lc.height == 1
    assert lc["t"][0] == pytest.approx(4.75, abs=0.1)
    # with the track ending 1.75 s after the crossing, the cut span cannot show the heading
    # return, and the moves' own decision vetoes it as a turn (its heading 42° off the flow);
    # the held lanes still find it
    cut = tracks.filter((pl.col("agent_id") != "lc") | (pl.col("t") <= 6.5))
    lc = _lane_changes(detect(cut, detector="lanes"), "lc")
    assert lc["t"].to_list() == pytest.approx([4.75], abs=0.1)
    assert _lane_changes(detect(cut, "lanes", params=_lanes_without_flips()), "lc").is_empty()


def _crawling_queue(mover: np.ndarray, t: np.ndarray, speed: float = 1.5) -> pl.DataFrame:
    """Three lanes of 3.5 m crawling at 1.5 m/s, 7 m apart, and ``crawl`` at ``speed`` [m/s]
    with the lane offset ``mover`` [m]."""
    vehicles: dict[str, tuple[float, float, float, np.ndarray | None]] = {
        f"k{k}{j}": (-20.0 + 7.0 * j + 2.0 * k, 1.5, k * 3.5 + off, None)
        for k in range(3)
        for j, off in enumerate((-0.2, 0.0, 0.2, -0.1, 0.1))
    }
    vehicles["crawl"] = (-2.0, speed, 0.0, mover)
    return scene(vehicles, duration=float(t[-1]), angle=2.2, shift=(40.0, -70.0))


def test_a_lane_change_at_a_crawl_is_found_and_a_queue_shuffle_is_not() -> None:
    # stop-and-go: everyone crawls at 1.5 m/s, below the 2 m/s minimum speed of a move; one
    # vehicle moves from lane 0's centre to lane 1's over 14 s (21 m along the road for 3.5 m
    # across: its chord runs 10° off the flow, 15° at the steepest), crossing at the
    # half-cosine's middle, t = 12 s
    t = np.arange(round(26.0 * RATE) + 1) / RATE
    tracks = _crawling_queue(3.5 * smooth_step(t, 5.0, 14.0), t)
    lc = _lane_changes(detect(tracks, detector="lanes"), "crawl")
    assert lc.height == 1
    assert lc["direction"][0] == "left"
    assert lc["t"][0] == pytest.approx(12.0, abs=0.1)
    assert detect(tracks, detector="lanes").filter(pl.col("agent_id") != "crawl").is_empty()
    # the check can fail: with no crawls, the minimum speed drops it
    no_crawl = DetectParams(lane_change=LaneChangeParams(crawl_course_deg=0.0))
    assert _lane_changes(detect(tracks, "lanes", params=no_crawl), "crawl").is_empty()
    # a vehicle of the queue that stands (0.2 m/s) while its position slides 3.5 m across over
    # 8 s (a tracker's drift, or a shuffle in the queue) is no lane change: it makes no
    # progress along the road
    tracks = _crawling_queue(3.5 * smooth_step(t, 9.0, 8.0), t, speed=0.2)
    assert _lane_changes(detect(tracks, detector="lanes"), "crawl").is_empty()
    # ... which it is without the minimum speed: the check can fail
    no_floor = DetectParams(lane_change=LaneChangeParams(min_speed=0.0))
    assert _lane_changes(detect(tracks, "lanes", params=no_floor), "crawl").height == 1


@pytest.mark.parametrize("speed", [-1.5, -0.6])
def test_a_vehicle_backing_across_the_lanes_is_no_lane_change(speed: float) -> None:
    # the crawl rule reads the chord's length, not its direction: a vehicle that backs up the
    # queue at 1.5 or 0.6 m/s while it moves a lane across (a driveway, a parking manoeuvre)
    # has its chord against the flow; no detector takes it for a lane change
    t = np.arange(round(26.0 * RATE) + 1) / RATE
    tracks = _crawling_queue(3.5 * smooth_step(t, 5.0, 14.0), t, speed=speed)
    for detector in ("lanes", "kinematic", "learned"):
        assert _lane_changes(detect(tracks, detector=detector), "crawl").is_empty(), detector
    # the check can fail: driven forward at 1.5 m/s the same move is one
    forward = _crawling_queue(3.5 * smooth_step(t, 5.0, 14.0), t, speed=1.5)
    for detector in ("lanes", "kinematic"):
        assert _lane_changes(detect(forward, detector=detector), "crawl").height == 1, detector


@pytest.mark.parametrize("duration", [3.0, 5.0, 8.0])
def test_a_steep_lane_change_at_a_crawl_keeps_its_traffic(duration: float) -> None:
    # the same crawl at 1.5 m/s, now steep: lane 0's centre to lane 1's over 3, 5 or 8 s (51°,
    # 36° and 25° off the flow at the steepest), crossing at the half-cosine's middle. Beyond
    # 20° off its heading a neighbour is other traffic; measured from the vehicle's own long
    # chord (± 3 s) its neighbours stay its traffic, and the flow stays on the road. (The 3 s
    # move is found either way, the 5 s one needs the crawl rule, the 8 s one the chord: see
    # the control below.)
    t = np.arange(round(26.0 * RATE) + 1) / RATE
    tracks = _crawling_queue(3.5 * smooth_step(t, 5.0, duration), t)
    events = detect(tracks, detector="lanes")
    lc = _lane_changes(events, "crawl")
    assert lc.height == 1
    assert lc["t"][0] == pytest.approx(5.0 + duration / 2, abs=0.1)
    assert (
        _lane_changes(events, "crawl").height
        == events.filter(pl.col("style") == "lane_change").height
    )


def test_measured_from_its_heading_a_steep_crawl_loses_its_traffic() -> None:
    # the control of the test above: the 8 s crawl with the neighbours' headings measured from
    # the vehicle's own heading (± 0.5 s). Its neighbours drop out of its traffic, its flow
    # follows its own chord, and across that flow it moves 1.8 m of its 3.5 m: no lane change
    # by either detector, although the lane model sees its offset cross the boundary
    t = np.arange(round(20.0 * RATE) + 1) / RATE
    tracks = _crawling_queue(3.5 * smooth_step(t, 5.0, 8.0), t)
    heading = FlowParams(chord_origin=False)
    signals = compute_signals(tracks, heading)
    model = lane_model(signals)
    own = np.flatnonzero(signals.table["agent_id"].to_numpy() == "crawl")
    assert model.d[own[0]] == pytest.approx(-3.5, abs=0.1)  # lane 0's centre ...
    assert model.d[own[-1]] == pytest.approx(0.0, abs=0.1)  # ... to lane 1's
    assert abs(float(signals.lateral[own[-1]] - signals.lateral[own[0]])) < 2.5
    for detector in ("lanes", "kinematic"):
        lost = detect(tracks, detector=detector, params=DetectParams(flow=heading))
        assert _lane_changes(lost, "crawl").is_empty()
        # with the chord as origin it is found, at the crossing (t = 9 s)
        found = _lane_changes(detect(tracks, detector=detector), "crawl")
        assert found["t"].to_list() == [pytest.approx(9.0, abs=0.1)]
    # ... and it moves the whole lane across its flow
    signals = compute_signals(tracks)
    assert float(signals.lateral[own[-1]] - signals.lateral[own[0]]) == pytest.approx(3.5, abs=0.3)


def test_a_slow_two_lane_change_to_the_right_is_two_lane_changes() -> None:
    # from lane 2's centre (d = 7) to lane 0's (d = 0) over 40 s, peak lateral speed
    # π · 7 / 80 ≈ 0.27 m/s, broken by no dip: the half-cosine reaches the boundaries at 5.25
    # and 1.75 m where its share is 1/4 and 3/4 of the move. At its lateral speed there
    # (0.24 m/s) a boundary learned 0.1 m off moves the time by 0.42 s: the tolerance is 0.1 m
    t = np.arange(round(60.0 * RATE) + 1) / RATE
    vehicles = _keepers(3.5, offsets=tuple(np.linspace(-0.2, 0.2, 8)))
    vehicles["slow"] = (5.0, 14.0, 7.0, -7.0 * smooth_step(t, 8.0, 40.0))
    tracks = scene(vehicles, duration=60.0, angle=-2.3)
    lc = _lane_changes(detect(tracks, detector="lanes"), "slow")
    expected = np.array([_crossing(7.0, -7.0, 8.0, 40.0, b) for b in (5.25, 1.75)])
    v_lat = 7.0 * np.pi / (2 * 40.0) * np.sin(np.pi * (expected - 8.0) / 40.0)
    assert lc["direction"].to_list() == ["right", "right"]
    assert np.all(np.abs(lc["t"].to_numpy() - expected) <= 0.1 / v_lat)
    assert _lane_changes(detect(tracks, "lanes", params=_lanes_without_flips()), "slow").is_empty()


def test_a_lane_change_that_rides_the_boundary_is_counted_once() -> None:
    # 0 → 2.0 m over 3–5 s (0.25 m past the boundary at 1.75: not held), a dip of 0.5 m and
    # back over 8.5–9.5 s, then on to lane 1's centre over 13–15 s: one lane change, at the
    # first crossing (the half-cosine reaches 1.75 of its 2.0 m), not a second one at the dip
    t = np.arange(round(18.0 * RATE) + 1) / RATE
    vehicles = _keepers(3.5)
    dip = 0.5 * (smooth_step(t, 8.5, 0.5) - smooth_step(t, 9.0, 0.5))
    path = 2.0 * smooth_step(t, 3.0, 2.0) - dip + 1.5 * smooth_step(t, 13.0, 2.0)
    vehicles["lc"] = (5.0, 14.0, 0.0, path)
    tracks = scene(vehicles, duration=18.0, angle=0.3)
    lc = _lane_changes(detect(tracks, detector="lanes"), "lc")
    assert lc.height == 1
    assert lc["t"][0] == pytest.approx(_crossing(0.0, 2.0, 3.0, 2.0, 1.75), abs=0.1)


def test_a_held_lane_is_driven_along_the_road() -> None:
    # lanes centred at 0 and 3.5 (boundaries -1.75, 1.75, 5.25); ten rows in lane 0, ten in
    # lane 1: held when the stretch's mean heading is within 10° of the road's, not at 30°
    ln = Lanes(np.array([0.0, 3.5]), np.array([-1.75, 1.75, 5.25]), 3.5, 0.9, 9.0, True)
    d = np.r_[np.zeros(10), np.full(10, 3.5)]
    along = np.r_[np.full(10, np.radians(4.0)), np.full(9, np.radians(-6.0)), np.nan]
    held = _held_stretches(d, along, ln, 0.5, np.radians(10.0), 3)
    assert held == [(0, 9, 0), (10, 19, 1)]
    turning = np.r_[np.zeros(10), np.full(10, np.radians(30.0))]
    assert _held_stretches(d, turning, ln, 0.5, np.radians(10.0), 3) == [(0, 9, 0)]
    # too short, or too near the boundary (1.75 ± 0.5), holds nothing
    assert _held_stretches(d[8:12], np.zeros(4), ln, 0.5, np.radians(10.0), 3) == []
    assert _held_stretches(np.full(5, 1.4), np.zeros(5), ln, 0.5, np.radians(10.0), 3) == []


def test_of_two_equal_blocks_of_lanes_the_busier_is_kept_in_either_handedness() -> None:
    # lanes at 0 and 3.6 m (two vehicles each), an empty lane at 7.2, lanes at 10.8 and 14.4
    # (five each): two blocks of two occupied lanes. The model keeps one block; the busier one,
    # and the same one on the mirrored road (a tie broken by position depended on handedness)
    vehicles = {}
    for k, (d, n) in enumerate(((0.0, 2), (3.6, 2), (10.8, 5), (14.4, 5))):
        for j in range(n):
            vehicles[f"k{k}{j}"] = (-40.0 + 17.0 * j + 5.0 * k, 14.0, d + 0.1 * (j % 2), None)
    tracks = scene(vehicles, angle=0.4)
    mirrored = tracks.with_columns(-pl.col("y"))
    busy = {a for a in vehicles if a[1] in "23"}
    for t in (tracks, mirrored):
        sig = compute_signals(t)
        model = lane_model(sig)
        (ln,) = [x for x in model.lanes if x.confident]
        assert len(ln.centres) == 2
        agents = sig.to_frame()["agent_id"].to_numpy()
        inside = (model.d >= ln.boundaries[0]) & (model.d <= ln.boundaries[-1])
        assert set(agents[inside]) == busy


def _slow_keepers(speed: float = 5.0) -> dict:
    """Three lanes of 3.5 m, three keepers each, at queue speed."""
    return {
        f"k{k}{j}": (-15.0 + 11.0 * j + 4.0 * k, speed, k * 3.5 + off, None)
        for k in range(3)
        for j, off in enumerate((-0.2, 0.0, 0.2))
    }


def _cross_street(x0: float, vehicles: int = 6, speed: float = 5.0) -> pl.DataFrame:
    """Vehicles driving across the road's direction (+y) at x = x0, one behind the other."""
    return pl.concat(
        [
            scene({f"x{j}": (-60.0 + 9.0 * j, speed, 0.0, None)}, angle=math.pi / 2).with_columns(
                pl.col("x") + x0
            )
            for j in range(vehicles)
        ]
    )


def _lane_change_seen_from_mid_move() -> tuple[pl.DataFrame, float]:
    """Keepers at 3.5 m/s and a vehicle whose track starts inside its lane change: lane 0's
    centre to lane 1's in 3 s from t = 2 s, at a peak lateral speed of π · 3.5 / 6 ≈
    1.8 m/s, 28° off the road; its track starts 1 m on the origin side of the boundary
    (d = 0.75 m, t ≈ 2.92 s, 23° off the road; the first 0.5 s average about 25°) and
    crosses it at the half-cosine's middle, t = 3.5 s."""
    vehicles = _slow_keepers(3.5)
    vehicles["lc"] = (4.0, 3.5, 0.0, 3.5 * smooth_step(T, 2.0, 3.0))
    tracks = scene(vehicles)
    t_start = _crossing(0.0, 3.5, 2.0, 3.0, 0.75)
    tracks = tracks.filter((pl.col("agent_id") != "lc") | (pl.col("t") >= t_start - 1e-9))
    return tracks, 3.5


def _rotated(tracks: pl.DataFrame, angle: float) -> pl.DataFrame:
    c, s = math.cos(angle), math.sin(angle)
    return tracks.with_columns(
        (c * pl.col("x") - s * pl.col("y")).alias("x"),
        (s * pl.col("x") + c * pl.col("y")).alias("y"),
    )


def test_a_lane_change_seen_from_mid_move_is_no_turn_on_a_road_without_crossing_traffic() -> None:
    # the track starts inside the move, so the ± 3 s turn span is cut there and its first
    # heading is the move's, about 25° off its last: a turn by the heading change alone. Without
    # crossing traffic in the scene the span is read against the learned road: both ends
    # stay in the group, within 30° of the road, so it is the lane change
    tracks, t_cross = _lane_change_seen_from_mid_move()
    for angle in (0.0, 2.3):
        lc = _lane_changes(detect(_rotated(tracks, angle), detector="lanes"), "lc")
        assert lc.height == 1
        assert lc["direction"][0] == "left"
        assert lc["t"][0] == pytest.approx(t_cross, abs=0.1)
    # the check can fail: the kinematic detector (no learned road) vetoes it as a turn
    assert _lane_changes(detect(tracks, detector="kinematic"), "lc").is_empty()


def test_with_crossing_traffic_a_move_cut_by_its_track_keeps_the_turn_veto() -> None:
    # the same scene with a cross street 200 m down the road: at an intersection a move cut
    # by the track is as often a turn as a lane change (the real dev set), so the heading
    # change decides as without lanes
    tracks, _ = _lane_change_seen_from_mid_move()
    crossed = pl.concat([tracks, _cross_street(200.0)])
    model = lane_model(compute_signals(crossed))
    assert model.crossing[model.key >= 0].all()
    assert _lane_changes(detect(crossed, detector="lanes"), "lc").is_empty()


def test_crossing_traffic_is_traffic_across_the_road_not_oncoming() -> None:
    keepers = scene(_keepers(3.5))
    oncoming = _rotated(scene(_keepers(3.5)), math.pi).with_columns(
        pl.col("y") - 20.0, ("o" + pl.col("agent_id")).alias("agent_id")
    )
    both = pl.concat([keepers, oncoming])
    model = lane_model(compute_signals(both))
    grouped = np.isfinite(model.road_heading)
    assert len(model.lanes) == 2 and grouped.all()
    assert not model.crossing.any()
    crossed = lane_model(compute_signals(pl.concat([both, _cross_street(250.0)])))
    assert len(crossed.lanes) == 3
    assert crossed.crossing[np.isfinite(crossed.road_heading)].all()


def test_a_turn_cut_by_its_track_is_still_a_turn() -> None:
    # a vehicle of lane 0 turns left on an arc of 25 m at 5 m/s and its track ends 45° into
    # the turn, 7 m across the road: the cut span's last heading is 45° off the learned road
    keepers = scene(_slow_keepers())
    v, t_turn, radius = 5.0, 3.0, 25.0
    t_end = t_turn + (math.pi / 4) * radius / v + 1e-9
    t = T[t_end >= T]
    phi = np.clip(v * (t - t_turn) / radius, 0.0, None)
    x = -10.0 + v * np.minimum(t, t_turn) + radius * np.sin(phi)
    y = radius * (1.0 - np.cos(phi))
    turner = (
        keepers.filter(pl.col("agent_id") == "k00")
        .head(t.size)
        .with_columns(pl.lit("turn").alias("agent_id"), pl.Series("x", x), pl.Series("y", y))
    )
    events = detect(pl.concat([keepers, turner]), detector="lanes")
    assert _lane_changes(events, "turn").is_empty()


def test_two_vehicles_across_the_road_are_crossing_traffic_one_is_not() -> None:
    # crossing traffic needs no lanes of its own: two vehicles driving across are enough (a
    # quiet side street); one is not (a vehicle that has turned off, a heading glitch)
    tracks, _ = _lane_change_seen_from_mid_move()
    for vehicles, crossing in ((2, True), (1, False)):
        crossed = pl.concat([tracks, _cross_street(200.0, vehicles=vehicles)])
        model = lane_model(compute_signals(crossed))
        assert len([ln for ln in model.lanes if ln.confident]) == 1
        assert bool(model.crossing[model.key >= 0].all()) is crossing
        found = _lane_changes(detect(crossed, detector="lanes"), "lc")
        assert found.height == (0 if crossing else 1)


def test_an_events_interval_holds_its_moment() -> None:
    # a learned boundary's crossing is searched 0.5 s (settle_s) beyond the move, so it can lie
    # before the move's first row (on the real dev set: USA_Lanker-2_11, vehicle 2823, t = 4.62
    # s against a move from 4.9 s): the event's interval is widened to hold its time
    from stylepredict.detection.lane_change import (
        LaneChangeParams,
        StretchRows,
        _Move,
        _move_event,
        _MoveFinder,
    )

    vehicles = _keepers(3.5)
    vehicles["lc"] = (5.0, 14.0, 0.0, 3.5 * smooth_step(T, 4.0, 2.0))
    signals = compute_signals(scene(vehicles))
    p = LaneChangeParams()
    rows = StretchRows.from_signals(signals, p)
    lc = np.flatnonzero(signals.table["agent_id"].to_numpy() == "lc")
    a, b = int(lc[45]), int(lc[55])  # the move's middle second, 4.5–5.5 s
    for t_cross, start, end in ((4.2, 4.2, 5.5), (5.0, 4.5, 5.5), (5.8, 4.5, 5.8)):
        event = _move_event(rows, _MoveFinder(rows, p), None, _Move(a, b, 1.0, False), p, t_cross)
        assert event is not None
        assert (event.t, event.t_start, event.t_end) == pytest.approx((t_cross, start, end))


def _veto_on_a_road(heading_deg: np.ndarray, key: np.ndarray) -> tuple[TurnVeto, Any]:
    """A ``TurnVeto`` over one row per heading (road along +x, every row on the road's group
    ``key``), and the road it reads: the parts of a ``LaneModel`` that ``_off_the_road`` uses."""
    veto = TurnVeto.__new__(TurnVeto)
    rad = np.radians(heading_deg)
    veto.hx, veto.hy = np.cos(rad), np.sin(rad)
    veto.rel_heading = np.zeros(rad.size)
    veto.max_turn, veto.max_rel = np.radians(20.0), np.radians(30.0)
    road = SimpleNamespace(key=key, road_heading=np.zeros(rad.size))
    return veto, road


@pytest.mark.parametrize("last", [False, True], ids=["first end", "last end"])
@pytest.mark.parametrize(
    ("off_deg", "inside", "turn"),
    [
        (25.0, True, False),  # inside the move a lane change's heading is off the road
        (25.0, False, True),  # outside it, more than max_turn (20°) off the road is a turn
        (15.0, False, False),
        (35.0, True, True),  # inside it, more than max_rel (30°) off the road is a turn
    ],
)
def test_a_cut_spans_ends_are_held_to_the_road_by_where_they_lie(
    off_deg: float, inside: bool, turn: bool, last: bool
) -> None:
    # ten rows, windows of five at each end: one end off_deg off the road, the other along it
    # and outside the move; each end is read with its own limit
    heading = np.r_[np.full(5, off_deg), np.zeros(5)]
    where = (inside, False)
    if last:
        heading, where = heading[::-1].copy(), (False, inside)
    veto, road = _veto_on_a_road(heading, np.zeros(10, dtype=np.int64))
    assert veto._off_the_road(road, 7 if not last else 2, (0, 9), 5, where) is turn


def test_a_cut_span_off_the_flow_at_its_row_is_a_turn() -> None:
    # both ends along the road, but the row itself drives 35° off the flow (max_rel: 30°)
    veto, road = _veto_on_a_road(np.zeros(10), np.zeros(10, dtype=np.int64))
    assert veto._off_the_road(road, 5, (0, 9), 5, (True, False)) is False
    veto.rel_heading[5] = np.radians(35.0)
    assert veto._off_the_road(road, 5, (0, 9), 5, (True, False)) is True


def test_a_span_that_starts_without_a_flow_direction_is_read_as_cut() -> None:
    # 31 rows at 10 Hz, the row k = 15 with a whole ± 1.5 s span (0..30), its heading 35° off
    # the flow (max_rel 30°) and back along it at both ends: a whole span shows the return, so
    # no turn. Where the first 4 rows have no flow direction (NaN, as a standstill gives), the
    # heading before the move is not seen: the span is cut, and 35° off the flow is a turn
    # (before, the span counted as whole from the rows it was given)
    n, k = 31, 15
    veto = TurnVeto.__new__(TurnVeto)
    veto.hx, veto.hy = np.ones(n), np.zeros(n)
    veto.ux, veto.uy = np.ones(n), np.zeros(n)
    veto.rel_heading = np.zeros(n)
    veto.rel_heading[k] = np.radians(35.0)
    veto.lo, veto.hi = np.zeros(n, dtype=np.int64), np.full(n, n - 1, dtype=np.int64)
    veto.edge = np.full(n, 5, dtype=np.int64)
    veto.half = np.full(n, 15, dtype=np.int64)
    veto.max_turn, veto.max_rel = np.radians(20.0), np.radians(30.0)
    veto.road = None
    assert veto.rejects(k) is False
    veto.ux[:4] = veto.uy[:4] = np.nan
    assert veto.rejects(k) is True
    veto.rel_heading[k] = np.radians(25.0)  # the control: within 30° it is no turn, cut or not
    assert veto.rejects(k) is False


def test_a_cut_span_whose_end_leaves_the_group_is_a_turn() -> None:
    # along the road at both ends, but the last window's rows lie in another group (or none)
    heading = np.zeros(10)
    for other in (1, -1):
        key = np.r_[np.zeros(8, dtype=np.int64), np.full(2, other)]
        veto, road = _veto_on_a_road(heading, key)
        assert veto._off_the_road(road, 2, (0, 9), 5, (True, False)) is True
    veto, road = _veto_on_a_road(heading, np.zeros(10, dtype=np.int64))
    assert veto._off_the_road(road, 2, (0, 9), 5, (True, False)) is False


def test_lane_of_is_the_clipped_searchsorted_of_the_boundaries_on_and_beside_each_one() -> None:
    bounds = np.array([-1.75, 1.1, 5.25, 8.9])
    ln = Lanes(np.array([-0.3, 3.2, 7.1]), bounds, 3.6, 0.9, 10.0, True)
    probes = [x for b in bounds for x in (np.nextafter(b, -np.inf), b, np.nextafter(b, np.inf))]
    probes += [0.0, 3.0, 7.0, -9.0, 20.0, math.nan, math.inf, -math.inf]
    for x in probes:
        inside = math.isfinite(x) and bounds[0] <= x <= bounds[-1]
        expected = int(np.clip(np.searchsorted(bounds, x) - 1, 0, 2)) if inside else None
        assert ln.lane_of(x) == expected, x
    # a float32 offset is read as the float64 it is, not compared in float32 (1.1f > 1.1)
    assert ln.lane_of(np.float32(1.1)) == 1  # type: ignore[arg-type]
