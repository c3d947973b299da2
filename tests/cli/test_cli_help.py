"""Every command's --help shows its units, its defaults and an example; completion works."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from stylepredict.cli import build_command, main

UNIT = re.compile(r"\[[^\]\s]{1,12}\]")  # a unit in a help text: [m], [s], [Hz], [m/s] ...


def _leaf_commands(command: Any, path: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], Any]]:
    subs = getattr(command, "commands", None)
    if not subs:
        return [(path, command)]
    out = []
    for name, sub in sorted(subs.items()):
        out += _leaf_commands(sub, (*path, name))
    return out


LEAVES = _leaf_commands(build_command())


def test_every_area_has_commands() -> None:
    names = {" ".join(p) for p, _ in LEAVES}
    for expected in ("features", "evaluate", "annotate", "foxglove-layout", "nav train", "demo"):
        assert expected in names


def _help(path: tuple[str, ...], capsys: pytest.CaptureFixture[str]) -> str:
    assert main([*path, "--help"]) == 0
    return " ".join(capsys.readouterr().out.split())  # undo the panel's line wrapping


@pytest.mark.parametrize("path", [p for p, _ in LEAVES], ids=[" ".join(p) for p, _ in LEAVES])
def test_help_shows_units_defaults_and_an_example(
    path: tuple[str, ...], capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("COLUMNS", "400")  # one row per option: nothing split by wrapping
    command = dict(LEAVES)[path]
    text = _help(path, capsys)
    assert "Example: stylepredict " in text
    for param in command.params:
        help_text = getattr(param, "help", None) or ""
        # the source's help texts are escaped for Rich: unescape to compare
        for unit in UNIT.findall(help_text.replace("\\[", "[")):
            assert unit in text, f"{' '.join(path)} {param.name}: {unit} missing from --help"
        default = getattr(param, "default", None)
        shown = getattr(param, "show_default", None) is not False
        if (
            param.param_type_name == "option"
            and shown
            and default not in (None, False, [], ())
            and not getattr(param, "is_flag", False)
        ):
            assert f"[default: {_default_text(default)}" in text, (path, param.name)


def _default_text(default: Any) -> str:
    if isinstance(default, list | tuple):
        return ", ".join(str(v) for v in default)
    return str(default)


def test_units_are_not_eaten_as_markup(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("COLUMNS", "400")
    text = _help(("simulate",), capsys)
    assert "Episode length [s]." in text and "Integration rate [Hz]" in text


def test_shell_completion_completes_commands() -> None:
    env = {
        **os.environ,
        "PYTHONPATH": str(Path(__file__).parents[2]),
        "_STYLEPREDICT_COMPLETE": "complete_bash",
        "COMP_WORDS": "stylepredict simu",
        "COMP_CWORD": "1",
    }
    script = Path(sys.executable).with_name("stylepredict")
    proc = subprocess.run([str(script)], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert set(proc.stdout.split()) == {"simulate", "simulate-sweep", "simulate-calibrate"}


def test_install_completion_is_offered(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("COLUMNS", "400")
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "--install-completion" in out and "--verbose" in out
