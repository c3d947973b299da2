"""The calibration loop's iterations are tracked in MLflow, one step per iteration."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest

from stylepredict.cli import main


def test_calibration_iterations_are_tracked(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    out = tmp_path / "calib.parquet"
    argv = ["simulate-calibrate", "--iterations", "2", "--episodes", "1", "-n", "3", "-l", "2"]
    assert main([*argv, "--duration", "5", "-o", str(out)]) == 0
    table = pl.read_parquet(out)
    client = MlflowClient(uri)
    experiment = client.get_experiment_by_name("stylepredict-calibration")
    assert experiment is not None
    (run,) = client.search_runs([experiment.experiment_id])
    history = client.get_metric_history(run.info.run_id, "loss")
    assert [m.step for m in history] == list(range(table.height))
    assert [m.value for m in history] == pytest.approx(table["loss"].to_list())
    assert run.data.params["target"] == "aggressive"
    assert run.data.metrics["best_loss"] == pytest.approx(min(table["loss"].to_list()))
