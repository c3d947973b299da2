"""Outputs never destroy inputs and never stay half-written; OS errors are one line.

Every case runs the command a user would run and checks the bytes on disk afterwards: the
input is unchanged, and the output is either complete or absent (no temporary file left).
"""

from __future__ import annotations

import hashlib
import os
import resource
import shutil
import subprocess
from pathlib import Path

import polars as pl
import pytest

from reliability.helpers import (
    assert_one_line_error,
    in_process,
    road_tracks,
    run_cli,
    tracks_csv,
)
from stylepredict.safeio import TMP_SUFFIX, OutputError, atomic_output, write_parquet
from stylepredict.tracks import write_tracks


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def leftovers(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.name.endswith(TMP_SUFFIX)]


@pytest.fixture()
def inputs(tmp_path: Path) -> dict[str, Path]:
    from stylepredict.ingest.writer import write_tracks_mcap

    tracks = road_tracks()
    return {
        "mcap": write_tracks_mcap(tracks, tmp_path / "log.mcap"),
        "parquet": write_tracks(tracks, tmp_path / "tracks.parquet"),
        "csv": tracks_csv(tmp_path / "tracks.csv"),
    }


OVER_INPUT = [
    ("ingest", "mcap", ["ingest", "{in}", "-o", "{in}"]),
    ("ingest-csv", "csv", ["ingest", "{in}", "-o", "{in}"]),
    ("features", "parquet", ["features", "{in}", "-o", "{in}", "-q"]),
    ("centrality", "parquet", ["centrality", "{in}", "-o", "{in}"]),
    (
        "features --styles",
        "parquet",
        ["features", "{in}", "-o", "{tmp}/f.parquet", "--styles", "{in}", "-q"],
    ),
    ("detect", "csv", ["detect", "{in}", "-o", "{in}"]),
    (
        "detect --plot",
        "csv",
        ["detect", "{in}", "-o", "{tmp}/f.parquet", "--references", "{in}", "--plot", "{in}"],
    ),
    (
        "detect --scores",
        "parquet",
        ["detect", "{in}", "-o", "{tmp}/f.parquet", "--references", "{in}", "--scores", "{in}"],
    ),
    (
        "detect --matches",
        "csv",
        ["detect", "{in}", "-o", "{tmp}/f.parquet", "--references", "{in}", "--matches", "{in}"],
    ),
]


@pytest.mark.parametrize(("name", "kind", "argv"), OVER_INPUT, ids=[c[0] for c in OVER_INPUT])
def test_output_over_input_is_refused(
    capsys: pytest.CaptureFixture[str],
    inputs: dict[str, Path],
    tmp_path: Path,
    name: str,
    kind: str,
    argv: list[str],
) -> None:
    src = inputs[kind]
    before = digest(src)
    args = [a.format(**{"in": src, "tmp": tmp_path}) for a in argv]
    code, _out, err = in_process(capsys, *args)
    assert code == 2
    assert_one_line_error(err, str(src), "overwrite the input")
    assert digest(src) == before
    assert not (tmp_path / "f.parquet").exists()  # refused before any work


@pytest.mark.parametrize("flag", ["--matches", "--scores", "--features"])
def test_detect_outputs_on_one_file_are_refused(
    capsys: pytest.CaptureFixture[str], inputs: dict[str, Path], tmp_path: Path, flag: str
) -> None:
    # before, -o e.parquet --matches e.parquet wrote the events, then the matches over them
    src = inputs["csv"]
    events = tmp_path / "sub" / ".." / "e.parquet"  # the same file under another spelling
    refs = tmp_path / "refs.csv"
    refs.write_text("episode_id,agent_id,t_cross\nep,car1,1.0\n")
    argv = ["detect", src, "-o", tmp_path / "e.parquet", "--references", refs, flag, events]
    (tmp_path / "sub").mkdir()
    code, _out, err = in_process(capsys, *argv)
    assert code == 2
    assert_one_line_error(err, f"{flag} {events}: the same file as -o")
    assert not (tmp_path / "e.parquet").exists()  # refused before any work
    # the control: another file for it is written
    argv[-1] = tmp_path / "other.out"
    code, _out, err = in_process(capsys, *argv)
    assert code == 0, err
    assert (tmp_path / "e.parquet").exists() and (tmp_path / "other.out").exists()


