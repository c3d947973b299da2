"""Benchmark: all six models (and the majority baseline) on 10,000 agents, 5-fold CV.

Targets: total wall time under 2 minutes on the 2-core project machine; inference for
one agent's features under 1 ms. References measured in the same run: scikit-learn's own
``MLPClassifier`` (same hidden sizes, same epochs) trained on the same fold for the torch MLP,
and scikit-learn ``LogisticRegression.predict_proba`` on one row for single-agent inference.

Run:  .venv/bin/pytest -m benchmark -s -p no:cacheprovider benchmarks/bench_models.py
Env:  BENCH_MODELS_N (agents, default 10000), BENCH_MODELS_TUNE=1 (nested search on).
"""

from __future__ import annotations

import functools
import os
import time
from collections.abc import Callable

import numpy as np
import polars as pl
import pytest

from stylepredict.models import make_model
from stylepredict.models.dane import dane_embedding
from stylepredict.models.evaluation import compare_models
from stylepredict.models.inputs import ModelInputs

N_AGENTS = int(os.environ.get("BENCH_MODELS_N", "10000"))
TUNE = os.environ.get("BENCH_MODELS_TUNE", "0") == "1"
N_FEATURES = 32  # the engine's FEATURE_COLUMNS count
N_CHANNELS = 6  # the engine's SEQUENCE_COLUMNS count
AGENTS_PER_EPISODE = 25


def _synthetic(n: int, seed: int = 0) -> tuple[ModelInputs, pl.DataFrame]:
    rng = np.random.default_rng(seed)
    y = np.where(rng.random(n) < 0.3, "aggressive", "conservative")
    signal = (y == "aggressive").astype(float)
    X = rng.normal(size=(n, N_FEATURES))
    X[:, :4] += 1.2 * signal[:, None]
    cheung = rng.normal(size=(n, 12))
    cheung[:, :2] += 0.8 * signal[:, None]
    seqs = []
    for s in signal:
        T = int(rng.integers(100, 400))
        arr = rng.normal(0, 0.5, size=(T, N_CHANNELS))
        arr[:, 3] += (0.5 + s) * np.linspace(0, 1, T)
        seqs.append(arr)
    episodes = np.array([f"ep{i // AGENTS_PER_EPISODE}" for i in range(n)])
    keys = pl.DataFrame({"episode_id": episodes, "agent_id": [f"a{i}" for i in range(n)]})
    # each agent meets ~6 others of its episode
    i = rng.integers(0, n, size=3 * n)
    j = (i // AGENTS_PER_EPISODE) * AGENTS_PER_EPISODE + rng.integers(0, AGENTS_PER_EPISODE, 3 * n)
    j = np.minimum(j, n - 1)
    edges = pl.DataFrame(
        {"episode_id": episodes[i], "agent_i": keys["agent_id"].gather(i),
         "agent_j": keys["agent_id"].gather(j)}
    )  # fmt: skip
    t0 = time.perf_counter()
    dane = dane_embedding(keys, edges, cheung)
    print(f"DANE spectral embedding of {n} agents: {time.perf_counter() - t0:.2f} s")
    inputs = ModelInputs(
        keys=keys, features=X, sequences=seqs, matrices={"cheung": cheung, "dane": dane}
    )
    labels = keys.with_columns(pl.Series("behavior", y))
    return inputs, labels


def _median_call_ms(fn: Callable[[], object], repeats: int = 200) -> float:
    times: list[float] = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


@pytest.mark.benchmark
def test_all_models_5fold_cv() -> None:
    inputs, labels = _synthetic(N_AGENTS)
    t0 = time.perf_counter()
    result = compare_models(
        pl.DataFrame(), labels, inputs=inputs, n_splits=5, tune=TUNE, permutation_rounds=0
    )
    total = time.perf_counter() - t0
    print(f"\n{N_AGENTS} agents, 5-fold CV, nested search {'on' if TUNE else 'off'}")
    print(result.table.select("model", "weighted_accuracy", "fit_seconds"))
    print(f"total wall time {total:.1f} s (target < 120 s): ratio to target {total / 120:.2f}")

    # reference for the MLP: scikit-learn's MLPClassifier, same data and epochs, one fold
    from sklearn.neural_network import MLPClassifier as SkMLP

    n_train = int(0.8 * N_AGENTS)
    X, y = inputs.features[:n_train], labels["behavior"].to_numpy()[:n_train]
    t0 = time.perf_counter()
    ours = make_model("mlp").fit(X, y)
    t_ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    SkMLP(hidden_layer_sizes=(64, 64), max_iter=ours.epochs, batch_size=256, random_state=0).fit(
        X, y
    )
    t_ref = time.perf_counter() - t0
    print(f"MLP fit on {n_train}: torch {t_ours:.2f} s, sklearn {t_ref:.2f} s, "
          f"ratio {t_ours / t_ref:.2f}")  # fmt: skip

    # single-agent inference
    one = inputs.features[:1]
    ref_lr = make_model("lr").fit(X, y)
    ref_ms = _median_call_ms(lambda: ref_lr.predict_proba(one))
    print(f"single-agent inference, median of 200 (target < 1 ms); reference sklearn LR "
          f"{ref_ms:.3f} ms")  # fmt: skip
    for name in ("lr", "svm", "mlp", "cheung", "dane"):
        source = {"cheung": inputs.cheung, "dane": inputs.dane}.get(name, inputs.features)
        assert source is not None, f"no {name} inputs"
        model = ours if name == "mlp" else make_model(name).fit(source[:n_train], y)
        ms = _median_call_ms(functools.partial(model.predict_proba, source[:1]))
        print(f"  {name:7s} {ms:.3f} ms (ratio to LR reference {ms / ref_ms:.2f})")
    sequences = inputs.sequences
    assert sequences is not None, "no sequences for the RNN"
    rnn = make_model("rnn", epochs=1).fit(sequences[:2000], labels["behavior"][:2000])
    seq = sequences[:1]
    ms = _median_call_ms(lambda: rnn.predict_proba(seq))
    print(f"  rnn     {ms:.3f} ms (one {sequences[0].shape} sequence)")
