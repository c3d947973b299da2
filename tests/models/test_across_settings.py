"""``scripts/across_settings.py``'s tables, from evaluation files whose accuracies are known:
the means and paired differences printed against a hand computation, and the kinematic
variants it asks ``evaluate`` for (the events set has no centrality to add kinematics to)."""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType

import pytest
from detect.scripts import load_script


@pytest.fixture(scope="module")
def across() -> ModuleType:
    return load_script("across_settings")


def _eval(path: Path, lr: float, svm: float) -> None:
    rows = [
        {"model": "lr", "weighted_accuracy": lr},
        {"model": "svm", "weighted_accuracy": svm},
        {"model": "majority", "weighted_accuracy": 0.5},  # not a column of the table
    ]
    path.write_text(json.dumps({"models": rows}))


def test_the_tables_means_and_paired_differences(
    across: ModuleType,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    # two pairs, every evaluation already there (so no command runs): paper lr 0.50 / 0.60,
    # events lr 0.62 / 0.58 → events − paper, lr: +12 and −2, mean +5.0, higher in 1 of 2
    acc = {
        (1, "paper"): (0.50, 0.55),
        (1, "events"): (0.62, 0.60),
        (1, "paper+events"): (0.52, 0.50),
        (2, "paper"): (0.60, 0.45),
        (2, "events"): (0.58, 0.65),
        (2, "paper+events"): (0.61, 0.47),
    }
    for (pair, fs), (lr, svm) in acc.items():
        d = tmp_path / f"matched-{pair}-{pair + 10}"
        d.mkdir(exist_ok=True)
        (d / "test.parquet").touch()
        _eval(d / f"eval_{fs}.json", lr, svm)
    argv = ["x", "--out", str(tmp_path), "--pairs", "1:11", "2:12", "--conditions", "matched"]
    monkeypatch.setattr("sys.argv", argv)
    monkeypatch.setattr(across, "_run", lambda *a: pytest.fail(f"ran {a}"))
    across.main()
    out = capsys.readouterr().out
    assert "| 1→11 | 50.0 | 55.0 | 62.0 | 60.0 | 52.0 | 50.0 |" in out
    assert "| mean | 55.0 | 50.0 | 60.0 | 62.5 | 56.5 | 48.5 |" in out
    assert (
        "events − paper, lr: mean +5.0 points, higher in 1 of 2 pairs (range -2.0 … +12.0)" in out
    )
    assert "events − paper, svm: mean +12.5 points, higher in 2 of 2 pairs" in out
    # +12 and −2: sd 9.90, se 7.0, t(0.975, 1 df) 12.706 → 5.0 ± 88.9
    assert "(range -2.0 … +12.0); 95 % interval of the mean [-83.9, +93.9]" in out


def test_the_kinematic_columns_are_compared_with_the_pipelines_own(
    across: ModuleType,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    # with --kinematic: paper+kin and paper+events+kin columns, the latter against paper+kin
    d = tmp_path / "matched-1-11"
    d.mkdir()
    (d / "test.parquet").touch()
    for name, lr in (
        ("paper", 0.50),
        ("events", 0.60),
        ("paper+events", 0.55),
        ("paper_kin", 0.70),
        ("paper+events_kin", 0.74),
    ):
        _eval(d / f"eval_{name}.json", lr, 0.5)
    argv = ["x", "--out", str(tmp_path), "--pairs", "1:11", "--conditions", "matched"]
    monkeypatch.setattr("sys.argv", [*argv, "--kinematic"])
    monkeypatch.setattr(across, "_run", lambda *a: pytest.fail(f"ran {a}"))
    across.main()
    out = capsys.readouterr().out
    head = "| pair | paper lr | paper svm | paper+kin lr | paper+kin svm | events lr | events svm"
    assert head + " | paper+events lr | paper+events svm | paper+events+kin lr |" in out
    assert "| 1→11 | 50.0 | 50.0 | 70.0 | 50.0 | 60.0 | 50.0 | 55.0 | 50.0 | 74.0 | 50.0 |" in out
    assert "paper+events+kin − paper+kin, lr: mean +4.0 points" in out
    assert "events − paper, lr: mean +10.0 points" in out
    assert "paper+kin − " not in out  # the pipeline's own set is the base, not compared


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--pairs", "120-520"], "'120-520' is not TRAIN:TEST"),
        (["--pairs"], "give at least one TRAIN:TEST pair"),
        (["--permutations", "-1"], "--permutations must be ≥ 0"),
    ],
)
def test_bad_arguments_are_usage_errors(
    across: ModuleType,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    argv: list[str],
    message: str,
) -> None:
    monkeypatch.setattr("sys.argv", ["x", *argv])
    monkeypatch.setattr(across, "_run", lambda *a: pytest.fail(f"ran {a}"))
    with pytest.raises(SystemExit) as info:
        across.main()
    assert info.value.code == 2 and message in capsys.readouterr().err


def test_kinematics_are_asked_for_beside_centrality_only(across: ModuleType) -> None:
    assert across._variants("events", True) == [("", [])]
    assert across._variants("paper", True) == [("", []), ("_kin", ["--kinematic"])]
    assert across._variants("paper+events", False) == [("", [])]
