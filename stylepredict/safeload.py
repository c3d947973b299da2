"""Model files are data, not code: exact allow-lists checked before any object is built.

Two formats hold the project's fitted models and policies, and both can name Python callables:

- ``model.skops`` (scikit-learn models): a zip whose ``schema.json`` names, per node, a loader
  (how skops rebuilds it) and a type. :func:`audit_skops` reads that JSON itself and refuses
  the file unless every node is one of the exact (loader, type) pairs that the project's
  models contain (:data:`SKOPS_ALLOWED`). No prefix wildcards: ``builtins.exec`` or
  ``os.system`` behind a ``ConstructorFromReduceNode`` or ``FunctionNode`` is refused before
  skops is asked to build anything.
- ``*.pt`` (torch ``state_dict``): a zip holding a pickle. :func:`audit_torch_weights` walks the
  pickle's opcodes without executing them and refuses any global outside
  :data:`TORCH_STATE_GLOBALS` and any opcode outside :data:`TORCH_STATE_OPCODES`; the file is
  then read with ``torch.load(weights_only=True)`` (a second, independent allow-list) and
  :func:`check_state_dict` requires a flat mapping of names to plain tensors.
"""

from __future__ import annotations

import json
import pickletools
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from stylepredict.errors import StylePredictError

__all__ = [
    "SKOPS_ALLOWED",
    "TORCH_STATE_GLOBALS",
    "TORCH_STATE_OPCODES",
    "UntrustedFileError",
    "audit_skops",
    "audit_torch_weights",
    "check_state_dict",
]


class UntrustedFileError(StylePredictError):
    """A model or policy file names a type, callable or opcode outside the allow-list."""


_PRIMITIVES = frozenset(
    {"builtins.str", "builtins.int", "builtins.float", "builtins.bool", "builtins.NoneType"}
)
_NUMPY_SCALARS = frozenset(
    {"numpy.float64", "numpy.float32", "numpy.int64", "numpy.int32", "numpy.bool_", "numpy.str_"}
)
#: Every (skops loader, fully qualified type) pair a model saved by ``save_model`` contains:
#: the estimators of ``make_model`` (logistic regression pipeline, SVC wrapper, majority
#: class, Cheung and DANE heads), their containers and their numpy arrays.
SKOPS_ALLOWED: dict[str, frozenset[str]] = {
    "ObjectNode": frozenset(
        {
            "sklearn.pipeline.Pipeline",
            "sklearn.preprocessing._data.StandardScaler",
            "sklearn.linear_model._logistic.LogisticRegression",
            "sklearn.svm._classes.SVC",
            "sklearn.dummy.DummyClassifier",
            "stylepredict.models.linear.SVMClassifier",
        }
    ),
    "DictNode": frozenset({"builtins.dict"}),
    "ListNode": frozenset({"builtins.list"}),
    "TupleNode": frozenset({"builtins.tuple"}),
    "JsonNode": _PRIMITIVES,
    "NdArrayNode": frozenset({"numpy.ndarray"}) | _NUMPY_SCALARS,
    "TypeNode": _PRIMITIVES | _NUMPY_SCALARS,
}
SKOPS_SCHEMA = "schema.json"
#: Largest ``schema.json`` read [bytes]; the project's models stay under 100 kB.
SKOPS_SCHEMA_MAX_BYTES = 16 * 1024 * 1024


def _skops_nodes(node: Any, where: str) -> Iterator[tuple[str, dict[str, Any]]]:
    if isinstance(node, dict):
        if "__loader__" in node or "__class__" in node or "__module__" in node:
            yield where, node
        for key, value in node.items():
            yield from _skops_nodes(value, f"{where}.{key}")
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from _skops_nodes(value, f"{where}[{i}]")


def audit_skops(path: str | Path) -> list[str]:
    """Check every node of a ``.skops`` file against :data:`SKOPS_ALLOWED` without loading it.

    Args:
        path: the ``.skops`` file.

    Returns:
        The fully qualified types skops itself does not trust by default but the allow-list
        does (pass them as ``trusted`` to ``skops.io.load``).

    Raises:
        UntrustedFileError: a node's loader or type is not allowed, or the schema is malformed.
    """
    file = Path(path)
    try:
        with zipfile.ZipFile(file) as archive:
            info = archive.getinfo(SKOPS_SCHEMA)
            if info.file_size > SKOPS_SCHEMA_MAX_BYTES:
                raise UntrustedFileError(f"{file}: {SKOPS_SCHEMA} is {info.file_size} bytes")
            schema = json.loads(archive.read(info))
    except UntrustedFileError:
        raise
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise UntrustedFileError(f"{file}: not a skops file: {exc}") from None
    seen: set[str] = set()
    for where, node in _skops_nodes(schema, "schema"):
        loader, module, cls = node.get("__loader__"), node.get("__module__"), node.get("__class__")
        if not all(isinstance(v, str) for v in (loader, module, cls)):
            raise UntrustedFileError(f"{file}: malformed node at {where}")
        name = f"{module}.{cls}"
        if name not in SKOPS_ALLOWED.get(str(loader), frozenset()):
            raise UntrustedFileError(
                f"{file}: refuses to load type {name} with loader {loader} at {where} "
                "(not among the types the project's models contain)"
            )
        seen.add(name)
    return sorted(n for n in seen if n.startswith("stylepredict."))


