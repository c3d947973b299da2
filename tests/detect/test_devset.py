"""Development scenes: the augmentation keeps the geometry it claims and re-times the truth."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from detect.scenes import smooth_step
from stylepredict.detection.devset import AugmentParams, augment_episode
from stylepredict.errors import ConfigError

RATE = 10.0  # [Hz]
WIDTH = 4.0  # [m] the simulator's lane width


def _episode(duration: float = 20.0) -> tuple[pl.DataFrame, pl.DataFrame, float]:
    """Straight road, lane k at y = 4 k: 'lc' moves from lane 0 to 1 in 2 s from t = 9 s."""
    t = np.arange(round(duration * RATE) + 1) / RATE
    rows = []
    y_lc = WIDTH * smooth_step(t, 9.0, 2.0)
    for agent, x0, y in (("lc", 0.0, y_lc), ("k", 30.0, np.full(t.size, WIDTH))):
        lane = np.rint(y / WIDTH).astype(int)
        for i in range(t.size):
            rows.append(("ep", i, t[i], agent, x0 + 25.0 * t[i], float(y[i]), int(lane[i])))
    tracks = pl.DataFrame(
        rows, schema=["episode_id", "frame", "t", "agent_id", "x", "y", "lane"], orient="row"
    ).with_columns(pl.col("frame").cast(pl.Int32), pl.col("lane").cast(pl.Int16))
    refs = pl.DataFrame(
        [("ep", "lc", "lane_change", 10.0, 9.0, 11.0)],
        schema=["episode_id", "agent_id", "style", "t_ref", "t_start", "t_end"],
        orient="row",
    )
    return tracks, refs, 10.0  # the boundary y = 2 m is crossed half-way, at t = 10 s


def _fixed(**kw: object) -> AugmentParams:
    base: dict[str, object] = dict(
        lane_width_m=(4.5, 4.5),
        slow_s=(0.0, 0.0),
        offset_lanes=(0.0, 0.0),
        drift_m=(0.0, 0.0),
        speed_scale=(0.5, 0.5),
        scene_s=(100.0, 100.0),
        trim_s=0.0,
        straight_share=1.0,
        noise_m=(0.0, 0.0),
        turn_share=0.0,
    )
    base.update(kw)
    return AugmentParams(**base)  # type: ignore[arg-type]


def test_rigid_geometry_and_unchanged_crossing() -> None:
    tracks, refs, t_cross = _episode()
    out, new_refs, ambiguous = augment_episode(tracks, refs, np.random.default_rng(0), _fixed())
    assert new_refs["t_ref"].to_list() == pytest.approx([t_cross], abs=1e-9)
    assert ambiguous.height == 0
    # distances between the two agents at every frame: x scaled by 0.5, y by 4.5 / 4
    a = tracks.pivot(on="agent_id", index="frame", values=["x", "y"]).sort("frame")
    b = out.pivot(on="agent_id", index="frame", values=["x", "y"]).sort("frame")
    want = np.hypot(0.5 * (a["x_lc"] - a["x_k"]), 1.125 * (a["y_lc"] - a["y_k"]))
    got = np.hypot(b["x_lc"] - b["x_k"], b["y_lc"] - b["y_k"])
    assert np.allclose(got, want, atol=1e-9)
    assert out["vx"].null_count() == out.height


def test_off_centre_driver_crosses_earlier() -> None:
    # every agent 1 m to the left of its lane centre: the lane changer meets the boundary
    # y = 2 m when the half-cosine step has covered 1 m of its 4 m, 0.5 (1 − cos(π u)) = 1 / 4,
    # u = 1/3 of the way through the 2 s move that starts at 9 s
    tracks, refs, _ = _episode()
    params = _fixed(lane_width_m=(4.0, 4.0), offset_lanes=(0.25, 0.25))
    _, new_refs, _ = augment_episode(tracks, refs, np.random.default_rng(1), params)
    want = 9.0 + 2.0 / 3.0
    # linear interpolation between 10 Hz frames of a smooth curve: within 5 ms
    assert new_refs["t_ref"][0] == pytest.approx(want, abs=0.005)


def test_turners_keep_their_step_lengths_and_end_perpendicular() -> None:
    tracks, refs, _ = _episode(duration=30.0)
    params = _fixed(turn_share=1.0, turn_radius_m=(10.0, 10.0), speed_scale=(1.0, 1.0))
    out, _, _ = augment_episode(tracks, refs, np.random.default_rng(4), params)
    for agent in ("lc", "k"):
        a = tracks.filter(pl.col("agent_id") == agent).sort("t")
        b = out.filter(pl.col("agent_id") == agent).sort("t")
        step_a = np.hypot(np.diff(a["x"].to_numpy()), 1.125 * np.diff(a["y"].to_numpy()))
        step_b = np.hypot(np.diff(b["x"].to_numpy()), np.diff(b["y"].to_numpy()))
        assert np.allclose(step_a, step_b, atol=1e-9)
    # the keeper drives straight along x: first and last headings differ by 90°
    k = out.filter(pl.col("agent_id") == "k").sort("t")
    x, y = k["x"].to_numpy(), k["y"].to_numpy()
    h0 = np.array([x[1] - x[0], y[1] - y[0]])
    h1 = np.array([x[-1] - x[-2], y[-1] - y[-2]])
    cos = float(h0 @ h1 / np.linalg.norm(h0) / np.linalg.norm(h1))
    assert abs(cos) < 1e-6  # turned through 90°


def test_trimmed_crossing_becomes_ambiguous() -> None:
    tracks, refs, _ = _episode()
    cut = tracks.filter(pl.col("t") <= 9.8)
    _, new_refs, ambiguous = augment_episode(cut, refs, np.random.default_rng(0), _fixed())
    assert new_refs.height == 0
    assert ambiguous.height == 1


def test_scenes_are_cut_and_renamed() -> None:
    tracks, refs, _ = _episode()
    params = _fixed(scene_s=(6.0, 6.0))
    out, new_refs, _ = augment_episode(tracks, refs, np.random.default_rng(0), params)
    assert sorted(out["episode_id"].unique().to_list()) == ["ep#0", "ep#1", "ep#2", "ep#3"]
    assert new_refs["episode_id"].to_list() == ["ep#1"]


def test_one_episode_with_lanes_only() -> None:
    tracks, refs, _ = _episode()
    with pytest.raises(ConfigError, match="one episode"):
        augment_episode(
            pl.concat([tracks, tracks.with_columns(pl.lit("b").alias("episode_id"))]),
            refs,
            np.random.default_rng(0),
        )
    with pytest.raises(ConfigError, match="lane column"):
        augment_episode(tracks.drop("lane"), refs, np.random.default_rng(0))
