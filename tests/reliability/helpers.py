"""Builders and runners shared by the fault suite (every input file is written by the test)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl

SCRIPT = Path(sys.executable).parent / "stylepredict"


def run_cli(
    *args: str | Path, timeout: float = 120, **kwargs: object
) -> subprocess.CompletedProcess[str]:
    """Run the installed console script as a user would (own process, real exit status)."""
    return subprocess.run(  # type: ignore[call-overload, no-any-return]
        [str(SCRIPT), *map(str, args)], capture_output=True, text=True, timeout=timeout, **kwargs
    )


def in_process(capsys: object, *args: str | Path) -> tuple[int, str, str]:
    """Run ``stylepredict.cli.main`` in this process; (exit status, stdout, stderr)."""
    from stylepredict.cli import main

    code = main([str(a) for a in args])
    out = capsys.readouterr()  # type: ignore[attr-defined]
    return code, out.out, out.err


def assert_one_line_error(stderr: str, *needles: str) -> None:
    """stderr holds no traceback and one ``error: ...`` line; every needle is in that line or,
    for ``ingest`` (which lists each failed input above its one error line), in the list."""
    assert "Traceback" not in stderr, stderr
    lines = stderr.splitlines()
    errors = [line for line in lines if line.startswith("error: ")]
    assert len(errors) == 1, stderr
    listed = [line for line in lines if line.startswith("  ")]
    for needle in needles:
        assert any(needle in line for line in [errors[0], *listed]), (needle, stderr)


def road_tracks(
    n_frames: int = 40, n_agents: int = 4, episode_id: str = "ep", rate: float = 10.0
) -> pl.DataFrame:
    """Plausible road traffic: straight lanes, 15-30 m/s, on a 10 Hz grid."""
    from stylepredict.tracks import conform_tracks

    rows = []
    for a in range(n_agents):
        v = 15.0 + 5.0 * (a % 4)  # 15-30 m/s
        for f in range(n_frames):
            rows.append(
                {
                    "episode_id": episode_id,
                    "frame": f,
                    "t": f / rate,
                    "agent_id": f"car{a}",
                    "x": float(v * f / rate + 8.0 * a),
                    "y": float(3.5 * (a % 3)),
                    "vx": v,
                    "vy": 0.0,
                    "agent_type": "car",
                    "lane": a % 3,
                }
            )
    return conform_tracks(pl.DataFrame(rows))


def tracks_csv(path: Path, frame: pl.DataFrame | None = None) -> Path:
    """Write tracks as the generic CSV (agent_id, t, x, y, vx, vy)."""
    df = road_tracks() if frame is None else frame
    df.select("episode_id", "agent_id", "t", "x", "y", "vx", "vy").write_csv(path)
    return path


def _rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)
