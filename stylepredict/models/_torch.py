"""Training machinery shared by the torch classifiers (MLP, RNN): losses, seeding, devices, I/O.

Seeding: every fit runs inside ``torch.random.fork_rng`` seeded with ``random_state``, so the
weights' initialisation and the batch order are functions of the seed alone and the caller's
global torch RNG is left as it was (no hidden global state).

Saving: a model is a folder holding ``config.json`` (kind, hyper-parameters, classes, sizes) and
``weights.pt`` (a ``state_dict`` of tensors only, read back with
``torch.load(..., weights_only=True)``, which refuses pickled objects). Nothing is unpickled.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
import torch.nn.functional as F

from stylepredict.models.base import ModelError

LOSSES = ("squared_error", "cross_entropy")
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "weights.pt"


@contextmanager
def torch_threads(n_threads: int | None) -> Iterator[None]:
    """Run a block with ``n_threads`` intra-op CPU threads, restoring the previous count.

    **Decision:** the torch classifiers default to one thread. Their networks are small (tens of
    units), so a step is dominated by per-operation overhead, and with more threads than idle
    cores the threads spin against each other: on the shared 2-core machine one thread trained
    the MLP 9× and the RNN ~50× faster than two (measured 2026-12-13, load ≈ 14).
    ``None`` leaves torch's setting alone.
    """
    if n_threads is None:
        yield
        return
    if int(n_threads) < 1:
        raise ModelError(f"n_threads must be at least 1 or None, got {n_threads}")
    previous = torch.get_num_threads()
    torch.set_num_threads(int(n_threads))
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def resolve_device(device: str) -> torch.device:
    """``"cpu"``, ``"cuda"``, ``"cuda:1"``, ``"mps"`` or ``"auto"`` (CUDA when available).

    Raises:
        ModelError: an unknown device, or CUDA asked for but absent.
    """
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ModelError(f"unknown torch device {device!r}: {exc}") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ModelError(f"device {device!r} asked for but CUDA is not available")
    return dev


def behaviour_loss(
    logits: torch.Tensor, targets: torch.Tensor, weights: torch.Tensor, loss: str
) -> torch.Tensor:
    """Class-weighted loss of a batch.

    ``squared_error`` is the paper's Σ_i ||y_i − Φ(ζ_i)||² with y one-hot and Φ the softmax
    output (SPEC §7); ``cross_entropy`` is the usual negative log-likelihood. Each sample's term
    is multiplied by its class weight; the batch loss is the weighted mean.

    Raises:
        ModelError: an unknown loss name.
    """
    if loss == "squared_error":
        probs = torch.softmax(logits, dim=1)
        onehot = F.one_hot(targets, num_classes=logits.shape[1]).to(probs.dtype)
        per_sample = ((probs - onehot) ** 2).sum(dim=1)
    elif loss == "cross_entropy":
        per_sample = F.cross_entropy(logits, targets, reduction="none")
    else:
        raise ModelError(f"unknown loss {loss!r} (expected one of {LOSSES})")
    return (per_sample * weights).sum() / weights.sum().clamp_min(1e-12)


def check_training_params(
    loss: str, epochs: int, batch_size: int, learning_rate: float, weight_decay: float
) -> None:
    """Validate the hyper-parameters every torch classifier shares.

    Raises:
        ModelError: a value out of range.
    """
    if loss not in LOSSES:
        raise ModelError(f"unknown loss {loss!r} (expected one of {LOSSES})")
    if int(epochs) < 1:
        raise ModelError(f"epochs must be at least 1, got {epochs}")
    if int(batch_size) < 1:
        raise ModelError(f"batch_size must be at least 1, got {batch_size}")
    if not (learning_rate > 0 and math.isfinite(learning_rate)):
        raise ModelError(f"learning_rate must be positive, got {learning_rate}")
    if weight_decay < 0:
        raise ModelError(f"weight_decay must be non-negative, got {weight_decay}")


def classes_to_json(classes: np.ndarray) -> list[Any]:
    """Classes as JSON values (str or int)."""
    return [c.item() if hasattr(c, "item") else c for c in classes]


def write_model_folder(
    path: str | Path,
    kind: str,
    params: dict[str, Any],
    extra: dict[str, Any],
    state: dict[str, Any],
) -> Path:
    """Write ``config.json`` and ``weights.pt`` into folder ``path`` (created if needed).

    Raises:
        ModelError: the folder cannot be written.
    """
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        config = {"kind": kind, "params": _jsonable(params), **extra}
        (folder / CONFIG_FILE).write_text(json.dumps(config, indent=2))
        torch.save({k: v.detach().cpu() for k, v in state.items()}, folder / WEIGHTS_FILE)
    except OSError as exc:
        raise ModelError(f"{folder}: cannot write model: {exc}") from exc
    return folder


def read_model_folder(path: str | Path, kind: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """Read a folder written by ``write_model_folder``; tensors only (``weights_only=True``).

    Raises:
        ModelError: missing or unreadable files, or a model of another kind.
    """
    folder = Path(path)
    try:
        config = json.loads((folder / CONFIG_FILE).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ModelError(f"{folder / CONFIG_FILE}: cannot read model config: {exc}") from None
    if config.get("kind") != kind:
        raise ModelError(f"{folder}: holds a {config.get('kind')!r} model, not {kind!r}")
    from stylepredict.safeload import UntrustedFileError, audit_torch_weights, check_state_dict

    weights = folder / WEIGHTS_FILE
    try:
        audit_torch_weights(weights)
        state = torch.load(weights, map_location="cpu", weights_only=True)
        state = check_state_dict(state, weights)
    except UntrustedFileError as exc:
        raise ModelError(f"cannot read weights: {exc}") from None
    except Exception as exc:  # torch raises UnpicklingError, RuntimeError, OSError...
        raise ModelError(f"{weights}: cannot read weights: {exc}") from None
    return config, state


def _jsonable(params: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in params.items():
        out[k] = list(v) if isinstance(v, tuple) else v
    return out


class TorchClassifierMixin:
    """What the torch classifiers share: thread-limited ``fit``/``predict_proba`` around their
    ``_fit``/``_predict_proba``, ``predict``, the fitted check and ``save``.

    A subclass sets ``_KIND`` (its name in ``config.json``) and implements ``_fit``,
    ``_predict_proba`` and ``load``; it stores ``network_``, ``classes_``, ``mean_``,
    ``scale_`` and ``n_features_in_`` when fitted.
    """

    _KIND = ""
    n_threads: int | None
    network_: torch.nn.Module
    classes_: np.ndarray
    mean_: np.ndarray
    scale_: np.ndarray
    n_features_in_: int

    def _fit(self, X: Any, y: Any) -> Any:
        raise NotImplementedError

    def _predict_proba(self, X: Any) -> np.ndarray:
        raise NotImplementedError

    if TYPE_CHECKING:  # provided by sklearn's BaseEstimator, after this mixin in the MRO

        def get_params(self, deep: bool = True) -> dict[str, Any]: ...

    def fit(self, X: Any, y: Any) -> Any:
        """Train on ``X`` and labels ``y`` (with ``n_threads`` CPU threads).

        Returns:
            self.

        Raises:
            ModelError: bad inputs, one class only, bad parameters.
        """
        with torch_threads(self.n_threads):
            return self._fit(X, y)

    def predict_proba(self, X: Any) -> np.ndarray:
        """Class probabilities (n × K), columns in the order of ``classes_``.

        Raises:
            NotFittedModelError: before ``fit``.
            ModelError: bad inputs.
        """
        with torch_threads(self.n_threads):
            return self._predict_proba(X)

    def predict(self, X: Any) -> np.ndarray:
        """The most probable class per row (or sequence).

        Raises:
            NotFittedModelError: before ``fit``.
            ModelError: bad inputs.
        """
        proba = self.predict_proba(X)
        return np.asarray(self.classes_[np.argmax(proba, axis=1)])

    def _check_fitted(self) -> None:
        from stylepredict.models.base import NotFittedModelError

        if not hasattr(self, "network_"):
            raise NotFittedModelError(f"{type(self).__name__} is not fitted; call fit first")

    def save(self, path: str | Path) -> Path:
        """Write the fitted model to folder ``path`` (config.json + weights.pt, no pickle).

        Raises:
            NotFittedModelError: before ``fit``.
            ModelError: the folder cannot be written.
        """
        self._check_fitted()
        state = dict(self.network_.state_dict())
        state["_mean"] = torch.as_tensor(self.mean_)
        state["_scale"] = torch.as_tensor(self.scale_)
        extra = {"classes": classes_to_json(self.classes_), "n_features": self.n_features_in_}
        return write_model_folder(path, self._KIND, self.get_params(), extra, state)
