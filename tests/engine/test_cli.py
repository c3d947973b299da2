"""The engine's CLI: ``stylepredict centrality`` and ``stylepredict features``.

Run through the installed console script in a subprocess, as a user would: good input writes
Parquet; bad input exits with status 2 and exactly one ``error: ...`` line on stderr, no
traceback.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from detect.scenes import as_ngsim_csv
from polars.testing import assert_frame_equal

from engine.strategies import moving_scene
from stylepredict.engine.centrality import centrality
from stylepredict.tracks import write_tracks

SCRIPT = Path(sys.executable).parent / "stylepredict"


def run(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(SCRIPT), *map(str, args)], capture_output=True, text=True, timeout=120
    )


def scene() -> pl.DataFrame:
    t = np.arange(40) / 10.0
    return moving_scene(
        {
            "a": (20.0 * t, np.zeros(40)),
            "b": (10.0 + 20.0 * t, np.full(40, 3.5)),
            "c": (-20.0 + 26.0 * t, np.zeros(40) + 7.0),
        },
        episode_id="ep",
    )


def assert_one_line_error(proc: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error:"), proc.stderr
    assert "Traceback" not in proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


@pytest.fixture(scope="module")
def tracks_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_tracks(scene(), tmp_path_factory.mktemp("cli") / "tracks.parquet")


def test_centrality_writes_parquet(tracks_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "c.parquet"
    proc = run("centrality", tracks_file, "-o", out, "--radius", "15")
    assert proc.returncode == 0, proc.stderr
    got = pl.read_parquet(out)
    want = centrality(pl.read_parquet(tracks_file), radius=15.0)
    assert_frame_equal(got.sort("frame", "agent_id"), want.sort("frame", "agent_id"))


def test_centrality_counts_agents_per_episode(tmp_path: Path) -> None:
    # two episodes with the same agent names: 6 agents, not 3
    two = pl.concat([scene(), scene().with_columns(pl.lit("ep2").alias("episode_id"))])
    path = write_tracks(two, tmp_path / "two.parquet")
    proc = run("centrality", path, "-o", tmp_path / "c.parquet")
    assert proc.returncode == 0, proc.stderr
    assert "(6 agents)" in proc.stdout, proc.stdout


def test_features_from_csv_writes_parquet(tmp_path: Path) -> None:
    csv = tmp_path / "drive.csv"
    scene().select(pl.col("agent_id").alias("track_id"), "t", "x", "y").write_csv(csv)
    out = tmp_path / "f.parquet"
    proc = run("features", csv, "-o", out, "--window", "9", "--alpha", "0.1", "-q")
    assert proc.returncode == 0, proc.stderr
    feats = pl.read_parquet(out)
    assert feats.height == 3
    assert feats["episode_id"].unique().to_list() == ["drive"]


def test_centrality_of_an_ngsim_table_is_in_metres(tmp_path: Path) -> None:
    # the NGSIM layout (feet) is converted as `ingest` converts it; read as the generic CSV
    # its 3.28 × longer distances would change who is within the radius
    t = np.arange(40) / 10.0
    # distinct speeds: degree counts slower neighbours, and equal speeds would tie on rounding
    tracks = moving_scene(
        {
            "a": (20.0 * t, np.zeros(40)),
            "b": (10.0 + 21.0 * t, np.full(40, 3.5)),
            "c": (-20.0 + 26.0 * t, np.zeros(40) + 7.0),
        },
        episode_id="ep",
    )
    src = as_ngsim_csv(tracks, tmp_path / "us101.csv")
    out = tmp_path / "c.parquet"
    proc = run("centrality", src, "-o", out, "--radius", "15")
    assert proc.returncode == 0, proc.stderr
    ids = {"1": "a", "2": "b", "3": "c"}  # as_ngsim_csv numbers the agents in sorted order
    got = pl.read_parquet(out).with_columns(pl.col("agent_id").replace_strict(ids))
    want = centrality(tracks, radius=15.0)
    assert want["degree"].max() > 0  # something the radius decides
    cols = ["frame", "agent_id", "degree", "closeness"]
    assert_frame_equal(
        got.select(cols).sort("frame", "agent_id"),
        want.select(cols).sort("frame", "agent_id"),
        check_dtypes=False,
        abs_tol=1e-6,
    )


def test_missing_file(tmp_path: Path) -> None:
    proc = run("centrality", tmp_path / "nope.parquet", "-o", tmp_path / "o.parquet")
    assert_one_line_error(proc, "nope.parquet")


def test_nan_positions(tmp_path: Path) -> None:
    bad = scene().with_columns(
        pl.when(pl.col("frame") == 3).then(float("nan")).otherwise(pl.col("x")).alias("x")
    )
    path = write_tracks(bad, tmp_path / "nan.parquet")
    for command in ("centrality", "features"):
        proc = run(command, path, "-o", tmp_path / "o.parquet")
        assert_one_line_error(proc, "nan.parquet", "'x'")


def test_csv_without_an_id_column(tmp_path: Path) -> None:
    csv = tmp_path / "noid.csv"
    scene().select("t", "x", "y").write_csv(csv)
    proc = run("features", csv, "-o", tmp_path / "o.parquet")
    assert_one_line_error(proc, "noid.csv", "agent_id")


@pytest.mark.parametrize("command", ["centrality", "features"])
def test_negative_radius(tracks_file: Path, tmp_path: Path, command: str) -> None:
    proc = run(command, tracks_file, "-o", tmp_path / "o.parquet", "--radius", "-3")
    assert_one_line_error(proc, "radius")
    assert not (tmp_path / "o.parquet").exists()


def test_bad_alpha(tracks_file: Path, tmp_path: Path) -> None:
    proc = run("features", tracks_file, "-o", tmp_path / "o.parquet", "--alpha", "lots")
    assert_one_line_error(proc, "alpha")
