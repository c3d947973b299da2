"""Training smoke test with real MLflow tracking (SQLite in a temporary folder)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stylepredict.nav.errors import NavConfigError
from stylepredict.nav.policy import load_policy
from stylepredict.nav.train import train_policy


def test_tiny_training_run_is_tracked_and_reloadable(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    result = train_policy(
        "gcn",
        "aggressive",
        5,
        "quick",
        seed=3,
        total_timesteps=300,
        out_dir=tmp_path / "policy",
        torch_threads=1,
        experiment="nav-test",
        log_every=3,
    )
    assert result.timesteps == 300
    assert len(result.episode_returns) >= 1
    assert sum(result.episode_lengths) <= 300

    import mlflow

    client = mlflow.MlflowClient()
    run = client.get_run(result.run_id)
    assert run.info.status == "FINISHED"
    assert run.data.params["policy"] == "gcn"
    assert run.data.params["traffic"] == "aggressive"
    assert run.data.params["preset.total_timesteps"] == "300"  # the effective value
    history = client.get_metric_history(result.run_id, "train/episode_return")
    assert [m.value for m in sorted(history, key=lambda m: m.step)] == pytest.approx(
        result.episode_returns, rel=1e-6
    )
    # the logged artifact is the saved policy and acts like the trained one
    local = mlflow.artifacts.download_artifacts(
        run_id=result.run_id, artifact_path="policy", dst_path=str(tmp_path / "dl")
    )
    loaded = load_policy(local)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(16, 10, 5)).astype(np.float32)
    obs[..., 0] = 1.0
    np.testing.assert_array_equal(loaded.q_values(obs), result.policy.q_values(obs))
    # its evaluation run states the steps it was trained with, not the preset's 8,000
    from stylepredict.nav.evaluate import evaluate_policy

    evaluated = evaluate_policy(local, episodes=1, experiment="nav-test")
    params = client.get_run(evaluated.run_id).data.params
    assert params["preset.total_timesteps"] == "300"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"policy": "cnn"}, "policy must be one of"),
        ({"traffic": "chaotic"}, "traffic must be one of"),
        ({"vehicles": 0}, "vehicles must be >= 1"),
        ({"preset": "huge"}, "preset must be one of"),
        ({"total_timesteps": 0}, "total_timesteps"),
        ({"aggressive_share": 1.5}, "aggressive_share"),
        ({"device": "tpu9"}, "bad device"),
    ],
)
def test_bad_options_fail_before_training(kwargs: dict, message: str) -> None:
    with pytest.raises(NavConfigError, match=message):
        train_policy(**{"track": False, **kwargs})
