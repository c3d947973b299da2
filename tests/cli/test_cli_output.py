"""What the CLI prints: unwrapped Markdown when piped, rich on a terminal, JSON, verbosity."""

from __future__ import annotations

import json
import logging
import warnings
from pathlib import Path

import polars as pl
import pytest
from rich.markup import escape
from rich.table import Table

from stylepredict.cli import main
from stylepredict.commands import _output
from stylepredict.ingest import inspect_log
from stylepredict.tracks import read_tracks

from .helpers import highway_tracks, write_log

LONG_ID = "agent-" + "x" * 150  # longer than any terminal: must survive a pipe untouched


def _table() -> Table:
    table = Table(title="[bold]styles[/]")
    table.add_column("agent")
    table.add_column(escape("SLE [m/s]"), justify="right")  # [s] alone is Rich markup
    table.add_row(LONG_ID, "1.5")
    table.add_row("b|c", "[red]2[/]")
    return table


def test_table_is_unwrapped_markdown_when_piped(capsys: pytest.CaptureFixture[str]) -> None:
    _output.print_table(_table())
    assert capsys.readouterr().out == (
        f"### styles\n\n| agent | SLE [m/s] |\n|---|---:|\n| {LONG_ID} | 1.5 |\n| b\\|c | 2 |\n\n"
    )


def test_table_is_rich_on_a_terminal(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(_output, "stdout_is_terminal", lambda: True)
    _output.print_table(_table())
    out = capsys.readouterr().out
    assert "┃" in out or "│" in out  # box drawing: a rich table
    assert "|---|" not in out
    assert "SLE [m/s]" in out


def test_markdown_as_is_when_piped_rendered_on_a_terminal(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    text = f"## Table\n\n| id | n |\n|---|---:|\n| {LONG_ID} | 3 |\n"
    _output.print_markdown(text)
    assert capsys.readouterr().out == text
    monkeypatch.setattr(_output, "stdout_is_terminal", lambda: True)
    _output.print_markdown(text)
    out = capsys.readouterr().out
    assert "|---|" not in out and "Table" in out


def test_inspect_json_matches_the_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = write_log(tmp_path / "a.mcap", n_frames=12)
    assert main(["inspect", str(log), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    expected = inspect_log(log)
    assert [t["topic"] for t in payload["topics"]] == [t.topic for t in expected]
    by_topic = {t["topic"]: t for t in payload["topics"]}
    tracked = [t for t in expected if t.adapter]
    assert tracked and by_topic[tracked[0].topic]["messages"] == 12  # one message per frame


def test_ingest_json_counts_what_was_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = write_log(tmp_path / "a.mcap", n_agents=5, n_frames=20)
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(log), "-o", str(out), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    tracks, _ = read_tracks(out)
    assert payload["rows"] == tracks.height == 100
    assert payload["agents"] == 5 and payload["frames"] == 20
    assert payload["files_failed"] == 0 and payload["output"] == str(out)


def test_features_json_is_the_only_stdout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tracks = tmp_path / "tracks.parquet"
    from stylepredict.tracks import write_tracks

    write_tracks(highway_tracks(n_agents=6, n_frames=40), tracks)
    out = tmp_path / "features.parquet"
    assert main(["features", str(tracks), "-o", str(out), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)  # fails on anything but one JSON document
    written = pl.read_parquet(out)
    assert payload["agents"] == written.height == 6
    assert payload["params"]["radius"] == 20.0 and payload["alpha"]["window"] == 15
    by_agent = {r["agent_id"]: r for r in payload["features"]}
    for row in written.iter_rows(named=True):
        assert by_agent[row["agent_id"]]["degree_rate"] == pytest.approx(row["degree_rate"])


def test_jsonable_makes_strict_json() -> None:
    import numpy as np

    text = _output.dumps(
        {"a": float("nan"), "b": np.float32(1.5), "c": Path("/x"), "d": np.arange(2)}
    )
    assert json.loads(text) == {"a": None, "b": 1.5, "c": "/x", "d": [0, 1]}


def test_quiet_by_default_verbose_with_v(monkeypatch: pytest.MonkeyPatch) -> None:
    for key in _output.QUIET_ENVIRONMENT:
        monkeypatch.delenv(key, raising=False)
    with warnings.catch_warnings():
        _output.configure_verbosity(0)
        assert logging.getLogger("mlflow").level == logging.WARNING
        assert logging.getLogger("alembic").level == logging.WARNING
        with warnings.catch_warnings(record=True) as seen:
            warnings.warn("sklearn says", FutureWarning, stacklevel=1)
        assert seen == []
        import os

        assert os.environ["MLFLOW_LOGGING_LEVEL"] == "WARNING"
        assert os.environ["PREFECT_SERVER_ANALYTICS_ENABLED"] == "false"

        _output.configure_verbosity(1)
        assert logging.getLogger("mlflow").level == logging.INFO
        assert os.environ["MLFLOW_LOGGING_LEVEL"] == "INFO"
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("default")
            warnings.warn("sklearn says", FutureWarning, stacklevel=1)
        assert len(seen) == 1
    logging.getLogger("mlflow").setLevel(logging.NOTSET)


def test_v_flag_reaches_the_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = write_log(tmp_path / "a.mcap", n_frames=5)
    try:
        assert main(["-v", "inspect", str(log), "--json"]) == 0
        assert logging.getLogger("mlflow").level == logging.INFO
        assert main(["inspect", str(log), "--json"]) == 0
        assert logging.getLogger("mlflow").level == logging.WARNING
    finally:
        logging.getLogger("mlflow").setLevel(logging.NOTSET)
        warnings.resetwarnings()


def test_file_names_with_brackets_are_printed_as_they_are(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Rich read `[run]` in a path as markup and dropped it: a failed file `x[run]/[bad].mcap`
    was named `x/.mcap`, the one thing the line is for."""
    folder = tmp_path / "x[run]"
    folder.mkdir()
    good = write_log(folder / "good[1].mcap", n_frames=12)
    bad = folder / "[bad].mcap"
    bad.write_bytes(b"not a log")
    out = tmp_path / "o[1].parquet"
    assert main(["ingest", str(bad), str(good), "-o", str(out)]) == 2
    stdout, stderr = capsys.readouterr()
    (line,) = [x for x in stderr.splitlines() if x.startswith("  ") and "Error: " in x]
    assert line.split(": ", 1)[1].startswith(f"{bad}: "), line
    assert f"| output | {out} |" in stdout
    assert main(["inspect", str(good)]) == 0
    assert capsys.readouterr().out.startswith(f"### {good}\n")
