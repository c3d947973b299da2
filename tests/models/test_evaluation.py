"""The comparison protocol, the labels format and the ``evaluate`` command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stylepredict.cli import main
from stylepredict.evaluation.scores import classification_scores
from stylepredict.models import ModelError
from stylepredict.models.cheung import trajectory_features
from stylepredict.models.evaluation import compare_models
from stylepredict.models.labels import LabelsError, join_labels, read_labels

from .synthetic import synthetic_traffic


def _edges_brute_force(tracks: pl.DataFrame, radius: float) -> pl.DataFrame:
    """Every pair of agents ever closer than ``radius`` (quadratic loop, for tests only)."""
    rows = set()
    for (ep, _), g in tracks.group_by(["episode_id", "frame"]):
        ids = g["agent_id"].to_list()
        xy = g.select("x", "y").to_numpy()
        d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        for i, j in zip(*np.nonzero(d < radius), strict=True):
            if i < j:
                rows.add((ep, min(ids[i], ids[j]), max(ids[i], ids[j])))
    return pl.DataFrame(sorted(rows), schema=["episode_id", "agent_i", "agent_j"], orient="row")


def test_read_labels_aliases_and_errors(tmp_path: Path) -> None:
    f = tmp_path / "l.csv"
    f.write_text("Track_ID,Behaviour\n7, Aggressive\n8,conservative\n")
    df = read_labels(f)
    assert df.to_dicts() == [
        {"episode_id": None, "agent_id": "7", "behavior": "aggressive"},
        {"episode_id": None, "agent_id": "8", "behavior": "conservative"},
    ]
    bad = tmp_path / "bad.csv"
    bad.write_text("agent_id,behavior\n1,aggressive\n2,reckless\n")
    with pytest.raises(LabelsError, match=r"row 1: field 'behavior'"):
        read_labels(bad)
    dup = tmp_path / "dup.csv"
    dup.write_text("agent_id,behavior\n1,aggressive\n1,conservative\n")
    with pytest.raises(LabelsError, match="more than once"):
        read_labels(dup)
    noid = tmp_path / "noid.csv"
    noid.write_text("who,behavior\n1,aggressive\n")
    with pytest.raises(LabelsError, match="no agent id column"):
        read_labels(noid)


def test_join_labels_needs_episode_when_ids_repeat() -> None:
    keys = pl.DataFrame({"episode_id": ["e1", "e2"], "agent_id": ["1", "1"]})
    labels = pl.DataFrame(
        {"episode_id": [None], "agent_id": ["1"], "behavior": ["aggressive"]},
        schema={"episode_id": pl.String, "agent_id": pl.String, "behavior": pl.String},
    )
    with pytest.raises(LabelsError, match="several episodes"):
        join_labels(keys, labels)
    with_ep = labels.with_columns(pl.lit("e2").alias("episode_id"))
    assert join_labels(keys, with_ep)["_pos"].to_list() == [1]


@pytest.fixture(scope="module")
def traffic() -> tuple[pl.DataFrame, pl.DataFrame, pl.DataFrame]:
    tracks, labels = synthetic_traffic(n_episodes=5, n_conservative=8, n_aggressive=3, seed=2)
    return tracks, labels, _edges_brute_force(tracks, 20.0)


def test_compare_models_cross_validation(traffic: tuple) -> None:
    tracks, labels, edges = traffic
    features = trajectory_features(tracks)  # stands in for the engine's features here
    result = compare_models(
        features,
        labels,
        edges_df=edges,
        tracks=tracks,
        models=["lr", "mlp", "rnn", "dane", "cheung"],
        permutation_rounds=9,
        model_params={"mlp": {"epochs": 10, "min_updates": 50}},
        references=False,
    )
    table = {r["model"]: r for r in result.table.iter_rows(named=True)}
    assert set(table) == {"lr", "mlp", "dane", "cheung", "majority"}
    assert result.skipped == {"rnn": "no per-frame sequences given"}
    assert table["majority"]["weighted_accuracy"] == pytest.approx(0.5)
    assert table["majority"]["accuracy"] == pytest.approx(40 / 55)
    for name in ("lr", "cheung"):
        assert table[name]["weighted_accuracy"] > 0.9  # speed separates the classes
    assert "grouped by episode" in result.protocol["splitter"]
    assert result.protocol["labels_not_in_tracks"] == 0
    # the pooled scores are consistent with the confusion matrix the result reports
    conf = np.array(result.details["lr"]["confusion"])
    recall = np.diag(conf) / conf.sum(axis=1)
    assert table["lr"]["weighted_accuracy"] == pytest.approx(recall.mean())
    perm = result.permutation_test
    assert perm is not None and perm["p_value"] == pytest.approx(1 / 10)
    # every row carries its interval; the torch row its reason for no p-value
    for name in ("lr", "cheung", "dane"):
        assert table[name]["ci_low"] <= table[name]["weighted_accuracy"] <= table[name]["ci_high"]
        assert table[name]["n_permutations"] == 9
    assert (
        table["mlp"]["p_value"] is None
        and "torch" in result.details["mlp"]["permutation"]["not_run"]
    )
    payload = result.as_json()
    assert {m["model"] for m in payload["models"]} == set(table)
    json.dumps(payload)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_compare_models_permuted_labels_carry_no_signal(traffic: tuple) -> None:
    tracks, labels, _ = traffic
    rng = np.random.default_rng(0)
    shuffled = labels.with_columns(pl.Series("behavior", rng.permutation(labels["behavior"])))
    extra = pl.DataFrame(
        {"episode_id": ["nowhere"], "agent_id": ["ghost"], "behavior": ["aggressive"]}
    )
    shuffled = pl.concat([shuffled, extra])
    result = compare_models(
        trajectory_features(tracks), shuffled, models=["lr"], permutation_rounds=19, tune=False
    )
    assert result.protocol["labels_not_in_tracks"] == 1
    assert result.permutation_test is not None
    assert result.permutation_test["p_value"] > 0.05


def _holdout_set() -> tuple[dict, pl.DataFrame]:
    """A held-out set for ``compare_models(test=...)`` and its labels."""
    test_tracks, test_labels = synthetic_traffic(
        n_episodes=2, n_conservative=8, n_aggressive=3, seed=9
    )
    test = {
        "features_df": trajectory_features(test_tracks),
        "labels_df": test_labels,
        "tracks": test_tracks,
        "edges_df": _edges_brute_force(test_tracks, 20.0),
    }
    return test, test_labels


def test_compare_models_holdout(traffic: tuple) -> None:
    tracks, labels, edges = traffic
    test, test_labels = _holdout_set()
    result = compare_models(
        trajectory_features(tracks),
        labels,
        edges_df=edges,
        tracks=tracks,
        models=["lr", "dane", "cheung"],
        test=test,
        permutation_rounds=5,
        references=False,
    )
    table = {r["model"]: r for r in result.table.iter_rows(named=True)}
    assert result.protocol["mode"] == "holdout"
    assert set(table) == {"lr", "dane", "cheung", "majority"}
    assert all(r["n"] == test_labels.height for r in table.values())
    assert result.protocol["splitter"] == "held-out test set"
    assert all(r["n_permutations"] == 5 for r in table.values())
    base = classification_scores(test_labels["behavior"], ["conservative"] * test_labels.height)
    assert table["majority"]["weighted_accuracy"] == pytest.approx(base.weighted_accuracy)


def test_holdout_leaves_the_callers_inputs_alone(traffic: tuple) -> None:
    """The hold-out path embeds train + test agents together into its own copy of the inputs."""
    from stylepredict.models.inputs import build_inputs

    tracks, labels, edges = traffic
    test, _ = _holdout_set()
    inputs = build_inputs(trajectory_features(tracks), None, edges, tracks, random_state=0)
    before = {k: v.copy() for k, v in inputs.matrices.items()}
    assert "dane" in before
    compare_models(
        trajectory_features(tracks),
        labels,
        edges_df=edges,
        tracks=tracks,
        models=["dane"],
        test=test,
        inputs=inputs,
        permutation_rounds=0,
        references=False,
        n_bootstrap=0,
    )
    assert set(inputs.matrices) == set(before)
    for kind, matrix in before.items():
        np.testing.assert_array_equal(inputs.matrices[kind], matrix)


def test_evaluate_command(tmp_path: Path, traffic: tuple, capsys: pytest.CaptureFixture) -> None:
    tracks, labels, _ = traffic
    tracks.write_parquet(tmp_path / "tracks.parquet")
    labels.write_csv(tmp_path / "labels.csv")
    (tmp_path / "ann.csv").write_text(
        "annotator,episode_id,agent_id,style,start_frame,end_frame\n"
        "a,ep0,a8,SLC,20,60\nb,ep0,a8,SLC,25,65\na,ep1,a9,W,500,600\n"
    )
    out = tmp_path / "out.json"
    code = main(
        [
            "evaluate",
            "--tracks", str(tmp_path / "tracks.parquet"),
            "--labels", str(tmp_path / "labels.csv"),
            "--annotations", str(tmp_path / "ann.csv"),
            "--json", str(out),
            "--models", "lr,cheung",
            "--permutations", "5",
            "--no-tune",
            "--no-mlflow",
        ]
    )  # fmt: skip
    assert code == 0
    payload = json.loads(out.read_text())
    names = [m["model"] for m in payload["models"]]
    assert names[0] == "lr" and names[-1] == "majority"
    assert {"cheung", "ref_length", "ref_speed", "lr_kinematics"} <= set(names)
    for m in payload["models"]:
        assert {"weighted_accuracy", "accuracy", "macro_f1"} <= set(m)
    for m in payload["models"]:
        assert {"ci_low", "ci_high", "p_value", "n_permutations"} <= set(m)
    tde = {r["style"]: r for r in payload["tde"]}
    assert set(tde) == {"sudden_lane_change", "weaving", "overall"}  # styles with maneuvers
    slc = tde["sudden_lane_change"]
    assert slc["n_scored"] == 1
    for key in (
        "mean_abs_s",
        "median_abs_s",
        "mean_signed_s",
        "within_1s",
        "chance_random_s",
        "chance_centre_s",
        "chance_peer_s",
        "within_1s_random",
    ):
        assert key in slc
    assert tde["weaving"]["n_unscored"] == 1 and tde["weaving"]["mean_abs_s"] is None
    assert "majority class" in capsys.readouterr().out


def test_evaluate_on_two_episodes_judges_no_paired_difference(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Two episodes give 3 distinct bootstrap resamples: the paired interval used to have zero
    width with p at its 1/R floor (0.001). Now: a warning, "—" for interval and p, null in the
    JSON, and the difference itself kept (checked by hand against the rows' own scores)."""
    tracks, labels = synthetic_traffic(n_episodes=2, n_conservative=8, n_aggressive=3, seed=2)
    tracks.write_parquet(tmp_path / "tracks.parquet")
    labels.write_csv(tmp_path / "labels.csv")
    out = tmp_path / "out.json"
    argv = ["evaluate", "--tracks", str(tmp_path / "tracks.parquet"), "--labels"]
    argv += [str(tmp_path / "labels.csv"), "--models", "lr,cheung", "--folds", "2", "--no-tune"]
    argv += ["--permutations", "0", "--no-references", "--no-mlflow", "--json", str(out)]
    assert main(argv) == 0
    captured = capsys.readouterr()
    rows = {m["model"]: m for m in json.loads(out.read_text())["models"]}
    compared = [m for m in rows.values() if m["baseline"] is not None]
    assert compared, rows
    for m in compared:
        base = rows[m["baseline"]]
        assert m["diff_vs_baseline"] == pytest.approx(
            m["weighted_accuracy"] - base["weighted_accuracy"]
        )
        assert m["diff_ci_low"] is None and m["diff_ci_high"] is None
        assert m["p_vs_baseline"] is None
    assert "[—] p=—" in captured.out and "p=0.00" not in captured.out
    assert "warning: vs best baseline: too few to judge" in captured.err
    assert "2 episode(s), fewer than 3" in captured.err


