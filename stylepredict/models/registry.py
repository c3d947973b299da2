"""One name per model, one factory, one save/load door.

``make_model(name)`` builds an unfitted estimator for each name of ``MODEL_NAMES``; the
comparison loop (``stylepredict.models.evaluation``) and the CLI only know these names.
``PARAM_GRIDS`` are the small grids searched by the *inner* loop of nested cross-validation.

Saving (SPEC: no pickle of untrusted data):

- torch models (``mlp``, ``rnn``): a folder with ``config.json`` and ``weights.pt`` (a
  ``state_dict`` of tensors, read with ``torch.load(..., weights_only=True)``);
- scikit-learn models: a folder with ``config.json`` and ``model.skops``. Loading first reads
  the file's schema itself (``stylepredict.safeload.audit_skops``) and refuses it unless every
  node is one of the exact (loader, type) pairs the project's models contain; only then is
  skops asked to build the objects, trusting exactly those types.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from stylepredict.models.base import ModelError

MODEL_NAMES: tuple[str, ...] = ("lr", "svm", "rnn", "mlp", "dane", "cheung", "majority")
#: What each model reads: summary features, per-frame sequences, DANE embedding, Cheung features.
MODEL_INPUTS: dict[str, str] = {
    "lr": "features",
    "svm": "features",
    "mlp": "features",
    "rnn": "sequences",
    "dane": "dane",
    "cheung": "cheung",
    "majority": "features",
}
#: Inner-loop grids of nested CV (keys are ``set_params`` names). Torch models use fixed
#: defaults: a grid over them would multiply the cost of the comparison by the grid size.
PARAM_GRIDS: dict[str, dict[str, list[Any]]] = {
    "lr": {"clf__C": [0.1, 1.0, 10.0]},
    "svm": {"C": [1.0, 10.0]},
    "dane": {"clf__C": [0.1, 1.0, 10.0]},
    "cheung": {"clf__C": [0.1, 1.0, 10.0]},
}
CONFIG_FILE = "config.json"
SKOPS_FILE = "model.skops"


def make_model(name: str, random_state: int = 0, device: str = "cpu", **params: Any) -> Any:
    """An unfitted estimator for ``name`` (one of ``MODEL_NAMES``).

    Args:
        name: model name.
        random_state: seed passed to the estimator.
        device: torch device for ``mlp`` and ``rnn`` (ignored by the others).
        **params: hyper-parameters passed on (``set_params`` names).

    Returns:
        The estimator.

    Raises:
        ModelError: an unknown name or parameter.
    """
    from sklearn.dummy import DummyClassifier

    from stylepredict.models.cheung import make_cheung
    from stylepredict.models.dane import make_dane_classifier
    from stylepredict.models.linear import SVMClassifier, make_logistic_regression
    from stylepredict.models.mlp import MLPClassifier
    from stylepredict.models.rnn import SequenceRNNClassifier

    model: Any
    if name == "lr":
        model = make_logistic_regression(random_state=random_state)
    elif name == "svm":
        model = SVMClassifier(random_state=random_state)
    elif name == "mlp":
        model = MLPClassifier(random_state=random_state, device=device)
    elif name == "rnn":
        model = SequenceRNNClassifier(random_state=random_state, device=device)
    elif name == "dane":
        model = make_dane_classifier(random_state=random_state)
    elif name == "cheung":
        model = make_cheung(random_state=random_state)
    elif name == "majority":
        model = DummyClassifier(strategy="most_frequent")
    else:
        raise ModelError(f"unknown model {name!r} (expected one of {MODEL_NAMES})")
    if params:
        try:
            model.set_params(**params)
        except ValueError as exc:
            raise ModelError(f"model {name!r}: {exc}") from None
    return model


def save_model(model: Any, path: str | Path) -> Path:
    """Save a fitted model into folder ``path`` without pickle.

    Raises:
        ModelError: unfitted model or unwritable folder.
    """
    from stylepredict.models.mlp import MLPClassifier
    from stylepredict.models.rnn import SequenceRNNClassifier

    if isinstance(model, MLPClassifier | SequenceRNNClassifier):
        return model.save(path)
    import skops.io as sio
    from sklearn.exceptions import NotFittedError
    from sklearn.utils.validation import check_is_fitted

    try:
        check_is_fitted(model)
    except NotFittedError as exc:
        raise ModelError(f"cannot save an unfitted model: {exc}") from None
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        sio.dump(model, folder / SKOPS_FILE)
        (folder / CONFIG_FILE).write_text(
            json.dumps({"kind": "sklearn", "type": type(model).__name__}, indent=2)
        )
    except OSError as exc:
        raise ModelError(f"{folder}: cannot write model: {exc}") from exc
    return folder


def load_model(path: str | Path) -> Any:
    """Load a model saved by ``save_model``.

    Raises:
        ModelError: missing or corrupt files, or a skops file holding a type outside the
            allow-list.
    """
    folder = Path(path)
    try:
        config = json.loads((folder / CONFIG_FILE).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ModelError(f"{folder / CONFIG_FILE}: cannot read model config: {exc}") from None
    kind = config.get("kind")
    if kind == "mlp":
        from stylepredict.models.mlp import MLPClassifier

        return MLPClassifier.load(folder)
    if kind == "rnn":
        from stylepredict.models.rnn import SequenceRNNClassifier

        return SequenceRNNClassifier.load(folder)
    if kind != "sklearn":
        raise ModelError(f"{folder}: unknown model kind {kind!r}")
    import skops.io as sio

    from stylepredict.safeload import UntrustedFileError, audit_skops

    file = folder / SKOPS_FILE
    try:
        allowed = audit_skops(file)
    except UntrustedFileError as exc:
        raise ModelError(f"untrusted model file: {exc}") from None
    try:
        untrusted = sio.get_untrusted_types(file=file)
    except Exception as exc:  # skops raises assorted errors on corrupt zips
        raise ModelError(f"{file}: cannot read: {exc}") from None
    refused = sorted(set(untrusted) - set(allowed))
    if refused:
        raise ModelError(f"{file}: refuses to load untrusted type(s) {refused}")
    try:
        return sio.load(file, trusted=allowed)
    except Exception as exc:
        raise ModelError(f"{file}: cannot load: {exc}") from None
