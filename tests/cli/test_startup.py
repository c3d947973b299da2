"""The command line starts without the heavy libraries: ``import stylepredict`` (which every
command does for ``__version__``), ``stylepredict --help`` and the option checks of the
orchestration commands load none of numba, scipy, polars, scikit-learn, torch, mlflow or
prefect; the packages' names still resolve to the submodules' own objects."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

HEAVY = ("numba", "scipy", "polars", "sklearn", "torch", "mlflow", "prefect", "highway_env")
CLI = str(Path(sys.executable).parent / "stylepredict")


def _loaded_after(code: str) -> list[str]:
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120
    )
    loaded = set(json.loads(out.stdout.strip().splitlines()[-1]))
    return [m for m in HEAVY if m in loaded]


@pytest.mark.parametrize(
    "code",
    [
        "import stylepredict",
        "import stylepredict.models",
        "import stylepredict.detection\nstylepredict.detection.DETECTORS",
        "import stylepredict.cli",
        "from stylepredict.cli import main\nassert main(['--help']) == 0",
    ],
    ids=["package", "models", "detection", "cli", "help"],
)
def test_startup_loads_no_heavy_library(code: str) -> None:
    assert _loaded_after(code) == []


@pytest.mark.parametrize(
    "argv",
    [
        ["demo", "--episodes", "0"],
        ["demo", "--feature-set", "nope"],
        ["tables", "--feature-set", "nope"],
    ],
    ids=["demo-episodes", "demo-feature-set", "tables-feature-set"],
)
def test_a_usage_error_loads_no_heavy_library(argv: list[str]) -> None:
    """The option checks answer before the commands import their work (the simulator, the
    engine, the detectors): exit status 2, and nothing heavy loaded."""
    code = f"from stylepredict.cli import main\nassert main({argv!r}) == 2"
    assert _loaded_after(code) == []


def test_control_a_name_of_the_package_loads_its_submodule() -> None:
    """The probe sees imports: looking up ``stylepredict.detect`` loads numba and polars."""
    assert {"numba", "polars"} <= set(_loaded_after("import stylepredict\nstylepredict.detect"))


# where each exported name comes from, written out here apart from the packages' own tables
EXPECTED = {
    "stylepredict": {
        "detect": ("stylepredict.detection.api", "detect"),
        "centrality": ("stylepredict.engine.centrality", "centrality"),
        "EngineParams": ("stylepredict.engine.features", "EngineParams"),
        "run_engine": ("stylepredict.engine.features", "run_engine"),
        "features": ("stylepredict.engine.features", "compute_features"),
        "read_tracks": ("stylepredict.tracks.io", "read_tracks"),
        "resample": ("stylepredict.tracks.resample", "resample"),
        "write_tracks": ("stylepredict.tracks.io", "write_tracks"),
    },
    "stylepredict.detection": {
        "DEFAULT_DETECTOR": ("stylepredict.detection.names", "DEFAULT_DETECTOR"),
        "DETECTORS": ("stylepredict.detection.names", "DETECTORS"),
        "DetectParams": ("stylepredict.detection.api", "DetectParams"),
        "detect": ("stylepredict.detection.api", "detect"),
        "detect_on": ("stylepredict.detection.api", "detect_on"),
        "EVENT_STYLES": ("stylepredict.detection.schema", "EVENT_STYLES"),
        "EVENTS_SCHEMA": ("stylepredict.detection.schema", "EVENTS_SCHEMA"),
        "empty_events": ("stylepredict.detection.schema", "empty_events"),
        "on_input_axis": ("stylepredict.detection.schema", "on_input_axis"),
    },
    "stylepredict.models": {
        "BEHAVIOURS": ("stylepredict.models.base", "BEHAVIOURS"),
        "ModelError": ("stylepredict.models.base", "ModelError"),
        "NotFittedModelError": ("stylepredict.models.base", "NotFittedModelError"),
        "MODEL_INPUTS": ("stylepredict.models.registry", "MODEL_INPUTS"),
        "MODEL_NAMES": ("stylepredict.models.registry", "MODEL_NAMES"),
        "PARAM_GRIDS": ("stylepredict.models.registry", "PARAM_GRIDS"),
        "load_model": ("stylepredict.models.registry", "load_model"),
        "make_model": ("stylepredict.models.registry", "make_model"),
        "save_model": ("stylepredict.models.registry", "save_model"),
    },
}


@pytest.mark.parametrize("package", sorted(EXPECTED))
def test_every_exported_name_is_the_object_of_its_module(package: str) -> None:
    module = importlib.import_module(package)
    expected = EXPECTED[package]
    assert set(module.__all__) - {"__version__"} == set(expected)
    for name, (source, attribute) in expected.items():
        value = getattr(module, name)
        assert name in dir(module), name
        assert value is getattr(importlib.import_module(source), attribute), name
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        module.nope  # noqa: B018


def test_help_lists_the_commands() -> None:
    out = subprocess.run([CLI, "--help"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    for command in ("demo", "detect", "features", "tables", "live"):
        assert command in out.stdout
