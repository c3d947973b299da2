"""Shared pytest configuration."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

# Headless everywhere: highway-env / pygame must never open a window.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

from real_servers import servers  # noqa: F401  (the session's mlflow + prefect servers)


@pytest.fixture(scope="session", autouse=True)
def _session_folder(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Module and session fixtures run in a folder of the session's, not in the checkout."""
    start = Path.cwd()
    os.chdir(tmp_path_factory.mktemp("cwd"))
    yield
    os.chdir(start)


@pytest.fixture(autouse=True)
def _in_its_own_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every test runs in its own working folder (its ``tmp_path``): what a command writes
    to the working folder by default (MLflow's ``./mlruns`` beside a SQLite store elsewhere,
    ``mlflow.db``) lands there, not in the checkout or in another test's folder."""
    monkeypatch.chdir(tmp_path)
