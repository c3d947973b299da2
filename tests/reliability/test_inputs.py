"""Inputs that used to hang, escape their folder or give a traceback now give one line.

FIFOs, bag folders whose ``metadata.yaml`` points outside, truncated MCAP files, one-class
labels; and valid input that used to be refused (CSV row order) or left raw (agent types).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import polars as pl
import pytest
import yaml

from reliability import faults
from reliability.helpers import assert_one_line_error, in_process, road_tracks, run_cli, tracks_csv
from stylepredict.ingest import TruncatedLogError, ingest_file
from stylepredict.ingest.preflight import UnsafeInputError


@pytest.mark.parametrize(
    "argv",
    [
        ["ingest", "{fifo}", "-o", "{tmp}/out.parquet"],
        ["inspect", "{fifo}"],
        ["features", "{csvfifo}", "-o", "{tmp}/f.parquet", "-q"],
    ],
    ids=["ingest", "inspect", "features"],
)
def test_fifo_is_refused_without_hanging(tmp_path: Path, argv: list[str]) -> None:
    fifo, csvfifo = tmp_path / "log.mcap", tmp_path / "tracks.csv"
    os.mkfifo(fifo)
    os.mkfifo(csvfifo)
    args = [a.format(fifo=fifo, csvfifo=csvfifo, tmp=tmp_path) for a in argv]
    result = run_cli(*args, timeout=60)  # a hang would raise TimeoutExpired
    assert result.returncode == 2, result.stderr
    assert_one_line_error(result.stderr, "FIFO")


def _bag(tmp_path: Path) -> Path:
    return faults.write_sqlite3_bag(tmp_path / "bag", faults.road_scene(n_frames=10))


def _point_metadata_at(folder: Path, name: str) -> None:
    meta = folder / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    info = doc["rosbag2_bagfile_information"]
    info["relative_file_paths"] = [name]
    for entry in info.get("files") or []:
        entry["path"] = name
    meta.write_text(yaml.safe_dump(doc))


@pytest.mark.parametrize("how", ["dotdot", "absolute", "symlink"])
def test_bag_metadata_cannot_point_outside_its_folder(tmp_path: Path, how: str) -> None:
    folder = _bag(tmp_path)
    (db3,) = folder.glob("*.db3")
    outside = tmp_path / "elsewhere" / "x.db3"
    outside.parent.mkdir()
    shutil.move(db3, outside)  # a readable bag, but outside the folder given
    if how == "dotdot":
        _point_metadata_at(folder, "../elsewhere/x.db3")
    elif how == "absolute":
        _point_metadata_at(folder, str(outside))
    else:
        (folder / "inner.db3").symlink_to(outside)
        _point_metadata_at(folder, "inner.db3")
    with pytest.raises(UnsafeInputError, match="outside the bag folder"):
        ingest_file(folder)
    result = run_cli("inspect", folder)
    assert result.returncode == 2
    assert_one_line_error(result.stderr, "metadata.yaml", "outside the bag folder")


def test_bag_folder_inside_is_still_read(tmp_path: Path) -> None:
    folder = _bag(tmp_path)
    assert ingest_file(folder).tracks.height == 10 * 5


def test_a_folder_that_is_no_bag_says_so(tmp_path: Path) -> None:
    # a highD folder passed whole: it is read as a ROS 2 bag, and the error says what to pass
    folder = tmp_path / "highd"
    folder.mkdir()
    (folder / "01_tracks.csv").write_text("frame,id,x,y,width,height,laneId\n")
    result = run_cli("detect", folder, "-o", tmp_path / "ev.parquet")
    assert result.returncode == 2
    assert_one_line_error(result.stderr, "no metadata.yaml", "01_tracks.csv")


def test_every_truncation_of_an_mcap_is_reported_as_truncation(tmp_path: Path) -> None:
    from stylepredict.ingest.writer import write_tracks_mcap

    full = write_tracks_mcap(road_tracks(n_frames=100), tmp_path / "f.mcap").read_bytes()
    step = max(1, len(full) // 60)
    kinds = set()
    for cut in range(9, len(full) - 1, step):
        path = tmp_path / f"cut{cut}.mcap"
        path.write_bytes(full[:cut])
        with pytest.raises(TruncatedLogError, match="truncated") as info:
            ingest_file(path)
        kinds.add(type(info.value).__name__)
        path.unlink()
    assert kinds == {"TruncatedLogError"}


def test_labels_with_one_class_is_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    tracks = tracks_csv(tmp_path / "t.csv")
    labels = tmp_path / "labels.csv"
    pl.DataFrame(
        {"agent_id": [f"car{i}" for i in range(4)], "behavior": ["aggressive"] * 4}
    ).write_csv(labels)
    code, _o, err = in_process(
        capsys,
        "evaluate",
        "--tracks",
        tracks,
        "--labels",
        labels,
        "--models",
        "lr",
        "--permutations",
        "0",
        "--folds",
        "2",
        "--no-tune",
        "--no-mlflow",
    )
    assert code == 2
    assert_one_line_error(err, "one class", "'aggressive'")


def test_csv_row_order_does_not_matter(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    table = road_tracks().select("episode_id", "agent_id", "t", "x", "y", "vx", "vy")
    table.write_csv(tmp_path / "sorted.csv")
    table.sample(fraction=1.0, shuffle=True, seed=4).write_csv(tmp_path / "shuffled.csv")
    for name in ("sorted", "shuffled"):
        code, _o, err = in_process(
            capsys, "ingest", tmp_path / f"{name}.csv", "-o", tmp_path / f"{name}.parquet"
        )
        assert code == 0, err
    a = pl.read_parquet(tmp_path / "sorted.parquet").drop("episode_id")
    b = pl.read_parquet(tmp_path / "shuffled.parquet").drop("episode_id")
    assert a.equals(b)


def test_agent_type_is_normalised(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    table = road_tracks().select("episode_id", "agent_id", "t", "x", "y")
    words = {"car0": "Cars", "car1": " TRUCK ", "car2": "buses", "car3": "spaceship"}
    table = table.with_columns(pl.col("agent_id").replace_strict(words).alias("agent_type"))
    table.write_csv(tmp_path / "typed.csv")
    code, _o, err = in_process(
        capsys, "ingest", tmp_path / "typed.csv", "-o", tmp_path / "o.parquet"
    )
    assert code == 0, err
    got = (
        pl.read_parquet(tmp_path / "o.parquet")
        .group_by("agent_id")
        .agg(pl.col("agent_type").unique())
        .sort("agent_id")
    )
    assert got["agent_type"].to_list() == [["car"], ["truck"], ["bus"], ["unknown"]]
