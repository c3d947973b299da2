"""The ``paper_tables`` flow on Prefect's temporary server, tracked to a SQLite MLflow store."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest

# ~30 CPU-s, but Prefect's server start makes it minutes on a busy machine
pytestmark = [pytest.mark.integration, pytest.mark.slow]

TINY = {
    "name": "tiny",
    "episodes": 1,
    "duration": 8.0,
    "densities": [8],
    "lanes": [3],
    "epsilons": [0.01],
    "default_vehicles": 8,
    "default_lanes": 3,
    "folds": 2,
    "tune": False,
    "workers": 1,
    "models": ["lr", "majority"],
}


def test_paper_tables_flow(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    monkeypatch.setenv("PREFECT_HOME", str(tmp_path / "prefect"))
    monkeypatch.setenv("PREFECT_LOCAL_STORAGE_PATH", str(tmp_path / "prefect" / "results"))
    from prefect.testing.utilities import prefect_test_harness

    from stylepredict.commands.flows import load_flows

    paper_tables_flow = load_flows("paper_tables").paper_tables_flow

    with prefect_test_harness(server_startup_timeout=120):
        state = paper_tables_flow(str(tmp_path / "out"), preset=TINY, seed=4, return_state=True)
        assert state.is_completed(), state.message
        out = state.result()
    assert Path(out["paths"]["page"]).is_file()
    t2 = pl.read_csv(out["paths"]["table_ii.csv"])
    # one pooled row per (axis, value), where the paper's number sits; the per-style rows
    # beside it (builders.table_ii) carry no paper number
    pooled = t2.filter(pl.col("style") == "overall")
    assert pooled["axis"].to_list() == ["density", "noise", "lanes"]
    # the paper's Table II gives ε = 0.01 (0.013 s) and neither 8 vehicles nor 3 lanes
    assert pooled["paper_tde_s"].to_list() == [None, 0.013, None]
    assert set(t2["axis"]) == {"density", "noise", "lanes"}
    assert t2.filter(pl.col("style") != "overall")["paper_tde_s"].is_null().all()
    import mlflow

    run = mlflow.MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}").get_run(
        out["mlflow"]["run_id"]
    )
    assert run.data.params["preset.name"] == "tiny"
