"""Fixtures of the live tests: a small log, and the ``stylepredict live`` process."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import polars as pl
import pytest

from stylepredict.ingest import write_tracks_mcap
from stylepredict.live.synthetic import ring_traffic

START_TIMEOUT_S = 60.0  # [s] a busy 2-core machine imports slowly


@pytest.fixture(scope="session")
def small_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, pl.DataFrame]:
    tracks = ring_traffic(n_agents=12, duration_s=6.0, seed=5, churn=0.3)
    path = tmp_path_factory.mktemp("live") / "ring.mcap"
    write_tracks_mcap(tracks, path)
    return path, tracks


def live_command() -> list[str]:
    exe = shutil.which("stylepredict")
    return [exe] if exe else [sys.executable, "-m", "stylepredict.cli"]


class LiveProcess:
    """``stylepredict live …`` in a subprocess; ``port`` read from its first output line."""

    def __init__(self, args: list[str]) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [*live_command(), "live", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        self.port: int | None = None
        self.lines: list[str] = []

    def wait_line(self, pattern: str, timeout: float = START_TIMEOUT_S) -> re.Match[str]:
        assert self.proc.stdout is not None
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.lines.append(line)
            m = re.search(pattern, line)
            if m:
                return m
        raise AssertionError(f"no line matching {pattern!r}: {self.lines} {self.stderr()}")

    def wait_port(self) -> int:
        self.port = int(self.wait_line(r"ws://127\.0\.0\.1:(\d+)").group(1))
        return self.port

    def finish(self, timeout: float = 120.0) -> tuple[int, str, str]:
        out, err = self.proc.communicate(timeout=timeout)
        return self.proc.returncode, "".join(self.lines) + out, err

    def stderr(self) -> str:
        if self.proc.poll() is None:
            return ""
        assert self.proc.stderr is not None
        return self.proc.stderr.read()

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture
def live_process() -> Iterator[type[LiveProcess]]:
    started: list[LiveProcess] = []

    class Tracked(LiveProcess):
        def __init__(self, args: list[str]) -> None:
            super().__init__(args)
            started.append(self)

    yield Tracked
    for p in started:
        p.kill()
