"""The pieces of a pipeline run and of the robustness sweep that the flows wire together
(``stylepredict.pipeline.run``, ``stylepredict.pipeline.sweep``), without servers."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest
from polars.testing import assert_frame_equal

from stylepredict.engine.noise import PAPER_EPSILONS
from stylepredict.errors import ConfigError
from stylepredict.evaluation.tde import PAIRED_COLUMNS, TDE_COLUMNS
from stylepredict.pipeline import run, sweep
from stylepredict.pipeline.study import kappa_table, paired_tde_metrics


def test_engine_params_default_to_kinematics_and_take_overrides() -> None:
    assert run.engine_params().kinematic_features is True
    chosen = run.engine_params({"radius": 12.5, "kinematic_features": False})
    assert chosen.radius == 12.5 and chosen.kinematic_features is False


def test_run_name_says_what_went_in() -> None:
    assert run.run_name(None, 4, 12, 0) == "pipeline sim 4×12 vehicles seed0"
    assert run.run_name(["/x/a.mcap"], 4, 12, 7) == "pipeline a.mcap seed7"
    assert run.run_name(["/x/a.mcap", "b.bag", "c"], 4, 12, 1) == "pipeline a.mcap +2 seed1"


def test_run_params_count_no_simulated_episodes_for_logs() -> None:
    engine = run.engine_params()
    simulated = run.run_params(engine, None, 4, 12, 3, 0.3, 30.0, 2, 3, None, 200)
    given = run.run_params(engine, ["a", "b"], 4, 12, 3, 0.3, 30.0, 2, 3, ["lr", "svm"], 0)
    assert simulated["simulation"]["episodes"] == 4 and simulated["inputs"] == 4
    assert simulated["models"] == "all"
    assert given["simulation"]["episodes"] == 0 and given["inputs"] == 2
    assert given["models"] == "lr,svm"
    assert given["engine"]["kinematic_features"] is True


def test_ingested_tracks_or_a_one_line_error_naming_the_first_failure() -> None:
    ok = {"ingested": [{"tracks": "t1.parquet"}, {"tracks": "t2.parquet"}], "failed": []}
    assert run.ingested_tracks(ok, 3) == ["t1.parquet", "t2.parquet"]
    bad = {"ingested": [], "failed": [("a.mcap", "a.mcap: no tracks topic")]}
    with pytest.raises(ConfigError, match=r"every input failed to ingest \(1\): a.mcap: no tracks"):
        run.ingested_tracks(bad, 1)


def test_kappa_tables_written_where_the_flow_reads_them(tmp_path: Path) -> None:
    engine = run.engine_params({"window": 9})
    table, path = run.kappa_tables([5, 15], engine, tmp_path)
    assert Path(path) == tmp_path / "tables" / "condition_numbers.parquet"
    assert table["window"].to_list() == [5, 9, 15]  # the engine's window joins the list
    assert_frame_equal(pl.read_parquet(path), table)
    assert_frame_equal(table, kappa_table([5, 15], engine))


def test_sweep_grid_defaults_and_order() -> None:
    eps, radii, windows, grid = sweep.sweep_grid(None, None, None)
    assert eps == [0.0, *PAPER_EPSILONS] and radii == [20.0] and windows == [15]
    assert grid == [(e, 20.0, 15) for e in eps]
    _, _, _, grid = sweep.sweep_grid([0.1], [10.0, 30.0], [9, 15])
    assert grid == [(0.1, 10.0, 9), (0.1, 10.0, 15), (0.1, 30.0, 9), (0.1, 30.0, 15)]
    assert sweep.sweep_grid([], None, None)[3] == []  # an explicit empty ε list stays empty


def test_point_params_and_rows() -> None:
    params = sweep.point_params((0.05, 12.0, 9), seed=4)
    assert (params.centrality_noise, params.radius, params.window, params.seed) == (
        0.05,
        12.0,
        9,
        4,
    )
    summary = pl.DataFrame({"abbreviation": ["ot", "all"], "mean_tde_s": [1.5, None]})
    named, rows = sweep.point_rows((0.05, 12.0, 9), summary)
    assert named == {"epsilon": 0.05, "radius": 12.0, "window": 9}
    no_pair = dict.fromkeys(PAIRED_COLUMNS)  # no noise-free point given: the paired columns null
    assert rows == [
        {"epsilon": 0.05, "radius": 12.0, "window": 9, "abbreviation": "ot", "mean_tde_s": 1.5}
        | no_pair,
        {"epsilon": 0.05, "radius": 12.0, "window": 9, "abbreviation": "all", "mean_tde_s": None}
        | no_pair,
    ]


def _per_maneuver(tde: dict[tuple[str, str], float | None]) -> pl.DataFrame:
    """A ``tde_per_maneuver`` table: (episode, agent) → TDE of its lane change (None: flat)."""
    rows = []
    for (ep, agent), value in tde.items():
        row = dict.fromkeys(TDE_COLUMNS)
        row.update(
            episode_id=ep,
            agent_id=agent,
            style="sudden_lane_change",
            start_frame=10,
            end_frame=20,
            tde_s=value,
            scored=value is not None,
        )
        rows.append(row)
    return pl.DataFrame(rows, schema=TDE_COLUMNS)


def test_each_noisy_point_is_paired_with_the_noise_free_point_of_its_radius_and_window() -> None:
    clean = _per_maneuver({("e0", "a"): 1.0, ("e0", "b"): None, ("e1", "a"): 2.0})
    noisy = _per_maneuver({("e0", "a"): 1.5, ("e0", "b"): 8.0, ("e1", "a"): 1.0})
    other = _per_maneuver({("e0", "a"): 0.0, ("e0", "b"): 0.0, ("e1", "a"): 0.0})
    # listed noisy first: the pairing does not depend on the grid's order
    tables = {(0.1, 20.0, 15): noisy, (0.0, 20.0, 15): clean, (0.1, 10.0, 15): other}
    paired = sweep.paired_points(tables, seed=0, n_resamples=0)
    assert paired[(0.0, 20.0, 15)] is None  # the reference itself
    assert paired[(0.1, 10.0, 15)] is None  # no ε = 0 point at r = 10
    table = paired[(0.1, 20.0, 15)]
    assert table is not None
    slc = table.filter(pl.col("style") == "sudden_lane_change").row(0, named=True)
    # common set {e0/a, e1/a}: (1.5 − 1.0 + 1.0 − 2.0) / 2; e0/b is scored only with noise
    assert (slc["n_paired"], slc["n_noisy_only"], slc["n_clean_only"]) == (2, 1, 0)
    assert slc["tde_paired_s"] == pytest.approx(1.25)
    assert slc["tde_paired_clean_s"] == pytest.approx(1.5)
    assert slc["delta_tde_s"] == pytest.approx(-0.25)
    summary = pl.DataFrame(
        {"style": ["sudden_lane_change", "overall"], "abbreviation": ["SLC", "all"]}
    )
    _, rows = sweep.point_rows((0.1, 20.0, 15), summary, table)
    assert rows[0]["delta_tde_s"] == pytest.approx(-0.25) and rows[0]["n_paired"] == 2
    assert rows[1]["n_paired"] == 2  # the pooled row
    assert sweep.noise_free_point((0.1, 20.0, 15), list(tables)) == (0.0, 20.0, 15)
    assert sweep.noise_free_point((0.0, 20.0, 15), list(tables)) is None


def test_sweep_point_metrics_log_the_paired_comparison() -> None:
    clean = _per_maneuver({("e0", "a"): 1.0, ("e1", "a"): 2.0, ("e2", "a"): 0.5})
    noisy = _per_maneuver({("e0", "a"): 1.5, ("e1", "a"): 1.0, ("e2", "a"): 0.5})
    paired = sweep.paired_points({(0.0, 20.0, 15): clean, (0.1, 20.0, 15): noisy}, seed=0)
    metrics = paired_tde_metrics(paired[(0.1, 20.0, 15)])  # type: ignore[arg-type]
    assert metrics["tde_n_paired/SLC"] == 3 and metrics["tde_n_paired/ALL"] == 3
    assert metrics["delta_tde_s/SLC"] == pytest.approx((0.5 - 1.0 + 0.0) / 3)
    assert metrics["tde_paired_clean_s/ALL"] == pytest.approx(3.5 / 3)
    assert metrics["delta_tde_ci_low_s/ALL"] <= metrics["delta_tde_s/ALL"]
    assert metrics["delta_tde_ci_high_s/ALL"] >= metrics["delta_tde_s/ALL"]
    assert "delta_tde_s/OS" not in metrics  # no overspeeding maneuver: nothing to log
