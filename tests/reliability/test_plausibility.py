"""Implausible values are caught at the tracks boundary: bit flips in checksum-less logs,
absurd CSV values, null ids, time columns in the wrong unit.

The flip campaigns compare every kept value with an ingest of the undamaged file; a control
run with the checks switched off shows that the same flips do corrupt the tracks silently.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from reliability import faults
from reliability.helpers import assert_one_line_error, in_process, road_tracks, run_cli
from stylepredict.errors import ConfigError
from stylepredict.tracks.plausibility import (
    ImplausibleDataError,
    Limits,
    TimeUnitError,
    check_observations,
    check_time_unit,
    parse_limits,
    using_limits,
)

WRITERS = {
    "ros1-bag": faults.write_ros1_bag,
    "ros2-sqlite3": faults.write_sqlite3_bag,
    "mcap-no-crc": faults.write_mcap_without_crc,
}
#: Single-bit flips per format in the default run (exponent and sign bits).
RUNS = 24
_HUGE = 1e300
CHECKS_OFF = Limits(
    position_max_m=_HUGE,
    speed_max_mps=_HUGE,
    accel_max_mps2=_HUGE,
    jump_slack_m=_HUGE,
    velocity_slack_mps=_HUGE,
    position_slack_m=_HUGE,
)


@pytest.mark.parametrize("fmt", sorted(WRITERS))
def test_bit_flips_in_checksum_less_logs_are_never_silently_wrong(fmt: str, tmp_path: Path) -> None:
    counts = faults.campaign(WRITERS[fmt], tmp_path, RUNS, seed=11)
    assert counts["silently-wrong"] == 0, dict(counts)
    assert counts["caught"] + counts["clean-error"] >= RUNS // 3, dict(counts)


def test_control_the_same_flips_corrupt_tracks_without_the_checks(tmp_path: Path) -> None:
    with using_limits(CHECKS_OFF):
        counts = faults.campaign(faults.write_ros1_bag, tmp_path, RUNS, seed=11)
    assert counts["silently-wrong"] >= RUNS // 3, dict(counts)


def _raw(n_frames: int = 50, n_agents: int = 4, noise_m: float = 0.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    df = road_tracks(n_frames=n_frames, n_agents=n_agents)
    return df.with_columns(
        pl.col("x") + rng.normal(0, noise_m, df.height) if noise_m else pl.col("x"),
        pl.col("y") + rng.normal(0, noise_m, df.height) if noise_m else pl.col("y"),
    ).drop("frame")


def test_noisy_plausible_traffic_loses_nothing() -> None:
    """0.1 m position noise at 10 Hz (a good tracker) drops no sample."""
    raw = _raw(n_frames=300, n_agents=20, noise_m=0.1)
    res = check_observations(raw, file="f.csv")
    assert res.dropped == 0, res.warning
    assert res.frame.equals(raw)


@pytest.mark.parametrize("noise_m", [0.3, 0.5, 1.0])
def test_position_noise_of_a_poor_tracker_is_not_taken_for_spikes(noise_m: float) -> None:
    """Video tracking and GNSS give 0.3–1 m of position noise: kept whole, while a spike
    among it (here 12 noise scales) is still the one sample dropped."""
    raw = _raw(n_frames=300, n_agents=20, noise_m=noise_m)
    res = check_observations(raw, file="f.csv")
    assert res.dropped == 0, res.warning
    # the fixed 1 m slack alone drops the noise's tail, and from 0.4 m fails the whole file
    fixed = Limits(noise_factor=1e-9)
    if noise_m >= 0.4:
        with pytest.raises(ImplausibleDataError, match=r"more than 1\.00%"):
            check_observations(raw, file="f.csv", limits=fixed)
    else:
        assert check_observations(raw, file="f.csv", limits=fixed).dropped > 0
    scale = noise_m * np.sqrt(1.5)  # spread of a sample's deviation from its neighbours' path
    mask = (pl.col("agent_id") == "car3") & (pl.col("t") == 10.0)
    spike = raw.with_columns(
        pl.when(mask).then(pl.col("y") + 12 * scale).otherwise(pl.col("y")).alias("y")
    )
    res = check_observations(spike, file="f.csv")
    assert res.dropped == 1 and "'car3' t=10 s" in res.warning, res.warning
    assert res.frame.equals(raw.filter(~mask))


@pytest.mark.parametrize(
    ("frame_index", "col", "new", "reason"),
    [
        (20, "x", 8.7e21, "|position|"),
        (20, "y", 3.5 + 6.0, "path"),  # a 6 m spike: inside the speed bound, off the path
        (0, "x", -400.0, "x"),  # the first sample of the track
        (49, "y", 40.0, "y"),  # the last sample
        (20, "vx", 7.7e39, "speed"),
        (20, "vx", -15.0, "vx,vy"),  # a flipped sign: a velocity step
    ],
)
def test_the_bad_sample_and_only_it_is_dropped(
    frame_index: int, col: str, new: float, reason: str
) -> None:
    raw = _raw()
    agent = "car1"
    mask = (pl.col("agent_id") == agent) & (pl.col("t") == frame_index / 10.0)
    bad = raw.with_columns(pl.when(mask).then(pl.lit(new)).otherwise(pl.col(col)).alias(col))
    res = check_observations(bad, file="drive.bag", topic="/agents")
    assert res.dropped == 1, res.warning
    assert res.frame.equals(raw.filter(~mask))
    for needle in ("drive.bag", "/agents", "'car1'", reason):
        assert needle in res.warning, (needle, res.warning)


def test_strict_fails_on_the_first_and_the_threshold_fails_the_file() -> None:
    raw = _raw()
    mask = (pl.col("agent_id") == "car2") & (pl.col("t") == 1.0)
    bad = raw.with_columns(pl.when(mask).then(1e300).otherwise(pl.col("x")).alias("x"))
    with pytest.raises(ImplausibleDataError, match=r"--strict.*'car2'.*field x"):
        check_observations(bad, file="f", limits=Limits(strict=True))
    # 3 of 200 rows = 1.5 % > 1 %
    many = raw.with_columns(
        pl.when(pl.col("t").is_in([1.0, 2.0, 3.0]) & (pl.col("agent_id") == "car0"))
        .then(1e300)
        .otherwise(pl.col("x"))
        .alias("x")
    )
    with pytest.raises(ImplausibleDataError, match=r"3 of 200 samples \(1\.50%\)"):
        check_observations(many, file="f", limits=Limits(min_bad_rows=2))
    # the default floor: a file never fails for 10 flagged rows or fewer (dropped, warned)
    assert check_observations(many, file="f").dropped == 3
    assert check_observations(many, file="f", limits=Limits(max_bad_fraction=0.02)).dropped == 3


def test_parse_limits() -> None:
    lim = parse_limits(["speed_max_mps=120", "position-max-m=5e6"], strict=True)
    assert (lim.speed_max_mps, lim.position_max_m, lim.strict) == (120.0, 5e6, True)
    with pytest.raises(ConfigError, match="unknown limit"):
        parse_limits(["speed=1"])
    with pytest.raises(ConfigError, match="positive"):
        parse_limits(["speed_max_mps=-1"])


def _csv(path: Path, frame: pl.DataFrame) -> Path:
    frame.write_csv(path)
    return path


def test_absurd_csv_value_is_dropped_and_named(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    raw = _raw().select("episode_id", "agent_id", "t", "x", "y", "vx", "vy")
    bad = raw.with_columns(
        pl.when((pl.col("agent_id") == "car3") & (pl.col("t") == 2.0))
        .then(1e308)
        .otherwise(pl.col("x"))
        .alias("x")
    )
    src = _csv(tmp_path / "absurd.csv", bad)
    code, _out, err = in_process(capsys, "ingest", src, "-o", tmp_path / "t.parquet")
    assert code == 0, err
    assert "absurd.csv" in err and "'car3'" in err and "field x = 1e+308" in err
    tracks = pl.read_parquet(tmp_path / "t.parquet")
    assert tracks["x"].abs().max() < 1e4  # type: ignore[operator]
    code, _out, err = in_process(capsys, "ingest", src, "-o", tmp_path / "s.parquet", "--strict")
    assert code == 2
    assert "'car3'" in err and not (tmp_path / "s.parquet").exists()


def test_null_agent_ids_never_reach_features(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    raw = _raw(n_frames=200).select("episode_id", "agent_id", "t", "x", "y")
    bad = raw.with_columns(
        pl.when(pl.col("t") == 3.0).then(None).otherwise(pl.col("agent_id")).alias("agent_id")
    )
    src = _csv(tmp_path / "ids.csv", bad)
    code, _out, err = in_process(capsys, "features", src, "-o", tmp_path / "f.parquet", "-q")
    assert code == 0, err
    feats = pl.read_parquet(tmp_path / "f.parquet")
    assert feats["agent_id"].null_count() == 0
    assert sorted(feats["agent_id"].to_list()) == ["car0", "car1", "car2", "car3"]


def test_an_empty_episode_id_is_dropped_and_named_not_a_stray_episode(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    raw = _raw(n_frames=200).select("episode_id", "agent_id", "t", "x", "y")
    mask = (pl.col("t") == 3.0) & (pl.col("agent_id") == "car2")
    bad = raw.with_columns(
        pl.when(mask).then(None).otherwise(pl.col("episode_id")).alias("episode_id")
    )
    src = _csv(tmp_path / "eps.csv", bad)
    # before, the row became an episode of one agent, and the file failed for it
    code, _out, err = in_process(capsys, "centrality", src, "-o", tmp_path / "c.parquet")
    assert code == 0, err
    assert "'car2' t=3 s field episode_id (null episode id)" in err
    out = pl.read_parquet(tmp_path / "c.parquet")
    assert out["episode_id"].null_count() == 0 and out["episode_id"].n_unique() == 1


@pytest.mark.parametrize(("unit", "scale"), [("ms", 1e3), ("µs", 1e6), ("ns", 1e9)])
def test_time_in_the_wrong_unit_is_refused_with_a_hint(
    tmp_path: Path, unit: str, scale: float
) -> None:
    raw = _raw().select("episode_id", "agent_id", "t", "x", "y")
    stamped = raw.with_columns((pl.col("t") * scale + 1.7e9 * scale).cast(pl.Int64).alias("t"))
    src = _csv(tmp_path / f"t_{unit.replace('µ', 'u')}.csv", stamped)
    result = run_cli("features", src, "-o", tmp_path / "f.parquet", "-q")
    assert result.returncode == 2, result.stderr[-2000:]
    assert_one_line_error(result.stderr, src.name, f"looks like {unit}", "divide it by")
    with pytest.raises(TimeUnitError):
        check_time_unit(stamped, file="x")
    check_time_unit(raw)  # seconds pass


def test_raw_parquet_in_nanoseconds_is_refused(tmp_path: Path) -> None:
    from stylepredict.tracks import read_tracks

    raw = _raw().select("episode_id", "agent_id", "t", "x", "y")
    path = tmp_path / "raw.parquet"
    raw.with_columns((pl.col("t") * 1e9).alias("t")).write_parquet(path)
    with pytest.raises(TimeUnitError, match="looks like ns"):
        read_tracks(path)
    raw.write_parquet(path)
    assert read_tracks(path)[0].height == raw.height
