"""Fixtures of the orchestration tests: the real servers (``tests/real_servers.py``) as the
current Prefect and MLflow endpoints."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from real_servers import BIN, Server, free_port  # noqa: F401  (used by the tests here)


@pytest.fixture()
def on_servers(
    servers: dict[str, Server], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> Iterator[dict[str, Server]]:
    """Point Prefect and MLflow at the real servers and the data folder at ``tmp_path``."""
    from prefect.settings import PREFECT_API_URL, PREFECT_LOCAL_STORAGE_PATH, temporary_settings

    monkeypatch.setenv("MLFLOW_TRACKING_URI", servers["mlflow"].url)
    monkeypatch.setenv("PREFECT_API_URL", servers["prefect"].url)
    monkeypatch.setenv("STYLEPREDICT_DATA_DIR", str(tmp_path / "data"))
    with temporary_settings(
        updates={
            PREFECT_API_URL: servers["prefect"].url,
            PREFECT_LOCAL_STORAGE_PATH: str(tmp_path / "results"),
        }
    ):
        yield servers