def test_outputs_that_are_one_file_under_two_names_are_refused(
    capsys: pytest.CaptureFixture[str], inputs: dict[str, Path], tmp_path: Path
) -> None:
    # features: --styles over -o (spelled with ..); detect: --features a hard link to -o's file
    src = inputs["parquet"]
    (tmp_path / "sub").mkdir()
    out = tmp_path / "f.parquet"
    styles = tmp_path / "sub" / ".." / "f.parquet"
    code, _o, err = in_process(capsys, "features", src, "-o", out, "--styles", styles, "-q")
    assert code == 2
    assert_one_line_error(err, f"--styles {styles}: the same file as -o")
    assert not out.exists()
    events, linked = tmp_path / "e.parquet", tmp_path / "sub" / "linked.parquet"
    events.write_bytes(b"old")
    os.link(events, linked)
    code, _o, err = in_process(capsys, "detect", inputs["csv"], "-o", events, "--features", linked)
    assert code == 2
    assert_one_line_error(err, f"--features {linked}: the same file as -o")
    assert events.read_bytes() == b"old"


def test_detect_plot_is_written_to_the_path_given(
    capsys: pytest.CaptureFixture[str], inputs: dict[str, Path], tmp_path: Path
) -> None:
    # before, a plot named without a suffix went to <name>.png (matplotlib's default), past
    # the check on <name>: `-o e.png --plot e` replaced the events with the plot
    refs = tmp_path / "refs.csv"
    refs.write_text("episode_id,agent_id,t_cross\nep,car1,1.0\n")
    events, plot = tmp_path / "e.png", tmp_path / "e"
    argv = ["detect", inputs["csv"], "-o", events, "--references", refs, "--plot", plot]
    code, _out, err = in_process(capsys, *argv)
    assert code == 0, err
    assert pl.read_parquet(events).columns[:2] == ["episode_id", "agent_id"]  # still the events
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    code, _out, err = in_process(capsys, *argv[:-1], events)  # the plot over the events: refused
    assert code == 2
    assert_one_line_error(err, "--plot", "the same file as -o")


@pytest.mark.parametrize("link", ["symlink", "hardlink", "dotdot"])
def test_output_aliasing_the_input_is_refused(
    capsys: pytest.CaptureFixture[str], inputs: dict[str, Path], tmp_path: Path, link: str
) -> None:
    src = inputs["mcap"]
    before = digest(src)
    (tmp_path / "sub").mkdir()
    out = tmp_path / "sub" / "out.parquet"
    if link == "symlink":
        out.symlink_to(src)
    elif link == "hardlink":
        os.link(src, out)
    else:
        out = tmp_path / "sub" / ".." / src.name
    code, _o, err = in_process(capsys, "ingest", src, "-o", out)
    assert code == 2
    assert_one_line_error(err, "overwrite the input")
    assert digest(src) == before


def test_output_symlink_to_another_file_is_followed(
    capsys: pytest.CaptureFixture[str], inputs: dict[str, Path], tmp_path: Path
) -> None:
    """A symlinked output that is not an input: the link stays, its target gets the tracks."""
    target = tmp_path / "real.parquet"
    target.write_bytes(b"old")
    link = tmp_path / "link.parquet"
    link.symlink_to(target)
    code, _o, err = in_process(capsys, "ingest", inputs["csv"], "-o", link)
    assert code == 0, err
    assert link.is_symlink()
    assert pl.read_parquet(target).height == road_tracks().height


def _name_too_long(tmp: Path) -> Path:
    return tmp / ("n" * 300 + ".parquet")


def _parent_is_file(tmp: Path) -> Path:
    (tmp / "plain").write_text("x")
    return tmp / "plain" / "out.parquet"


def _is_folder(tmp: Path) -> Path:
    (tmp / "folder.parquet").mkdir()
    return tmp / "folder.parquet"


def _unwritable(tmp: Path) -> Path:
    # /proc refuses new files even for root, unlike a chmod-ed folder
    return Path("/proc/self/out.parquet")


