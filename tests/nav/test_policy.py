"""Policy save/load round trip (no pickle) and the errors of bad policy files."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from stylepredict.nav.env import EnvSettings, make_env
from stylepredict.nav.errors import PolicyFileError
from stylepredict.nav.policy import (
    SPEC_FILE,
    WEIGHTS_FILE,
    NavPolicy,
    PolicySpec,
    build_q_policy,
    load_policy,
)


def _random_policy(kind: str, seed: int = 0) -> NavPolicy:
    torch.manual_seed(seed)
    spec = PolicySpec(policy=kind, observed_vehicles=10, hidden=16, train={"traffic": "default"})
    return NavPolicy(spec, build_q_policy(spec))


@pytest.mark.parametrize("kind", ["mlp", "gcn"])
def test_round_trip_gives_identical_q_values_and_actions(kind: str, tmp_path: Path) -> None:
    policy = _random_policy(kind)
    policy.save(tmp_path / "p")
    loaded = load_policy(tmp_path / "p")
    assert loaded.spec == policy.spec
    env = make_env(EnvSettings(traffic="default", vehicles=10, simulation_frequency=5, duration=8))
    obs, _ = env.reset(seed=7)
    observations = [obs]
    done = False
    while not done:  # drive with the original policy, compare the loaded one on every state
        obs, _, terminated, truncated, _ = env.step(policy.act(obs))
        observations.append(obs)
        done = terminated or truncated
    stack = np.stack(observations)
    np.testing.assert_array_equal(loaded.q_values(stack), policy.q_values(stack))
    assert [loaded.act(o) for o in observations] == [policy.act(o) for o in observations]
    # the weights really are ours: a freshly initialised network disagrees
    other = _random_policy(kind, seed=99)
    assert not np.array_equal(other.q_values(stack), policy.q_values(stack))


def test_weights_file_is_plain_tensors(tmp_path: Path) -> None:
    _random_policy("gcn").save(tmp_path)
    state = torch.load(tmp_path / WEIGHTS_FILE, weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())
    assert any(k.startswith("q_net.features_extractor.convs") for k in state)
    assert json.loads((tmp_path / SPEC_FILE).read_text())["policy"] == "gcn"


class _Evil:
    def __reduce__(self):  # type: ignore[no-untyped-def]
        return (print, ("unpickled!",))


def test_refuses_pickled_objects(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _random_policy("mlp").save(tmp_path)
    with open(tmp_path / WEIGHTS_FILE, "wb") as handle:
        pickle.dump({"x": _Evil()}, handle)
    with pytest.raises(PolicyFileError, match="weights-only"):
        load_policy(tmp_path)
    assert "unpickled!" not in capsys.readouterr().out


def test_bad_files_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(PolicyFileError, match=r"policy\.json: file not found"):
        load_policy(tmp_path)
    _random_policy("mlp").save(tmp_path)
    spec_path = tmp_path / SPEC_FILE
    good = spec_path.read_text()
    spec_path.write_text("{not json")
    with pytest.raises(PolicyFileError, match="not valid JSON"):
        load_policy(tmp_path)
    data = json.loads(good)
    data["format_version"] = 99
    spec_path.write_text(json.dumps(data))
    with pytest.raises(PolicyFileError, match="format_version"):
        load_policy(tmp_path)
    data = json.loads(good)
    del data["hidden"]
    spec_path.write_text(json.dumps(data))
    with pytest.raises(PolicyFileError, match="'hidden'"):
        load_policy(tmp_path)
    data = json.loads(good)
    data["hidden"] = 32  # weights were saved with 16
    spec_path.write_text(json.dumps(data))
    with pytest.raises(PolicyFileError, match="do not fit"):
        load_policy(tmp_path)