#: The globals of a pickled ``state_dict`` of float/int tensors written by ``torch.save``.
TORCH_STATE_GLOBALS = frozenset(
    {
        "collections.OrderedDict",
        "torch._utils._rebuild_tensor_v2",
        "torch.FloatStorage",
        "torch.DoubleStorage",
        "torch.LongStorage",
        "torch.IntStorage",
        "torch.BoolStorage",
    }
)
#: The pickle opcodes such a file uses (no INST/OBJ/NEWOBJ/BUILD/EXT/STACK_GLOBAL).
TORCH_STATE_OPCODES = frozenset(
    {
        "PROTO",
        "FRAME",
        "STOP",
        "MARK",
        "GLOBAL",
        "REDUCE",
        "BINPERSID",
        "EMPTY_DICT",
        "EMPTY_TUPLE",
        "EMPTY_LIST",
        "SETITEM",
        "SETITEMS",
        "APPEND",
        "APPENDS",
        "TUPLE",
        "TUPLE1",
        "TUPLE2",
        "TUPLE3",
        "BINPUT",
        "LONG_BINPUT",
        "MEMOIZE",
        "BINGET",
        "LONG_BINGET",
        "BININT",
        "BININT1",
        "BININT2",
        "LONG1",
        "BINFLOAT",
        "NONE",
        "NEWTRUE",
        "NEWFALSE",
        "BINUNICODE",
        "SHORT_BINUNICODE",
    }
)


def audit_torch_weights(path: str | Path) -> None:
    """Check the pickle inside a ``torch.save`` zip without running it.

    Args:
        path: the ``.pt`` file.

    Raises:
        UntrustedFileError: not a torch zip, or a global / opcode outside the allow-lists.
    """
    file = Path(path)
    try:
        with zipfile.ZipFile(file) as archive:
            pickles = [n for n in archive.namelist() if n.endswith(".pkl")]
            if len(pickles) != 1 or not pickles[0].endswith("/data.pkl"):
                raise UntrustedFileError(
                    f"{file}: not a torch state_dict file (pickles: {pickles[:3]})"
                )
            data = archive.read(pickles[0])
    except UntrustedFileError:
        raise
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise UntrustedFileError(f"{file}: not a torch zip file: {exc}") from None
    try:
        for op, arg, pos in pickletools.genops(data):
            if op.name not in TORCH_STATE_OPCODES:
                raise UntrustedFileError(
                    f"{file}: refuses pickle opcode {op.name} at byte {pos} (not in a state_dict)"
                )
            if op.name == "GLOBAL":
                name = str(arg).replace(" ", ".", 1)
                if name not in TORCH_STATE_GLOBALS:
                    raise UntrustedFileError(
                        f"{file}: refuses to load global {name} (a state_dict holds tensors only)"
                    )
    except UntrustedFileError:
        raise
    except ValueError as exc:  # pickletools on a damaged stream
        raise UntrustedFileError(f"{file}: damaged pickle: {exc}") from None


def check_state_dict(state: object, path: str | Path) -> dict[str, Any]:
    """Require a flat mapping of parameter names to plain tensors.

    Args:
        state: what ``torch.load(weights_only=True)`` returned.
        path: the file, for the message.

    Returns:
        The state as a dict.

    Raises:
        UntrustedFileError: anything else (nested objects, tensor subclasses, other values).
    """
    import torch

    if not isinstance(state, Mapping):
        raise UntrustedFileError(f"{path}: expected a state_dict, got {type(state).__name__}")
    for key, value in state.items():
        if not isinstance(key, str) or type(value) is not torch.Tensor:
            raise UntrustedFileError(
                f"{path}: state_dict entry {key!r} is a {type(value).__name__}, not a tensor"
            )
    return dict(state)
