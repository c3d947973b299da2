"""Multi-layer perceptron on per-agent features, in torch (the paper's best classifier).

Inputs are standardised with the training set's mean and standard deviation (kept with the
weights). Hidden layers use ReLU; the output is a softmax over the classes. The default loss is
the paper's squared error between one-hot label and softmax output (SPEC §7), class-weighted;
``loss="cross_entropy"`` is the alternative. Trained with Adam on mini-batches.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from sklearn.base import BaseEstimator, ClassifierMixin
from torch import nn

from stylepredict.models._torch import (
    TorchClassifierMixin,
    behaviour_loss,
    check_training_params,
    read_model_folder,
    resolve_device,
)
from stylepredict.models.base import (
    ModelError,
    as_feature_matrix,
    balanced_class_weights,
    encode_labels,
)


def _build_mlp(n_in: int, hidden: tuple[int, ...], n_out: int, dropout: float) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = n_in
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        width = h
    layers.append(nn.Linear(width, n_out))
    return nn.Sequential(*layers)


class MLPClassifier(TorchClassifierMixin, ClassifierMixin, BaseEstimator):
    """Feed-forward network on feature vectors, scikit-learn estimator API.

    Args:
        hidden_sizes: widths of the hidden layers.
        loss: ``"squared_error"`` (the paper's, default) or ``"cross_entropy"``.
        epochs: passes over the training set.
        batch_size: samples per Adam step.
        learning_rate: Adam step size.
        weight_decay: L2 penalty (Adam ``weight_decay``).
        dropout: dropout probability after each hidden layer.
        class_weight: ``"balanced"`` (inverse class frequency, default), a mapping from class
            to weight, or None.
        random_state: seed of initialisation and batch order.
        n_threads: intra-op CPU threads during fit and predict (``_torch.torch_threads``;
            default 1, None: torch's own setting).
        device: torch device (``"cpu"``, ``"cuda"``, ``"auto"``).
        min_updates: at least this many Adam steps, whatever ``epochs`` says. **Decision:** a
            small training set (tens of agents, one batch per epoch) would otherwise get only
            ``epochs`` steps and stop far from convergence; large sets are unaffected.
    """

    _KIND = "mlp"

    def __init__(
        self,
        hidden_sizes: tuple[int, ...] = (64, 64),
        loss: str = "squared_error",
        epochs: int = 40,
        batch_size: int = 256,
        learning_rate: float = 3e-3,
        weight_decay: float = 1e-4,
        dropout: float = 0.0,
        class_weight: str | dict[Any, float] | None = "balanced",
        random_state: int = 0,
        device: str = "cpu",
        n_threads: int | None = 1,
        min_updates: int = 400,
    ) -> None:
        self.hidden_sizes = hidden_sizes
        self.loss = loss
        self.epochs = epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.dropout = dropout
        self.class_weight = class_weight
        self.random_state = random_state
        self.device = device
        self.n_threads = n_threads
        self.min_updates = min_updates

    def _fit(self, X: Any, y: Any) -> MLPClassifier:
        """Train on features ``X`` (n × F) and labels ``y``.

        Returns:
            self.

        Raises:
            ModelError: bad shapes, non-finite features, one class only, bad parameters.
        """
        check_training_params(
            self.loss, self.epochs, self.batch_size, self.learning_rate, self.weight_decay
        )
        if not (self.class_weight in ("balanced", None) or isinstance(self.class_weight, dict)):
            raise ModelError(
                "class_weight must be 'balanced', a {class: weight} mapping or None, "
                f"got {self.class_weight!r}"
            )
        X_arr = as_feature_matrix(X, estimator=type(self).__name__)
        classes, codes = encode_labels(y, type(self).__name__)
        if X_arr.shape[0] != codes.size:
            raise ModelError(f"{X_arr.shape[0]} feature rows but {codes.size} labels")
        dev = resolve_device(self.device)
        mean = X_arr.mean(axis=0)
        scale = X_arr.std(axis=0)
        scale[scale < 1e-12] = 1.0
        Xs = torch.as_tensor((X_arr - mean) / scale, dtype=torch.float32, device=dev)
        targets = torch.as_tensor(codes, device=dev)
        if isinstance(self.class_weight, dict):
            cw = np.array([float(self.class_weight.get(c, 1.0)) for c in classes.tolist()])
        elif self.class_weight == "balanced":
            cw = balanced_class_weights(codes, classes.size)
        else:
            cw = np.ones(classes.size)
        sample_w = torch.as_tensor(cw[codes], dtype=torch.float32, device=dev)
        hidden = tuple(int(h) for h in self.hidden_sizes)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(self.random_state))
            net = _build_mlp(X_arr.shape[1], hidden, classes.size, float(self.dropout)).to(dev)
            generator = torch.Generator().manual_seed(int(self.random_state))
            opt = torch.optim.Adam(
                net.parameters(), lr=self.learning_rate, weight_decay=self.weight_decay
            )
            n = Xs.shape[0]
            bs = min(int(self.batch_size), n)
            net.train()
            per_epoch = -(-n // bs)
            epochs = max(int(self.epochs), -(-int(self.min_updates) // per_epoch))
            for _ in range(epochs):
                order = torch.randperm(n, generator=generator).to(dev)
                for start in range(0, n, bs):
                    idx = order[start : start + bs]
                    opt.zero_grad(set_to_none=True)
                    batch_loss = behaviour_loss(
                        net(Xs[idx]), targets[idx], sample_w[idx], self.loss
                    )
                    batch_loss.backward()  # type: ignore[no-untyped-call]
                    opt.step()
        net.eval()
        self.classes_ = classes
        self.n_features_in_ = X_arr.shape[1]
        self.network_ = net.cpu()
        self.mean_ = mean
        self.scale_ = scale
        return self

    def _predict_proba(self, X: Any) -> np.ndarray:
        """Class probabilities (n × K), columns in the order of ``classes_``.

        Raises:
            NotFittedModelError: before ``fit``.
            ModelError: bad features.
        """
        self._check_fitted()
        X_arr = as_feature_matrix(X, self.n_features_in_, type(self).__name__)
        Xs = torch.as_tensor((X_arr - self.mean_) / self.scale_, dtype=torch.float32)
        with torch.inference_mode():
            return torch.softmax(self.network_(Xs), dim=1).numpy().astype(np.float64)

    @classmethod
    def load(cls, path: str | Path) -> MLPClassifier:
        """Read a model written by ``save`` (tensors only, ``weights_only=True``).

        Raises:
            ModelError: missing, corrupt or foreign files.
        """
        config, state = read_model_folder(path, "mlp")
        params = dict(config["params"])
        params["hidden_sizes"] = tuple(params["hidden_sizes"])
        model = cls(**params)
        classes = np.asarray(config["classes"])
        mean = state.pop("_mean").numpy()
        scale = state.pop("_scale").numpy()
        net = _build_mlp(
            int(config["n_features"]), params["hidden_sizes"], classes.size, params["dropout"]
        )
        try:
            net.load_state_dict(state)
        except RuntimeError as exc:
            raise ModelError(f"{path}: weights do not fit the config: {exc}") from None
        net.eval()
        model.classes_ = classes
        model.n_features_in_ = int(config["n_features"])
        model.network_ = net
        model.mean_ = mean
        model.scale_ = scale
        return model
