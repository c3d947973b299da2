"""Recurrent classifier over each agent's per-frame sequence (GRU or LSTM), in torch.

``X`` is a sequence of arrays, one per agent, of shape (T_i, F): the per-frame centrality
series (and whatever else the engine's ``agent_sequences`` puts in). Lengths differ; batches
are zero-padded and packed (``pack_padded_sequence``), so padding never reaches the recurrent
cell, and the class is read off the last hidden state of the true last frame.

**Decision:** sequences longer than ``max_steps`` are subsampled at evenly spaced frames
(first and last kept) before training and prediction. A 40 s track at 10 Hz has 400 frames;
the centrality series are smooth (they come from polynomial fits), so 48 samples keep their
shape while making CPU training ~8× cheaper. ``max_steps=None`` keeps every frame.

Frame features are standardised with the mean and standard deviation over all training frames.
Default loss: cross-entropy (the paper does not give the RNN's loss); class-weighted.
"""

from __future__ import annotations

from collections.abc import Sequence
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
    balanced_class_weights,
    encode_labels,
)

CELLS = ("gru", "lstm")


class _SequenceNet(nn.Module):
    def __init__(self, n_in: int, hidden: int, layers: int, cell: str, n_out: int) -> None:
        super().__init__()
        rnn_cls = nn.GRU if cell == "gru" else nn.LSTM
        self.rnn = rnn_cls(n_in, hidden, num_layers=layers, batch_first=True)
        self.head = nn.Linear(hidden, n_out)

    def forward(self, x: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        # Padding sits after each sequence's end and the cell runs forwards only, so the output
        # at frame length-1 has never seen padding: reading it there is the mask.
        out, _ = self.rnn(x)
        last = (lengths - 1).to(out.device)
        logits: torch.Tensor = self.head(out[torch.arange(out.shape[0], device=out.device), last])
        return logits


def _as_sequences(X: Any, n_features: int | None) -> list[np.ndarray]:
    if isinstance(X, np.ndarray) and X.ndim == 3:
        seqs = list(X.astype(np.float64))
    elif isinstance(X, Sequence | np.ndarray):
        seqs = []
        for i, s in enumerate(X):
            try:
                arr = np.asarray(s, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise ModelError(f"sequence {i}: not numeric: {exc}") from None
            if arr.ndim == 1:
                arr = arr[:, None]
            seqs.append(arr)
    else:
        raise ModelError(f"X must be a list of (T, F) arrays, got {type(X).__name__}")
    if not seqs:
        raise ModelError("no sequences")
    width = n_features if n_features is not None else seqs[0].shape[1]
    for i, s in enumerate(seqs):
        if s.ndim != 2 or s.shape[0] == 0:
            raise ModelError(f"sequence {i}: expected a non-empty (T, F) array, got {s.shape}")
        if s.shape[1] != width:
            raise ModelError(f"sequence {i}: {s.shape[1]} features, expected {width}")
        if not np.isfinite(s).all():
            raise ModelError(
                f"sequence {i}: non-finite value at frame {np.argwhere(~np.isfinite(s))[0][0]}"
            )
    return seqs


def _subsample(seq: np.ndarray, max_steps: int | None) -> np.ndarray:
    if max_steps is None or seq.shape[0] <= max_steps:
        return seq
    idx = np.unique(np.round(np.linspace(0, seq.shape[0] - 1, max_steps)).astype(np.int64))
    return seq[idx]


class SequenceRNNClassifier(TorchClassifierMixin, ClassifierMixin, BaseEstimator):
    """GRU/LSTM over per-frame sequences, scikit-learn estimator API.

    Args:
        cell: ``"gru"`` (default) or ``"lstm"``.
        hidden_size: width of the recurrent state.
        num_layers: stacked recurrent layers.
        max_steps: subsample longer sequences to this many frames (None: keep all).
        loss: ``"cross_entropy"`` (default) or ``"squared_error"`` (the MLP's paper loss).
        epochs: passes over the training set.
        batch_size: sequences per Adam step.
        learning_rate: Adam step size.
        weight_decay: L2 penalty.
        class_weight: ``"balanced"`` (default) or None.
        random_state: seed of initialisation and batch order.
        n_threads: intra-op CPU threads during fit and predict (``_torch.torch_threads``;
            default 1, None: torch's own setting).
        device: torch device.
    """

    _KIND = "rnn"

    def __init__(
        self,
        cell: str = "gru",
        hidden_size: int = 32,
        num_layers: int = 1,
        max_steps: int | None = 48,
        loss: str = "cross_entropy",
        epochs: int = 20,
        batch_size: int = 256,
        learning_rate: float = 1e-2,
        weight_decay: float = 0.0,
        class_weight: str | None = "balanced",
        random_state: int = 0,
        device: str = "cpu",
        n_threads: int | None = 1,
    ) -> None:
        self.cell = cell
        self.hidden_size = hidden_size
        self.num_layers = num_layers
        self.max_steps = max_steps
        self.loss = loss
        self.epochs = epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.class_weight = class_weight
        self.random_state = random_state
        self.device = device
        self.n_threads = n_threads

    def _pad(self, seqs: list[np.ndarray], dev: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
        seqs = [(_subsample(s, self.max_steps) - self.mean_) / self.scale_ for s in seqs]
        lengths = np.array([s.shape[0] for s in seqs])
        padded = np.zeros((len(seqs), int(lengths.max()), seqs[0].shape[1]), dtype=np.float32)
        for i, s in enumerate(seqs):
            padded[i, : s.shape[0]] = s
        return torch.as_tensor(padded, device=dev), torch.as_tensor(lengths)

    def _fit(self, X: Any, y: Any) -> SequenceRNNClassifier:
        """Train on sequences ``X`` (list of (T_i, F) arrays) and labels ``y``.

        Returns:
            self.

        Raises:
            ModelError: bad sequences, one class only, bad parameters.
        """
        check_training_params(
            self.loss, self.epochs, self.batch_size, self.learning_rate, self.weight_decay
        )
        if self.cell not in CELLS:
            raise ModelError(f"cell must be one of {CELLS}, got {self.cell!r}")
        if self.max_steps is not None and int(self.max_steps) < 1:
            raise ModelError(f"max_steps must be at least 1 or None, got {self.max_steps}")
        seqs = _as_sequences(X, None)
        classes, codes = encode_labels(y, type(self).__name__)
        if len(seqs) != codes.size:
            raise ModelError(f"{len(seqs)} sequences but {codes.size} labels")
        dev = resolve_device(self.device)
        frames = np.concatenate([_subsample(s, self.max_steps) for s in seqs])
        self.mean_ = frames.mean(axis=0)
        scale = frames.std(axis=0)
        scale[scale < 1e-12] = 1.0
        self.scale_ = scale
        padded, lengths = self._pad(seqs, dev)
        targets = torch.as_tensor(codes, device=dev)
        cw = (
            balanced_class_weights(codes, classes.size)
            if self.class_weight == "balanced"
            else np.ones(classes.size)
        )
        sample_w = torch.as_tensor(cw[codes], dtype=torch.float32, device=dev)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(self.random_state))
            net = _SequenceNet(
                padded.shape[2],
                int(self.hidden_size),
                int(self.num_layers),
                self.cell,
                classes.size,
            ).to(dev)
            generator = torch.Generator().manual_seed(int(self.random_state))
            opt = torch.optim.Adam(
                net.parameters(), lr=self.learning_rate, weight_decay=self.weight_decay
            )
            n = padded.shape[0]
            bs = min(int(self.batch_size), n)
            net.train()
            # Length buckets: batches of similar length waste little work on padding.
            by_length = torch.as_tensor(np.argsort(lengths.numpy(), kind="stable"))
            buckets = [by_length[s : s + bs] for s in range(0, n, bs)]
            for _ in range(int(self.epochs)):
                for b in torch.randperm(len(buckets), generator=generator).tolist():
                    bucket = buckets[b]
                    idx = bucket[torch.randperm(bucket.numel(), generator=generator)]
                    batch_len = lengths[idx]
                    x = padded[idx.to(dev), : int(batch_len.max())]
                    opt.zero_grad(set_to_none=True)
                    logits = net(x, batch_len)
                    batch_loss = behaviour_loss(
                        logits, targets[idx.to(dev)], sample_w[idx.to(dev)], self.loss
                    )
                    batch_loss.backward()  # type: ignore[no-untyped-call]
                    nn.utils.clip_grad_norm_(net.parameters(), 5.0)
                    opt.step()
        net.eval()
        self.classes_ = classes
        self.n_features_in_ = int(padded.shape[2])
        self.network_ = net.cpu()
        return self

    def _predict_proba(self, X: Any) -> np.ndarray:
        """Class probabilities (n × K), columns in the order of ``classes_``.

        Raises:
            NotFittedModelError: before ``fit``.
            ModelError: bad sequences.
        """
        self._check_fitted()
        seqs = _as_sequences(X, self.n_features_in_)
        out = []
        with torch.inference_mode():
            for start in range(0, len(seqs), 1024):
                padded, lengths = self._pad(seqs[start : start + 1024], torch.device("cpu"))
                out.append(torch.softmax(self.network_(padded, lengths), dim=1).numpy())
        return np.concatenate(out).astype(np.float64)

    @classmethod
    def load(cls, path: str | Path) -> SequenceRNNClassifier:
        """Read a model written by ``save`` (tensors only, ``weights_only=True``).

        Raises:
            ModelError: missing, corrupt or foreign files.
        """
        config, state = read_model_folder(path, "rnn")
        model = cls(**config["params"])
        classes = np.asarray(config["classes"])
        model.mean_ = state.pop("_mean").numpy()
        model.scale_ = state.pop("_scale").numpy()
        net = _SequenceNet(
            int(config["n_features"]),
            int(model.hidden_size),
            int(model.num_layers),
            model.cell,
            classes.size,
        )
        try:
            net.load_state_dict(state)
        except RuntimeError as exc:
            raise ModelError(f"{path}: weights do not fit the config: {exc}") from None
        net.eval()
        model.classes_ = classes
        model.n_features_in_ = int(config["n_features"])
        model.network_ = net
        return model
