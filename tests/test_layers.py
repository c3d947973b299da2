"""The layering rule of docs/ARCHITECTURE.md, enforced: ``lint-imports`` (import-linter) checks
the contracts in pyproject.toml. Each rule is also shown to fail: a copy of the package with one
forbidden import added breaks the contract that names it."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _lint_imports(cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(cwd)}
    return subprocess.run(
        [str(BIN / "lint-imports"), "--no-cache", "--config", str(cwd / "pyproject.toml")],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_the_layering_rules_hold() -> None:
    run = _lint_imports(ROOT)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "0 broken" in run.stdout


@pytest.mark.parametrize(
    ("module", "line", "contract"),
    [
        (
            "stylepredict/engine/graph.py",
            "from stylepredict.report import tables as _tables",
            "Layers: an import only points down",
        ),
        (
            "stylepredict/engine/styles.py",
            "import mlflow as _mlflow",
            "Only stylepredict.tracking imports mlflow",
        ),
        (
            "stylepredict/models/linear.py",
            "import flows.nightly as _nightly",
            "The library never imports the flows",
        ),
        (
            "stylepredict/sim/batch.py",
            "import prefect as _prefect",
            "Only the flows import prefect",
        ),
        (
            "stylepredict/tracks/io.py",
            "from stylepredict.engine import graph as _graph",
            "Layers: an import only points down",
        ),
    ],
)
def test_a_forbidden_import_breaks_the_rules(
    tmp_path: Path, module: str, line: str, contract: str
) -> None:
    for folder in ("stylepredict", "flows"):
        shutil.copytree(
            ROOT / folder, tmp_path / folder, ignore=shutil.ignore_patterns("__pycache__")
        )
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tmp_path / module
    target.write_text(target.read_text() + f"\n{line}  # noqa\n")
    run = _lint_imports(tmp_path)
    assert run.returncode != 0, run.stdout
    broken = run.stdout.split("Broken contracts", 1)[-1]
    assert contract in broken, run.stdout


def test_the_readme_python_snippet_typechecks(tmp_path: Path) -> None:
    """The README's Python example passes mypy against the package (root functions are
    functions, not callable modules). Incremental, in the checkout's ``.mypy_cache``: after
    ``make typecheck`` only the snippet is checked afresh (31 s cold, 2 s warm)."""
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    assert blocks, "the README has no Python example"
    snippet = tmp_path / "readme_snippet.py"
    snippet.write_text("\n".join(blocks))
    run = subprocess.run(
        [
            str(BIN / "mypy"),
            "--config-file",
            str(ROOT / "pyproject.toml"),
            str(snippet),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stdout + run.stderr