def test_evaluate_logs_its_protocol_and_tde_table(
    tmp_path: Path, traffic: tuple, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mlflow.tracking import MlflowClient

    tracks, labels, _ = traffic
    tracks.write_parquet(tmp_path / "tracks.parquet")
    labels.write_csv(tmp_path / "labels.csv")
    (tmp_path / "ann.csv").write_text(
        "annotator,episode_id,agent_id,style,start_frame,end_frame\na,ep0,a8,SLC,20,60\n"
    )
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    out = tmp_path / "out.json"
    argv = ["evaluate", "--tracks", str(tmp_path / "tracks.parquet")]
    argv += ["--labels", str(tmp_path / "labels.csv"), "--annotations", str(tmp_path / "ann.csv")]
    argv += ["--models", "lr", "--permutations", "0", "--folds", "2", "--no-tune"]
    argv += ["--bootstrap", "0", "--no-register", "--json", str(out)]
    assert main(argv) == 0
    run_id = json.loads(out.read_text())["mlflow"]["run"]["run_id"]
    client = MlflowClient(uri)
    params = client.get_run(run_id).data.params
    assert (params["folds"], params["permutations"], params["tune"]) == ("2", "0", "False")
    assert params["tde_pad_s"] == "2.0"
    logged = {a.path for a in client.list_artifacts(run_id, "tables")}
    assert "tables/tde_summary.csv" in logged
    local = client.download_artifacts(run_id, "tables/tde_summary.csv", str(tmp_path))
    tde = pl.read_csv(local)
    assert {"mean_tde_s", "chance_random_s"} <= set(tde.columns)  # beside its chance


def test_evaluate_annotations_on_a_late_clock(tmp_path: Path, traffic: tuple) -> None:
    """Annotated on the input's clock, a CSV whose episodes start at 350 s scores the same TDE
    as the data starting at 0 (before, the frames lay 3,500 past the tracks: unscored)."""
    tracks, labels, _ = traffic
    labels.write_csv(tmp_path / "labels.csv")
    ann = "annotator,episode_id,agent_id,style,start_frame,end_frame\n{}"
    rows = [("a", "ep0", "a8", "SLC", 20, 60), ("b", "ep0", "a8", "SLC", 25, 65)]
    cols = ["episode_id", "agent_id", "t", "x", "y", "vx", "vy"]
    tde = []
    for name, origin in (("zero", 0.0), ("late", 350.0)):
        tracks.select(cols).with_columns(pl.col("t") + origin).write_csv(tmp_path / f"{name}.csv")
        shift = round(origin * 10)
        (tmp_path / f"{name}_ann.csv").write_text(
            ann.format(
                "".join(f"{a},{e},{g},{s},{b + shift},{c + shift}\n" for a, e, g, s, b, c in rows)
            )
        )
        out = tmp_path / f"{name}.json"
        code = main(
            ["evaluate", "--tracks", str(tmp_path / f"{name}.csv"),
             "--labels", str(tmp_path / "labels.csv"),
             "--annotations", str(tmp_path / f"{name}_ann.csv"),
             "--json", str(out), "--models", "lr", "--permutations", "0", "--bootstrap", "0",
             "--no-tune", "--no-mlflow"]
        )  # fmt: skip
        assert code == 0
        tde.append(json.loads(out.read_text())["tde_maneuvers"])
    zero, late = tde
    assert [m["scored"] for m in zero] == [True]
    keys = ("t_sle_frame", "reference_frame", "tde_s", "start_frame", "end_frame", "scored")
    assert [{k: m[k] for k in keys} for m in late] == [{k: m[k] for k in keys} for m in zero]


def test_annotations_move_by_one_whole_number_of_frames() -> None:
    # by hand: origin 350.05 s at 10 Hz is 3,500.5 frames; both ends move by 3,501 (half a
    # frame rounds up), so [3600, 3601] keeps its length, and the event moves exactly
    from stylepredict.evaluation.annotations import (
        annotations_on_tracks_axis,
        validate_annotations,
    )

    ann = validate_annotations(
        pl.DataFrame(
            {
                "annotator": ["a", "a"],
                "episode_id": ["late", "other"],
                "agent_id": ["1", "1"],
                "style": ["SLC", "SLC"],
                "start_frame": [3600, 40],
                "end_frame": [3601, 50],
                "event_frame": [3600.0, 45.0],
            }
        )
    )
    moved = annotations_on_tracks_axis(ann, {"late": 350.05}, {"late": 10.0, "other": 10.0})
    late, other = moved.row(0, named=True), moved.row(1, named=True)
    assert (late["start_frame"], late["end_frame"]) == (99, 100)
    assert late["event_frame"] == pytest.approx(99.5)
    assert (other["start_frame"], other["end_frame"], other["event_frame"]) == (40, 50, 45.0)


def test_evaluate_command_bad_labels_one_line_error(
    tmp_path: Path, traffic: tuple, capsys: pytest.CaptureFixture
) -> None:
    tracks, _, _ = traffic
    tracks.write_parquet(tmp_path / "tracks.parquet")
    (tmp_path / "labels.csv").write_text("agent_id,behavior\na0,sleepy\n")
    code = main(
        ["evaluate", "--tracks", str(tmp_path / "tracks.parquet"),
         "--labels", str(tmp_path / "labels.csv")]
    )  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("error: ") and "row 0" in err and len(err.splitlines()) == 1


def test_classification_robustness_curve(traffic: tuple) -> None:
    from stylepredict.models.evaluation import classification_robustness

    tracks, labels, _ = traffic
    curve = classification_robustness(tracks, labels, levels=[0.0, 10.0], models=["lr"])
    table = curve.table
    assert table["noise_level"].to_list() == [0.0, 10.0]
    assert set(table.columns) == {
        "noise_level",
        "lr_weighted_accuracy",
        "majority_weighted_accuracy",
    }
    np.testing.assert_allclose(table["majority_weighted_accuracy"].to_numpy(), 0.5)
    # noise ten times the size of a closeness value cannot help
    clean, noisy = table["lr_weighted_accuracy"].to_list()
    assert noisy <= clean + 1e-9
    with pytest.raises(ModelError):
        classification_robustness(tracks, labels, levels=[0.0], kind="weather")


def test_dane_is_skipped_with_its_reason_when_agents_are_too_few() -> None:
    from stylepredict.engine.graph import accumulated_edges

    tracks, labels = synthetic_traffic(n_episodes=2, n_conservative=4, n_aggressive=3, seed=4)
    features = trajectory_features(tracks)
    result = compare_models(
        features,
        labels,
        edges_df=accumulated_edges(tracks),
        tracks=tracks,
        models=["lr", "dane"],
        n_splits=2,
        tune=False,
        permutation_rounds=0,
        references=False,
    )
    assert set(result.table["model"]) == {"lr", "majority"}
    assert "too few" in result.skipped["dane"]
