"""The README's "Using it" examples: real commands and options, and they run as written.

Every example of the section runs: the first block in order (``evaluate`` there registers the
champion in ``./mlflow.db``), then the scoring block — ``score`` as written with that champion,
``serve`` and ``deploy`` as written from a clean clone, where they stop with the documented
one-line refusal (``/data/incoming-logs`` does not exist; their real-server route is
``tests/orchestration/test_local_stack.py``) — and the Python block on the tracks it made."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import polars as pl
import pytest

from stylepredict.cli import build_command

ROOT = Path(__file__).parents[2]
README = ROOT / "README.md"
README_TIMEOUT_S = 900  # [s] the whole block; about five minutes on two busy cores


LONG_RUNNING = ("serve", "deploy")  # schedule runs until stopped; need a folder and servers


def _section() -> str:
    return README.read_text().split("## Using it", 1)[1].split("\n## ", 1)[0]


def _blocks(language: str = "bash") -> list[str]:
    parts = _section().split(f"```{language}\n")[1:]
    return [p.split("```", 1)[0] for p in parts]


def test_every_example_block_is_run() -> None:
    """The section has exactly the blocks the run test executes: two bash, one Python."""
    assert _section().count("```bash\n") == 2 == len(_blocks())
    assert _section().count("```python\n") == 1 == len(_blocks("python"))
    assert _section().count("```") == 2 * 3
    scoring = [words[0] for words in _commands(_blocks()[1])]
    assert "score" in scoring and set(scoring) <= {"score", *LONG_RUNNING}


def _commands(block: str) -> list[list[str]]:
    out = []
    for line in block.splitlines():
        words = shlex.split(line, comments=True)
        if words:
            assert words[0] == "stylepredict", line
            out.append(words[1:])
    return out


def test_readme_commands_and_options_exist() -> None:
    root = build_command()
    commands = [c for block in _blocks() for c in _commands(block)]
    assert len(commands) >= 10
    for words in commands:
        command, rest = root, list(words)
        while getattr(command, "commands", None):
            name = rest.pop(0)
            assert name in command.commands, f"README: no command {name!r} in {words}"
            command = command.commands[name]
        options = {o for p in command.params for o in (*p.opts, *p.secondary_opts)}
        for word in rest:
            if word.startswith("-") and word != "-":
                assert word.split("=")[0] in options, f"README: {words[0]} has no {word}"


@pytest.mark.slow
@pytest.mark.timeout(3 * README_TIMEOUT_S)  # both blocks and the Python one, on busy cores
def test_readme_examples_run_as_written(tmp_path: Path) -> None:
    block = _blocks()[0]
    env = {
        **os.environ,
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
        "PYTHONPATH": str(ROOT),
        "PREFECT_HOME": str(tmp_path / ".prefect"),  # this run's own temporary Prefect server
    }
    env.pop("MLFLOW_TRACKING_URI", None)  # SQLite in the working folder, as documented
    env.pop("PREFECT_API_URL", None)
    proc = subprocess.run(
        ["bash", "-euo", "pipefail", "-c", block],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=README_TIMEOUT_S,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    assert "as stylepredict-behavior@champion" in proc.stderr  # evaluate registered one
    for line in _blocks()[1].splitlines():
        words = shlex.split(line, comments=True)
        if not words:
            continue
        run = subprocess.run(
            ["bash", "-euo", "pipefail", "-c", line],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=README_TIMEOUT_S,
        )
        if words[1] in LONG_RUNNING:
            err = run.stderr.strip().splitlines()
            assert run.returncode == 2 and len(err) == 1, (line, run.stderr[-2000:])
            assert "/data/incoming-logs" in err[0] and "no such folder" in err[0], err
        else:
            assert run.returncode == 0, (line, run.stderr[-3000:])
    scores = pl.read_parquet(tmp_path / "scores.parquet")
    assert scores.height > 0 and scores["behavior"].null_count() == 0
    assert scores["p_aggressive"].is_between(0.0, 1.0).all()
    code = _blocks("python")[0]
    py = subprocess.run(
        [sys.executable, "-c", code + "\nprint(feats.height, events.height, cent.height)"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=README_TIMEOUT_S,
    )
    assert py.returncode == 0, py.stderr[-3000:]
    n_feats = int(py.stdout.split()[0])
    assert n_feats == pl.read_parquet(tmp_path / "features.parquet").height
    table = json.loads((tmp_path / "table_iv.json").read_text())
    assert sum(table["class_counts"].values()) > 0
    layout = json.loads((tmp_path / "layout.json").read_text())
    assert layout == json.loads((tmp_path / "run.styles.layout.json").read_text())
    assert (tmp_path / "tables" / "tables" / "tables.md").exists()
    assert (tmp_path / "nav-policy" / "policy.json").exists()
    assert "robustness" in proc.stdout
