"""Tables III and IV on a user's dataset (tracks + annotations + labels), and bad options."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stylepredict.cli import main
from stylepredict.engine.features import run_engine
from stylepredict.errors import ConfigError
from stylepredict.evaluation.annotations import expected_annotation_time
from stylepredict.report.presets import Preset
from stylepredict.report.tables import paper_tables
from stylepredict.tracks import write_tracks

TINY = Preset(
    "tiny",
    episodes=2,
    duration=8.0,
    densities=(8,),
    lanes=(3,),
    epsilons=(1e-2,),
    default_vehicles=8,
    default_lanes=3,
    folds=2,
    tune=False,
    workers=1,
    models=("lr", "majority"),
    permutation_rounds=0,
)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

    out = tmp_path_factory.mktemp("real")
    episode = simulate_episode(ScenarioConfig(vehicles=14, lanes=4, duration=15.0, name="city"), 9)
    tracks = episode.tracks.drop("heading")
    paths = {"tracks": write_tracks(tracks, out / "city.parquet")}
    rng = np.random.default_rng(0)
    rows = []
    for m in episode.maneuvers.iter_rows(named=True):  # two "human" annotators, jittered
        for annotator in ("ann1", "ann2"):
            s = max(0, int(m["start_frame"]) + int(rng.integers(-3, 4)))
            e = max(s, int(m["end_frame"]) + int(rng.integers(-3, 4)))
            rows.append(
                {
                    "annotator": annotator,
                    "episode_id": m["episode_id"],
                    "agent_id": m["agent_id"],
                    "style": m["style"],
                    "start_frame": s,
                    "end_frame": e,
                }
            )
    pl.DataFrame(rows).write_csv(out / "annotations.csv")
    episode.labels.select("episode_id", "agent_id", "behavior").write_csv(out / "labels.csv")
    paths["annotations"] = out / "annotations.csv"
    paths["labels"] = out / "labels.csv"
    # a lane-change event table (as ngsim_arterial's): the simulator's lane-index flips
    from stylepredict.detection.reference import simulator_references

    refs = simulator_references(episode.tracks, episode.maneuvers)
    refs.filter(pl.col("style") == "lane_change").select(
        "episode_id",
        "agent_id",
        pl.col("t_ref").alias("t_cross"),
        "t_start",
        "t_end",
        pl.lit(True).alias("confirmed"),
    ).write_csv(out / "lane_changes.csv")
    paths["lane_changes"] = out / "lane_changes.csv"
    return paths


def test_real_dataset_rows(dataset: dict[str, Path], tmp_path: Path) -> None:
    result = paper_tables(
        tmp_path,
        TINY,
        seed=1,
        real_tracks=dataset["tracks"],
        real_annotations=dataset["annotations"],
        real_labels=dataset["labels"],
        real_name="city",
    )
    t3 = result.tables["table_iii"].filter(pl.col("dataset") == "city")
    assert t3.height == 5 and t3["style"][-1] == "overall"
    t3 = t3.head(4)
    assert t3["share"].sum() == pytest.approx(1.0)
    # an independent TDE for one style: per agent and style, overlapping intervals form one
    # maneuver; t_SLE = argmax of |ζ_c′| within the padded span; E[T] from the intervals
    ann = pl.read_csv(dataset["annotations"], schema_overrides={"agent_id": pl.String})
    from stylepredict.tracks import read_tracks

    tracks, _ = read_tracks(dataset["tracks"])
    styles = run_engine(tracks).styles
    errors = []
    for (agent,), g in ann.filter(pl.col("style") == "overtaking").group_by(["agent_id"]):
        spans = sorted(zip(g["start_frame"], g["end_frame"], strict=True))
        groups: list[list[tuple[int, int]]] = []
        for s, e in spans:
            if groups and s <= max(x[1] for x in groups[-1]) + 1:
                groups[-1].append((s, e))
            else:
                groups.append([(s, e)])
        series = styles.filter(pl.col("agent_id") == str(agent)).sort("frame")
        for group in groups:
            lo, hi = min(s for s, _ in group) - 20, max(e for _, e in group) + 20
            window = series.filter(pl.col("frame").is_between(lo, hi))
            if window.height == 0:
                continue
            t_sle = window["frame"][int(np.argmax(window["sle_overtaking"].to_numpy()))]
            errors.append(abs(t_sle - expected_annotation_time(group)) / 10.0)
    row = t3.filter(pl.col("style") == "overtaking").row(0, named=True)
    assert errors, "the scene holds no overtaking to check"
    assert row["n_scored"] == len(errors)
    assert row["tde_s"] == pytest.approx(float(np.mean(errors)))
    # one episode: grouped cross-validation is impossible, and the table says so
    t4 = result.tables["table_iv"].filter(pl.col("dataset") == "city")
    assert t4.height == 1 and t4["weighted_accuracy_pct"][0] is None
    assert "lie in 1 episode" in t4["row"][0]
    assert "city: not scored" in result.notes["table_iv"]


def test_a_dataset_whose_clock_starts_late_gives_the_same_tables(
    dataset: dict[str, Path], tmp_path: Path
) -> None:
    """A CSV whose episode starts at t = 350 s, annotated on that clock, gives the Table III
    rows of the same data starting at 0: the annotations are moved onto the tracks' grid by
    the episode's origin (before, every maneuver lay 3,500 frames past the track, unscored,
    and no crossing was found)."""
    origin = 350.0
    tracks = pl.read_parquet(dataset["tracks"])
    late = tmp_path / "late"
    late.mkdir()
    tracks.select("episode_id", "agent_id", pl.col("t") + origin, "x", "y", "vx", "vy").write_csv(
        late / "city.csv"
    )
    lane_changes = pl.read_csv(dataset["lane_changes"], schema_overrides={"agent_id": pl.String})
    lane_changes.with_columns(pl.col("t_cross", "t_start", "t_end") + origin).write_csv(
        late / "lane_changes.csv"
    )
    runs = [
        paper_tables(
            tmp_path / name,
            TINY,
            seed=1,
            real_tracks=tracks_path,
            real_annotations=lc_path,
            real_name="city",
        )
        for name, tracks_path, lc_path in (
            ("zero", dataset["tracks"], dataset["lane_changes"]),
            ("late", late / "city.csv", late / "lane_changes.csv"),
        )
    ]
    zero, shifted = (
        {
            name: r.tables[name].filter(pl.col("dataset") == "city")
            for name in ("table_iii", "table_iii_detectors")
        }
        for r in runs
    )
    slc = zero["table_iii"].filter(pl.col("style") == "sudden_lane_change").row(0, named=True)
    assert slc["n_scored"] > 0  # lane changes scored on the zero-based data
    detected = zero["table_iii_detectors"].filter(pl.col("detector") == "lanes")
    assert detected["recall"][0] > 0.5  # the crossings are found on the zero-based data
    for name, table in zero.items():
        other = shifted[name]
        assert other.columns == table.columns and other.height == table.height
        for col in table.columns:
            if table[col].dtype.is_numeric():
                np.testing.assert_allclose(
                    other[col].to_numpy().astype(float),
                    table[col].to_numpy().astype(float),
                    atol=1e-6,
                    err_msg=f"{name}.{col}",
                )
            else:
                assert other[col].to_list() == table[col].to_list(), f"{name}.{col}"


def test_bad_options(
    tmp_path: Path, dataset: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(ConfigError, match="need --tracks"):
        paper_tables(tmp_path, TINY, real_annotations=dataset["annotations"])
    code = main(["tables", "--preset", "nope", "-o", str(tmp_path / "x"), "--no-mlflow"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "preset must be one of" in err[0]
    code = main(
        [
            "tables",
            "--preset",
            "test",
            "-o",
            str(tmp_path / "y"),
            "--no-mlflow",
            "--tracks",
            str(tmp_path / "missing.parquet"),
            "--labels",
            str(dataset["labels"]),
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "missing.parquet" in err and "no such file" in err


def test_the_real_tracks_are_detected_once_per_detector(
    dataset: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Table III's detector rows and Table IV's event features read one detection of the
    user's tracks (before, Table IV detected the default detector's events a second time)."""
    import stylepredict.detection as detection

    calls: list[str] = []
    real_detect_on = detection.detect_on

    def counting(executor: object, tracks: pl.DataFrame, detector: str) -> pl.DataFrame:
        if tracks["episode_id"].str.starts_with("city").any():
            calls.append(detector)
        return real_detect_on(executor, tracks, detector)

    monkeypatch.setattr(detection, "detect_on", counting)
    result = paper_tables(
        tmp_path,
        TINY,
        seed=1,
        real_tracks=dataset["tracks"],
        real_annotations=dataset["lane_changes"],
        real_labels=dataset["labels"],
        real_name="city",
    )
    assert result.tables["table_iii_detectors"].filter(pl.col("dataset") == "city").height > 0
    assert sorted(calls) == sorted(detection.DETECTORS)
