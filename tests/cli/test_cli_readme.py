"""The README's "Using it" examples: real commands and options, and they run as written."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from stylepredict.cli import build_command

ROOT = Path(__file__).parents[2]
README = ROOT / "README.md"
README_TIMEOUT_S = 900  # [s] the whole block; about five minutes on two busy cores


def _blocks() -> list[str]:
    text = README.read_text()
    section = text.split("## Using it", 1)[1].split("\n## ", 1)[0]
    parts = section.split("```bash\n")[1:]
    return [p.split("```", 1)[0] for p in parts]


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
    table = json.loads((tmp_path / "table_iv.json").read_text())
    assert sum(table["class_counts"].values()) > 0
    layout = json.loads((tmp_path / "layout.json").read_text())
    assert layout == json.loads((tmp_path / "run.styles.layout.json").read_text())
    assert (tmp_path / "tables" / "tables" / "tables.md").exists()
    assert (tmp_path / "nav-policy" / "policy.json").exists()
    assert "robustness" in proc.stdout
