"""Model and policy folders cannot run code: every refused payload is shown live, then refused.

Each payload writes a marker file when executed. The test first proves the payload is real
(a loader that trusts it does run it), then asserts that the project's loader refuses the file
with a one-line error and that the marker was never written.
"""

from __future__ import annotations

import json
import os
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest
import skops.io as sio
import torch

from reliability.helpers import assert_one_line_error, run_cli
from stylepredict.models import ModelError, load_model, make_model, save_model
from stylepredict.nav.errors import PolicyFileError
from stylepredict.nav.policy import WEIGHTS_FILE, NavPolicy, PolicySpec, build_q_policy, load_policy
from stylepredict.safeload import UntrustedFileError, audit_skops, audit_torch_weights


def _blobs(n: int = 60) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    y = np.array(["aggressive", "conservative"] * (n // 2))
    X = rng.normal(size=(n, 4)) + (y == "aggressive")[:, None]
    return X, y


def _json_str(text: str) -> dict:
    return {
        "__class__": "str",
        "__module__": "builtins",
        "__loader__": "JsonNode",
        "content": json.dumps(text),
        "is_json": True,
    }


def _call_node(loader: str, module: str, name: str, code: str) -> dict:
    args = {
        "__class__": "tuple",
        "__module__": "builtins",
        "__loader__": "TupleNode",
        "content": [_json_str(code)],
    }
    return {"__class__": name, "__module__": module, "__loader__": loader, "content": args}


def _payload(marker: Path) -> str:
    return f"open({str(marker)!r}, 'w').write('ran')"


def _skops_with_node(folder: Path, node: dict) -> Path:
    """A real saved LR model whose schema gains one extra attribute holding ``node``."""
    X, y = _blobs()
    save_model(make_model("lr").fit(X, y), folder)
    file = folder / "model.skops"
    with zipfile.ZipFile(file) as src:
        members = {n: src.read(n) for n in src.namelist()}
    schema = json.loads(members["schema.json"])
    attrs = schema["content"]  # the Pipeline's attribute dict: keys, key types, values
    attrs["content"]["evil"] = node
    key_types = attrs["key_types"]["content"]
    key_types.append(dict(key_types[0]))
    members["schema.json"] = json.dumps(schema).encode()
    with zipfile.ZipFile(file, "w") as dst:
        for name, data in members.items():
            dst.writestr(name, data)
    return folder


SKOPS_PAYLOADS = {
    "exec-constructor": lambda m: _call_node(
        "ConstructorFromReduceNode", "builtins", "exec", _payload(m)
    ),
    "eval-constructor": lambda m: _call_node(
        "ConstructorFromReduceNode", "builtins", "eval", _payload(m)
    ),
    "os-system-constructor": lambda m: _call_node(
        "ConstructorFromReduceNode", "os", "system", f"touch {m}"
    ),
}


@pytest.mark.parametrize("kind", sorted(SKOPS_PAYLOADS))
def test_malicious_skops_is_refused_and_does_not_run(kind: str, tmp_path: Path) -> None:
    marker = tmp_path / "ran.txt"
    folder = _skops_with_node(tmp_path / "model", SKOPS_PAYLOADS[kind](marker))
    untrusted = sio.get_untrusted_types(file=folder / "model.skops")
    # the payload is live: skops trusting what it reports builds it and runs the code
    sio.load(folder / "model.skops", trusted=untrusted)
    assert marker.exists()
    marker.unlink()
    with pytest.raises(ModelError, match="refuses to load type"):
        load_model(folder)
    assert not marker.exists()


def test_annotate_with_malicious_model_is_one_line_and_does_not_run(tmp_path: Path) -> None:
    from reliability.helpers import road_tracks
    from stylepredict.ingest.writer import write_tracks_mcap

    marker = tmp_path / "ran.txt"
    folder = _skops_with_node(tmp_path / "model", SKOPS_PAYLOADS["exec-constructor"](marker))
    log = write_tracks_mcap(road_tracks(), tmp_path / "log.mcap")
    result = run_cli("annotate", log, "-o", tmp_path / "out.mcap", "--model", folder)
    assert result.returncode == 2, result.stderr
    assert_one_line_error(result.stderr, "builtins.exec")
    assert not marker.exists()
    assert not (tmp_path / "out.mcap").exists()


def test_foreign_object_node_is_refused(tmp_path: Path) -> None:
    node = {"__class__": "Popen", "__module__": "subprocess", "__loader__": "ObjectNode"}
    folder = _skops_with_node(tmp_path / "m", node)
    with pytest.raises(UntrustedFileError, match=r"subprocess\.Popen"):
        audit_skops(folder / "model.skops")


def test_every_project_model_passes_the_allow_list(tmp_path: Path) -> None:
    X, y = _blobs()
    for name in ("lr", "svm", "majority", "cheung", "dane"):
        model = make_model(name).fit(X, y)
        save_model(model, tmp_path / name)
        back = load_model(tmp_path / name)
        np.testing.assert_array_equal(back.predict(X), model.predict(X))


class _Evil:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple:
        return (os.system, (f"touch {self.marker}",))


def _torch_payloads(marker: Path) -> dict[str, object]:
    return {
        "reduce-os-system": {"w": _Evil(marker)},
        "bare-object": _Evil(marker),
    }


@pytest.mark.parametrize("kind", ["reduce-os-system", "bare-object"])
def test_torch_pickle_payloads_are_refused_before_unpickling(kind: str, tmp_path: Path) -> None:
    from stylepredict.models.mlp import MLPClassifier

    marker = tmp_path / "ran.txt"
    payload = _torch_payloads(marker)[kind]
    X, y = _blobs()
    folder = save_model(
        MLPClassifier(epochs=1, min_updates=0).fit(X.astype(np.float32), y), tmp_path / "mlp"
    )
    torch.save(payload, folder / "weights.pt")
    # live: a full unpickle of the same bytes runs the command
    with zipfile.ZipFile(folder / "weights.pt") as z:
        data = z.read(next(n for n in z.namelist() if n.endswith("data.pkl")))
    pickle.loads(data)
    assert marker.exists()
    marker.unlink()
    with pytest.raises(ModelError, match="refuses to load global"):
        load_model(folder)
    assert not marker.exists()

    spec = PolicySpec(policy="mlp", observed_vehicles=5, hidden=8)
    pol = NavPolicy(spec, build_q_policy(spec)).save(tmp_path / "policy")
    torch.save(payload, pol / WEIGHTS_FILE)
    with pytest.raises(PolicyFileError, match="refuses to load global"):
        load_policy(pol)
    assert not marker.exists()


def test_non_tensor_state_is_refused(tmp_path: Path) -> None:
    spec = PolicySpec(policy="mlp", observed_vehicles=5, hidden=8)
    pol = NavPolicy(spec, build_q_policy(spec)).save(tmp_path / "policy")
    torch.save({"q_net.x": 3, "y": "text"}, pol / WEIGHTS_FILE)
    with pytest.raises(PolicyFileError, match="not a tensor"):
        load_policy(pol)
    back = NavPolicy(spec, build_q_policy(spec)).save(tmp_path / "ok")
    assert load_policy(back).spec == spec
    audit_torch_weights(back / WEIGHTS_FILE)  # the project's own file passes


def test_plain_pickle_file_is_not_a_torch_zip(tmp_path: Path) -> None:
    marker = tmp_path / "ran.txt"
    file = tmp_path / "w.pt"
    file.write_bytes(pickle.dumps(_Evil(marker)))
    with pytest.raises(UntrustedFileError, match="not a torch zip"):
        audit_torch_weights(file)
    assert not marker.exists()
