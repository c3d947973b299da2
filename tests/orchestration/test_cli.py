"""Bad options of the orchestration commands fail fast: one line, exit 2, no server started."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

CLI = str(Path(sys.executable).parent / "stylepredict")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["demo", "--episodes", "1"], "--episodes must be at least 2"),
        (["demo", "--aggressive-share", "0"], "--aggressive-share must be between 0 and 1"),
        (["demo", "--duration", "-3"], "duration must be > 0 s"),
        (["demo", "--folds", "1"], "--folds must be at least 2"),
        (["sweep", "--radius", "-1"], "radius must be a positive number"),
        (["sweep", "--epsilon", "-0.1"], "centrality_noise must be a finite number"),
        (["pipeline", "x.mcap", "--window", "4"], "window must be odd"),
    ],
)
def test_bad_options_fail_fast(tmp_path: Path, args: list[str], message: str) -> None:
    proc = subprocess.run(
        [CLI, *args, "--data-dir", str(tmp_path / "data")],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
        check=False,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "mlflow.db").exists()
