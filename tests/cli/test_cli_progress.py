"""Progress callbacks behind the bars of ``evaluate``, ``nav train`` and ``tables``."""

from __future__ import annotations

import io
from pathlib import Path

import polars as pl
import pytest
from rich.console import Console

from stylepredict.commands import _output

from .helpers import highway_tracks


def test_compare_models_reports_every_row() -> None:
    from stylepredict.engine.features import run_engine
    from stylepredict.models.evaluation import compare_models

    tracks = pl.concat(
        [highway_tracks(n_agents=4, n_frames=30, episode_id=f"ep{k}", seed=k) for k in range(3)]
    )
    result = run_engine(tracks)
    keys = result.features.select("episode_id", "agent_id")
    labels = keys.with_columns(
        pl.Series("behavior", ["aggressive", "conservative"] * (keys.height // 2))
    )
    calls: list[tuple[int, int]] = []
    compare_models(
        result.features,
        labels,
        models=["lr"],
        n_splits=3,
        tune=False,
        permutation_rounds=5,
        progress=lambda done, total: calls.append((done, total)),
        references=False,
    )
    # one step per row scored (its folds, interval and permutation test): lr, then majority
    rows = len(calls)
    assert rows == 2  # lr and majority
    assert calls == [(k, rows) for k in range(1, rows + 1)]


def test_nav_train_reports_timesteps(tmp_path: Path) -> None:
    from stylepredict.nav.train import train_policy

    calls: list[tuple[int, int]] = []
    result = train_policy(
        "mlp",
        "default",
        3,
        "quick",
        0,
        out_dir=tmp_path / "policy",
        total_timesteps=40,
        track=False,
        progress=lambda done, total: calls.append((done, total)),
    )
    assert calls[-1] == (result.timesteps, 40)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)


def test_bar_shows_count_and_eta_on_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    buffer = io.StringIO()
    console = Console(file=buffer, force_terminal=True, width=120)
    monkeypatch.setattr(_output, "stderr_console", lambda: console)
    with _output.progress_bar("evaluate", None) as update:
        update(1, total=3)
        update(3, total=3, description="done")
    text = buffer.getvalue()
    assert "evaluate" in text and "3/3" in text and "ETA" in text


def test_bar_draws_nothing_when_not_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    buffer = io.StringIO()
    console = Console(file=buffer, force_terminal=False)
    monkeypatch.setattr(_output, "stderr_console", lambda: console)
    with _output.progress_bar("evaluate", 2) as update:
        update(2)
    assert buffer.getvalue() == ""
