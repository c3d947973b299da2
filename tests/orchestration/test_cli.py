"""Bad options of the orchestration commands fail fast: one line, exit 2, no server started."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import polars as pl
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
        # was a 100-line traceback from Prefect's Dask runner after 18 s
        (["pipeline", "x.mcap", "--dask-address", "foo"], "'foo' is no Dask scheduler address"),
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


def test_pipeline_names_an_unreachable_scheduler(tmp_path: Path) -> None:
    """A well-formed address with no scheduler: one line after the connect timeout (it was
    a 100-line traceback after Dask's own 30 s, twice)."""
    import os

    env = {**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"}
    proc = subprocess.run(
        [CLI, "pipeline", "x.mcap", "--dask-address", "tcp://127.0.0.1:1"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env=env,
        check=False,
    )
    assert proc.returncode == 2, proc.stderr[-3000:]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr[-3000:]
    assert lines[0].startswith("error: cannot reach the Dask scheduler at tcp://127.0.0.1:1")


def test_sweep_no_mlflow_writes_no_store_and_prints_the_table(tmp_path: Path) -> None:
    import os

    env = {
        k: v for k, v in os.environ.items() if k not in ("MLFLOW_TRACKING_URI", "PREFECT_API_URL")
    }
    env["PREFECT_HOME"] = str(tmp_path / "prefect-home")
    args = ["sweep", "--epsilon", "0", "--epsilon", "0.1", "--radius", "20", "--episodes", "2"]
    args += ["--vehicles", "6"]
    args += ["--duration", "8", "--no-mlflow", "--data-dir", str(tmp_path / "data")]
    proc = subprocess.run(
        [CLI, *args], capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "| epsilon | radius | window | style |" in proc.stdout  # the sweep table
    assert "| overall | all |" in proc.stdout
    assert "MLflow: off (--no-mlflow), nothing logged" in proc.stdout
    table = pl.read_parquet(tmp_path / "data" / "tables" / "robustness.parquet")
    # ε = 0.1 compared with ε = 0 on the maneuvers both scored; ε = 0 has nothing to pair with
    pooled = table.filter(pl.col("style") == "overall").sort("epsilon")
    assert pooled["n_paired"].to_list()[0] is None
    assert 0 < pooled["n_paired"].to_list()[1] <= pooled["n_scored"].min()
    assert pooled["delta_tde_s"].to_list()[1] == pytest.approx(
        pooled["tde_paired_s"][1] - pooled["tde_paired_clean_s"][1]
    )
    stores = [p for p in tmp_path.rglob("*") if p.name in ("mlflow.db", "mlruns")]
    assert not stores, stores
