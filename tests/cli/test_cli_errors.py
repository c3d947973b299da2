"""How the CLI fails: usage errors and missing inputs are one line on stderr and exit 2."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from stylepredict.cli import main

from .helpers import write_log

USAGE_ERRORS = [
    (["simulat"], "No such command 'simulat'"),
    (["nav", "trian"], "No such command 'trian'"),
    (["features", "--bogus"], "No such option: --bogus"),
    (["simulate", "--vehicles", "many", "-o", "x"], "'--vehicles'"),
    (["evaluate"], "Missing option '--tracks'"),
    (["inspect"], "Missing argument"),
    # out-of-range values refused before any work (they were tracebacks after it)
    (["tables", "--seed", "-1", "--no-mlflow"], "'--seed'"),
    (["sweep", "--seed", "-1"], "'--seed'"),
    (["evaluate", "--tracks", __file__, "--seed", "-1"], "'--seed'"),
    (["features", "t.parquet", "-o", "f.parquet", "--seed", "-2"], "'--seed'"),
    (["nav", "train", "--seed", "-1"], "'--seed'"),
    (["nav", "evaluate", "random", "--seed", "-5"], "'--seed'"),
    (["nav", "train", "--threads", "0"], "'--threads'"),
    (["evaluate", "--tracks", __file__, "--permutations", "-1"], "'--permutations'"),
    # a fit with no second derivative (every SIE 0) or fewer frames than coefficients
    (["features", __file__, "-o", "f.parquet", "--degree", "1"], "degree must be ≥ 2"),
    (["features", __file__, "-o", "f.parquet", "--window", "1"], "degree + 1 = 3 frames"),
    (["tables", "--preset", "test", "--no-mlflow", "--radius", "-5", "-o", "x"], "radius"),
    (["evaluate", "--tracks", __file__, "--labels", __file__, "--models", "lr,foo"], "'foo'"),
    (["evaluate", "--tracks", __file__, "--labels", __file__, "--pad", "-1"], "--pad"),
]


def _one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize(("argv", "expected"), USAGE_ERRORS)
def test_usage_error_is_one_line_and_exit_2(
    argv: list[str], expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert expected in _one_error_line(captured.err)
    assert captured.out == ""


def test_nav_out_that_is_a_file_is_refused_before_training(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    afile = tmp_path / "afile"
    afile.write_text("x")
    argv = ["nav", "train", "--timesteps", "10", "--no-track", "--out", str(afile)]
    assert main(argv) == 2
    assert "a file is there" in _one_error_line(capsys.readouterr().err)


def test_typo_suggests_the_command(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulat"]) == 2
    assert "Did you mean 'simulate'" in capsys.readouterr().err


def test_console_script_usage_error(tmp_path: Path) -> None:
    """The installed `stylepredict` script itself: no traceback, status 2."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}
    script = Path(sys.executable).with_name("stylepredict")
    for argv in (["simulat"], ["annotate", str(tmp_path / "nope.mcap"), "-o", "x.mcap"]):
        proc = subprocess.run(
            [str(script), *argv], capture_output=True, text=True, env=env, timeout=120
        )
        assert proc.returncode == 2, proc.stderr
        _one_error_line(proc.stderr)


def _missing_cases(tmp: Path) -> list[tuple[list[str], str]]:
    log = write_log(tmp / "ok.mcap")
    labels = tmp / "labels.csv"
    labels.write_text("agent_id,behavior\ncar0,aggressive\n")
    tracks = tmp / "tracks.parquet"
    from stylepredict.tracks import write_tracks

    from .helpers import highway_tracks

    write_tracks(highway_tracks(), tracks)
    nope = str(tmp / "nope.mcap")
    missing = str(tmp / "missing.parquet")
    out = str(tmp / "tables-out")
    return [
        (["inspect", nope], "nope.mcap"),
        (["ingest", str(log), nope, "-o", str(tmp / "t.parquet")], "nope.mcap"),
        (["centrality", missing, "-o", str(tmp / "c.parquet")], "missing.parquet"),
        (["features", missing, "-o", str(tmp / "f.parquet")], "missing.parquet"),
        (["evaluate", "--tracks", missing, "--labels", str(labels)], "missing.parquet"),
        (["evaluate", "--tracks", str(tracks), "--labels", str(tmp / "nolabels.csv")], "nolabels"),
        (
            ["evaluate", "--tracks", str(tracks), "--labels", str(tmp / "*.labels.parquet")],
            "matches no file",
        ),
        (
            ["evaluate", "--tracks", str(tracks), "--labels", str(labels), "--annotations", nope],
            "nope.mcap",
        ),
        (["annotate", nope, "-o", str(tmp / "a.mcap")], "nope.mcap"),
        (
            ["annotate", str(log), "-o", str(tmp / "a.mcap"), "--model", str(tmp / "m")],
            f"{tmp / 'm'}: no such folder",
        ),
        (["foxglove-layout", nope], "nope.mcap"),
        (["foxglove-layout", str(log)], "no stylepredict.annotate metadata"),
        (["tables", "--tracks", missing, "--labels", str(labels), "-o", out], "missing.parquet"),
        (["tables", "--nav", str(tmp / "no-nav"), "-o", out], "no-nav"),
        (["nav", "table", missing], "missing.parquet"),
        (["nav", "evaluate", str(tmp / "no-policy")], "no-policy"),
        (["ingest", str(log), "-o", str(tmp / "t.parquet"), "--mapping", missing], "missing"),
    ]


def test_missing_input_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cases = _missing_cases(tmp_path)  # writes the inputs that exist into tmp_path, the cwd
    before = set(Path.cwd().iterdir())
    for argv, name in cases:
        capsys.readouterr()
        assert main(argv) == 2, argv
        line = _one_error_line(capsys.readouterr().err)
        assert name in line, (argv, line)
    assert set(Path.cwd().iterdir()) == before  # a failed command leaves nothing behind
