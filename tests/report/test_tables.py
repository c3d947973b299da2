"""``stylepredict tables`` end to end on the test preset, and same seed → same tables."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stylepredict.cli import main
from stylepredict.report.presets import Preset
from stylepredict.report.render import frames_equal
from stylepredict.report.tables import paper_tables

from .chromium import screenshot

# SPEC §11, typed in independently of the code's constants
SPEC_TABLE_II = {
    "density": [0.08, 0.15, 0.56, 0.79],
    "noise": [0.001, 0.001, 0.013, 0.050],
    "lanes": [0.10, 0.27, 0.53, 0.98],
}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tables")
    mp = pytest.MonkeyPatch()
    mp.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{out / 'mlflow.db'}")
    mp.chdir(out)
    try:
        assert main(["tables", "--preset", "test", "-o", str(out / "run"), "--seed", "3"]) == 0
    finally:
        mp.undo()
    return out


def test_tables_written_with_paper_values(run_dir: Path) -> None:
    tables = run_dir / "run" / "tables"
    for name in ("table_i", "table_ii", "table_iii", "table_iv"):
        assert (tables / f"{name}.csv").is_file() and (tables / f"{name}.md").is_file()
    assert "not run" in (tables / "table_v.md").read_text()  # never invented numbers
    t2 = pl.read_csv(tables / "table_ii.csv")
    for axis, paper in SPEC_TABLE_II.items():
        rows = t2.filter((pl.col("axis") == axis) & (pl.col("style") == "overall"))
        assert rows["paper_tde_s"].to_list() == pytest.approx(paper)
        assert rows["chance_random_s"].min() > 0
        assert rows["n_scored"].min() > 0
        assert all(v >= 0 and math.isfinite(v) for v in rows["tde_s"].to_list())
    t3 = pl.read_csv(tables / "table_iii.csv")
    assert t3.filter(pl.col("style") != "overall")["share"].sum() == pytest.approx(1.0)
    assert {"chance_random_s", "chance_centre_s", "chance_peer_s", "mean_signed_s"} <= set(
        t3.columns
    )
    t4 = pl.read_csv(tables / "table_iv.csv")
    majority = t4.filter(pl.col("model") == "majority")
    assert majority["weighted_accuracy_pct"][0] == pytest.approx(50.0)
    assert set(t4["model"]) >= {"lr", "svm", "dane", "cheung", "majority"}
    note = (tables / "table_iv.md").read_text()
    assert "not run in preset 'test': rnn, mlp" in note
    assert "grouped by episode" in note or "leave-one-episode-out" in note  # the splitter
    lr = t4.filter((pl.col("model") == "lr") & (pl.col("dataset") == "simulation")).row(
        0, named=True
    )
    assert lr["ci_low_pct"] <= lr["weighted_accuracy_pct"] <= lr["ci_high_pct"]
    assert lr["row"] == "StylePredict (centrality) + LR"
    assert {"ref_length", "ref_speed", "lr_kinematics"} <= set(t4["model"])
    assert {"lr_events", "lr_paper_events"} <= set(t4["model"])
    t3d = pl.read_csv(tables / "table_iii_detectors.csv")
    assert {"kinematic", "paper"} <= set(t3d["detector"])
    for row in t3d.iter_rows(named=True):
        assert 0 <= row["recall"] <= 1 and 0 <= row["recall_random"] <= 1
        assert row["n_reference"] > 0
    assert "simulation speed-matched" in set(t4["dataset"])
    t1 = pl.read_csv(tables / "table_i.csv")
    assert t1.height == 6 and t1["auc"].drop_nulls().len() == 6
    combined = (tables / "tables.md").read_text()
    assert combined.count("## Table") == 6


def test_tables_logged_to_mlflow(run_dir: Path) -> None:
    import mlflow

    client = mlflow.MlflowClient(tracking_uri=f"sqlite:///{run_dir / 'mlflow.db'}")
    exp = client.get_experiment_by_name("stylepredict-paper_tables")
    assert exp is not None
    runs = client.search_runs([exp.experiment_id])
    assert len(runs) == 1
    run = runs[0]
    assert run.data.params["seed"] == "3"
    assert any(k.startswith("table_ii.density") for k in run.data.metrics)
    arts = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"tables", "figures", "report"} <= arts
    figs = {a.path for a in client.list_artifacts(run.info.run_id, "figures")}
    assert any(p.endswith("fig3_centrality.png") for p in figs)
    # the condition numbers behind Fig. 5, the tables with their notes, and each TDE beside
    # its chance reference
    assert any(p.endswith("fig5_condition.csv") for p in figs)
    tables = {a.path for a in client.list_artifacts(run.info.run_id, "tables")}
    assert "tables/tables.md" in tables
    tde = [k for k in run.data.metrics if k.startswith("table_ii.") and k.endswith(".tde_s")]
    assert tde, "no TDE metric logged"
    for key in tde:
        assert key.removesuffix(".tde_s") + ".chance_random_s" in run.data.metrics, key


def test_figures_and_page(run_dir: Path) -> None:
    import matplotlib.image as mpimg

    figures = run_dir / "run" / "figures"
    for name in ("fig3_centrality.png", "fig4_tde.png", "fig5_condition.png"):
        img = mpimg.imread(figures / name)
        assert img.shape[0] > 300 and img.shape[1] > 500 and float(img.std()) > 0.05
    # Fig. 5's data: κ of the raw-time design matrix (frames 1..T) against numpy's own
    kappa = pl.read_csv(figures / "fig5_condition.csv")
    assert kappa.height >= 5
    for row in kappa.iter_rows(named=True):
        t = np.arange(1, row["window"] + 1, dtype=float)
        m = np.vander(t, row["degree"] + 1, increasing=True)
        assert row["kappa_raw"] == pytest.approx(np.linalg.cond(m), rel=1e-6)
    page = run_dir / "run" / "report.html"
    text = page.read_text()
    assert text.count("<table>") == 5 and text.count("<img ") == 3  # I, II, III, III detectors, IV
    shot = screenshot(page, run_dir / "page.png", run_dir / "profile", size="1280,3000")
    img = mpimg.imread(shot)[..., :3]
    assert float(img.std()) > 0.05
    blue_heading = (img[..., 2] > 0.35) & (img[..., 0] < 0.2) & (img[..., 1] < 0.3)
    assert blue_heading.sum() > 200  # the table headings rendered


def _tiny(models: tuple[str, ...]) -> Preset:
    return Preset(
        "tiny",
        episodes=2,  # grouped cross-validation needs two episodes
        duration=8.0,
        densities=(8,),
        lanes=(3,),
        epsilons=(1e-2,),
        default_vehicles=8,
        default_lanes=3,
        folds=2,
        tune=False,
        workers=1,
        models=models,
        permutation_rounds=0,
        n_bootstrap=200,
    )


def test_same_seed_same_tables(tmp_path: Path) -> None:
    tiny = _tiny(("lr", "mlp", "majority"))
    first = paper_tables(tmp_path / "a", tiny, seed=11)
    second = paper_tables(tmp_path / "b", tiny, seed=11)
    assert frames_equal(first.tables, second.tables) == []
    reference_rows = {"lr_centrality_kinematics", "lr_kinematics", "ref_length", "ref_speed"}
    reference_rows |= {"lr_events", "lr_paper_events"}
    reference_rows.add("dane_graph")  # listed as skipped: no edges without the dane model
    assert set(first.tables["table_iv"]["model"]) == {"lr", "mlp", "majority"} | reference_rows


@pytest.mark.slow
def test_same_seed_same_tables_every_model_and_seed_matters(tmp_path: Path) -> None:
    tiny = _tiny(("lr", "rnn", "svm", "mlp", "cheung", "majority"))
    first = paper_tables(tmp_path / "a", tiny, seed=11)
    second = paper_tables(tmp_path / "b", tiny, seed=11)
    assert frames_equal(first.tables, second.tables) == []
    third = paper_tables(tmp_path / "c", tiny, seed=12)
    assert "table_ii" in frames_equal(first.tables, third.tables)


@pytest.mark.integration
def test_tables_on_a_real_dask_cluster_are_byte_identical(run_dir: Path, tmp_path: Path) -> None:
    """``tables --dask-address``: a real scheduler and two worker processes on 127.0.0.1 run the
    episodes and the per-cell engine tasks; the tables equal the single-process run's bytes."""
    from distributed import Client
    from real_servers import dask_cluster

    from stylepredict.report.presets import get_preset

    test = get_preset("test")
    out = tmp_path / "dask-run"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    args = [str(Path(sys.executable).parent / "stylepredict"), "tables", "--preset", "test"]
    args += ["-o", str(out), "--seed", "3", "--no-mlflow"]
    with dask_cluster(tmp_path, 2) as cluster, Client(cluster["address"]) as client:
        client.get_task_stream()  # installs the scheduler's task-stream plugin
        start = time.time()
        done = subprocess.run(
            [*args, "--dask-address", cluster["address"]],
            env=env,
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=600,
        )
        stream = client.get_task_stream(start=start)
    assert done.returncode == 0, done.stderr[-3000:]

    ran = [(str(t["key"]), str(t["worker"])) for t in stream]
    assert {w for _, w in ran} <= cluster["workers"]
    episodes = [k for k, _ in ran if k.startswith("run_job")]
    cells = [k for k, _ in ran if k.startswith("cell_study")]
    assert len(episodes) == len(test.settings()) * test.episodes + test.speed_matched_episodes
    # one task per cell, one per noise level, one for the speed-matched cell
    assert len(cells) == len(test.settings()) + len(test.epsilons) + 1
    index = pl.read_parquet(out / "work" / "sim" / "episodes.parquet")
    assert set(index["worker"]) <= cluster["workers"]

    ours = sorted(p.name for p in (out / "tables").iterdir())
    reference = sorted(p.name for p in (run_dir / "run" / "tables").iterdir())
    assert ours == reference and "table_iv.csv" in ours
    for name in ours:
        assert (out / "tables" / name).read_bytes() == (
            run_dir / "run" / "tables" / name
        ).read_bytes(), name


def test_tables_with_a_bad_dask_address_exits_at_once(tmp_path: Path) -> None:
    """``--dask-address foo`` (no port): one error line, exit 2, and no 20 s wait in the
    ``__del__`` of a half-made ``distributed.Client`` with its traceback after the error."""
    args = [str(Path(sys.executable).parent / "stylepredict"), "tables", "--preset", "test"]
    args += ["-o", str(tmp_path / "out"), "--no-mlflow", "--dask-address", "foo"]
    start = time.monotonic()
    done = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    elapsed = time.monotonic() - start
    assert done.returncode == 2, done.stderr[-3000:]
    lines = done.stderr.strip().splitlines()
    assert lines == [
        "error: 'foo' is no Dask scheduler address: missing port number in address 'foo' "
        "(give tcp://host:port)"
    ], done.stderr[-3000:]
    assert elapsed < 15.0, f"took {elapsed:.1f} s to exit"  # the hang was 20 s after the error
