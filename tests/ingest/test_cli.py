"""The `stylepredict ingest` and `stylepredict inspect` commands (through the real entry point)."""

from __future__ import annotations

from pathlib import Path

import pytest

from stylepredict.cli import main
from stylepredict.ingest import write_tracks_mcap
from stylepredict.tracks import read_episode_metadata, read_tracks

from .ingest_helpers import synthetic_tracks


def test_ingest_writes_parquet_and_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a = write_tracks_mcap(synthetic_tracks(episode_id="a"), tmp_path / "a.mcap")
    b = write_tracks_mcap(synthetic_tracks(episode_id="b", seed=2), tmp_path / "b.mcap")
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(a), str(b), "-o", str(out)]) == 0
    tracks, _ = read_tracks(out)
    assert set(tracks["episode_id"]) == {"a", "b"}
    assert {m.episode_id for m in read_episode_metadata(out)} == {"a", "b"}
    text = capsys.readouterr().out
    assert "episodes" in text and "nothing dropped" in text


def test_ingest_failures_listed_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = write_tracks_mcap(synthetic_tracks(n_frames=30), tmp_path / "good.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good.read_bytes()[:-200])
    out = tmp_path / "t.parquet"
    assert main(["ingest", str(good), str(cut), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "TruncatedLogError" in err and "cut.mcap" in err
    assert out.exists()  # the good file was still written


def test_inspect(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = write_tracks_mcap(synthetic_tracks(n_frames=9), tmp_path / "x.mcap")
    assert main(["inspect", str(p)]) == 0
    text = capsys.readouterr().out
    assert "ros2msg/cdr" in text and "9" in text
    assert main(["inspect", str(tmp_path / "missing.mcap")]) == 2


def test_ingest_names_a_tables_short_and_long_rows_and_writes_the_good_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A batch of tables: one good, one with a short row inside (polars padded it with nulls,
    and the generic CSV read agent_type as unknown), one with a row longer than its header
    (polars' error named no line). Each bad file is one line naming its file, line and field;
    the exit status is 2; the good file is written."""
    head = "episode_id,agent_id,t,x,y,agent_type"

    def table(episode: str) -> list[str]:
        rows = [
            f"{episode},{a},{f / 10:.1f},{f + 10 * (a == 'b')}.0,3.5,car"
            for f in range(1, 30)
            for a in "ab"
        ]
        return [head, *rows]

    good, short, long = tmp_path / "good.csv", tmp_path / "short.csv", tmp_path / "12345.csv"
    good.write_text("\n".join(table("good")) + "\n")
    lines = table("short")
    lines[9] = lines[9].removesuffix(",car")  # line 10: no agent_type
    short.write_text("\n".join(lines) + "\n")
    argo = ["TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME"] + [
        f"{315968386 + f / 10:.1f},{a},AV,{f + 10 * (a == 'b')},3.5,PIT"
        for f in range(1, 30)
        for a in "ab"
    ]
    argo[14] += ",PIT"  # line 15: one field too many
    long.write_text("\n".join(argo) + "\n")
    out = tmp_path / "t.parquet"
    assert main(["ingest", str(good), str(short), str(long), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    failed = [ln.strip() for ln in err.splitlines() if "short.csv" in ln or "12345.csv" in ln]
    assert len(failed) == 2, err
    assert failed[0].startswith("InvalidTracksError: file ") and "short.csv" in failed[0]
    assert "field 'agent_type': line 10: the row has 5 of the header's 6 fields" in failed[0]
    assert failed[1].startswith("DatasetFormatError: ") and "12345.csv: line 15: " in failed[1]
    assert "the row has 7 fields and the header 6" in failed[1]
    tracks, _ = read_tracks(out)  # the good file was still written
    assert set(tracks["episode_id"]) == {"good"}