BAD_OUTPUTS = {
    "name-too-long": (_name_too_long, "File name too long"),
    "parent-is-file": (_parent_is_file, "Not a directory"),
    "output-is-folder": (_is_folder, "is a folder"),
    "unwritable-folder": (_unwritable, "cannot"),
}


@pytest.mark.parametrize("command", ["ingest", "features", "centrality"])
@pytest.mark.parametrize("case", sorted(BAD_OUTPUTS))
def test_os_errors_are_one_line(
    capsys: pytest.CaptureFixture[str],
    inputs: dict[str, Path],
    tmp_path: Path,
    command: str,
    case: str,
) -> None:
    make, reason = BAD_OUTPUTS[case]
    out = make(tmp_path)
    src = inputs["csv"] if command == "ingest" else inputs["parquet"]
    extra = ["-q"] if command == "features" else []
    code, _o, err = in_process(capsys, command, src, "-o", out, *extra)
    assert code == 2
    assert_one_line_error(err, reason)
    assert leftovers(tmp_path) == []


def _limit_file_size(limit_bytes: int):  # type: ignore[no-untyped-def]
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return apply


#: A file-size limit [bytes] smaller than every output of the commands below, larger than 0 so
#: the writer gets part way before the OS refuses (EFBIG, as a full disk gives ENOSPC).
FILE_LIMIT_BYTES = 2048


@pytest.mark.parametrize("command", ["ingest", "features", "centrality"])
def test_disk_full_mid_write_leaves_old_output_and_no_partial(
    inputs: dict[str, Path], tmp_path: Path, command: str
) -> None:
    out = tmp_path / "out" / "result.parquet"
    out.parent.mkdir()
    out.write_bytes(b"previous complete output")
    src = inputs["csv"] if command == "ingest" else inputs["parquet"]
    big = road_tracks(n_frames=400, n_agents=8)
    write_tracks(big, src) if src.suffix == ".parquet" else tracks_csv(src, big)
    extra = ["-q"] if command == "features" else []
    result = run_cli(command, src, "-o", out, *extra, preexec_fn=_limit_file_size(FILE_LIMIT_BYTES))
    assert result.returncode == 2, result.stderr
    assert_one_line_error(result.stderr, str(out), "File too large")
    assert out.read_bytes() == b"previous complete output"
    assert leftovers(tmp_path) == []


def _mount_tiny_tmpfs(where: Path) -> bool:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    where.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=16k", "tmpfs", str(where)], capture_output=True
    )
    return done.returncode == 0


def test_real_full_disk_on_tmpfs(inputs: dict[str, Path], tmp_path: Path) -> None:
    """ENOSPC from a real 16 KiB tmpfs (needs mount rights; the RLIMIT test covers the rest)."""
    mnt = tmp_path / "tiny"
    if not _mount_tiny_tmpfs(mnt):
        pytest.skip("cannot mount a tmpfs here (not root or no mount rights)")
    try:
        src = inputs["csv"]
        tracks_csv(src, road_tracks(n_frames=2000, n_agents=10))
        result = run_cli("ingest", src, "-o", mnt / "t.parquet")
        assert result.returncode == 2, result.stderr
        assert_one_line_error(result.stderr, "No space left on device")
        assert list(mnt.iterdir()) == []
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


def test_interrupted_writer_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "x.parquet"
    with pytest.raises(KeyboardInterrupt), atomic_output(out) as tmp:
        tmp.write_bytes(b"half")
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_write_parquet_round_trip_and_replaces_atomically(tmp_path: Path) -> None:
    out = tmp_path / "x.parquet"
    out.write_bytes(b"old")
    inode_before = out.stat().st_ino
    frame = road_tracks()
    write_parquet(frame, out, metadata={"k": "v"})
    assert pl.read_parquet(out).equals(frame)
    assert pl.read_parquet_metadata(out)["k"] == "v"
    assert out.stat().st_ino != inode_before  # a new file renamed in, not rewritten in place
    with pytest.raises(OutputError, match="overwrite the input"):
        write_parquet(frame, out, [out])
