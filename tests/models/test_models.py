"""Estimator API, learning, masking, save/load and the baselines' inputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
import torch
from sklearn.base import clone
from sklearn.model_selection import cross_val_score
from sklearn.utils.class_weight import compute_class_weight

from stylepredict.models import ModelError, NotFittedModelError, load_model, make_model, save_model
from stylepredict.models._torch import behaviour_loss
from stylepredict.models.base import balanced_class_weights
from stylepredict.models.cheung import CHEUNG_FEATURES, trajectory_features
from stylepredict.models.dane import dane_embedding, traffic_adjacency
from stylepredict.models.mlp import MLPClassifier
from stylepredict.models.rnn import SequenceRNNClassifier

FAST = {"mlp": {"epochs": 30, "min_updates": 60}, "rnn": {"epochs": 8, "hidden_size": 8}}


def _plain_params(model: object) -> dict:
    """Hyper-parameters that are values (pipeline steps are compared through their params)."""
    params = model.get_params()  # type: ignore[attr-defined]
    return {k: v for k, v in params.items() if k != "steps" and not hasattr(v, "get_params")}


def _blobs(n: int = 300, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    y = np.where(rng.random(n) < 0.3, "aggressive", "conservative")
    X = rng.normal(size=(n, 5))
    X[:, 0] += np.where(y == "aggressive", 3.0, 0.0)
    return X, y


def _sequences(n: int = 120, seed: int = 0) -> tuple[list[np.ndarray], np.ndarray]:
    rng = np.random.default_rng(seed)
    y = np.where(rng.random(n) < 0.35, "aggressive", "conservative")
    seqs = []
    for label in y:
        T = int(rng.integers(10, 40))
        slope = 2.0 if label == "aggressive" else 0.0
        s = rng.normal(0, 0.3, size=(T, 2))
        s[:, 0] += slope * np.linspace(0, 1, T)
        seqs.append(s)
    return seqs, y


@pytest.mark.parametrize("name", ["lr", "svm", "mlp", "cheung", "dane", "majority"])
def test_clone_and_cross_val_score_work(name: str) -> None:
    X, y = _blobs()
    model = make_model(name, random_state=3, **FAST.get(name, {}))
    twin = clone(model)
    assert _plain_params(twin) == _plain_params(model)
    scores = cross_val_score(model, X, y, cv=3, scoring="balanced_accuracy")
    assert scores.shape == (3,)
    if name == "majority":
        np.testing.assert_allclose(scores, 0.5)
    else:
        assert scores.mean() > 0.85


def test_rnn_estimator_api_and_learning() -> None:
    seqs, y = _sequences()
    model = make_model("rnn", random_state=1, **FAST["rnn"])
    assert _plain_params(clone(model)) == _plain_params(model)
    scores = cross_val_score(model, seqs, y, cv=3, scoring="balanced_accuracy")
    assert scores.mean() > 0.8


def test_rnn_padding_does_not_change_predictions() -> None:
    seqs, y = _sequences(60)
    model = SequenceRNNClassifier(epochs=3, hidden_size=8, random_state=0).fit(seqs, y)
    short = seqs[int(np.argmin([len(s) for s in seqs]))]
    alone = model.predict_proba([short])
    batched = model.predict_proba([short, *seqs])[:1]  # padded to the longest sequence
    np.testing.assert_allclose(alone, batched, atol=1e-6)


@pytest.mark.parametrize("cell", ["gru", "lstm"])
def test_rnn_cells_and_save_load(cell: str, tmp_path: Path) -> None:
    seqs, y = _sequences(50)
    model = SequenceRNNClassifier(cell=cell, epochs=2, hidden_size=4).fit(seqs, y)
    save_model(model, tmp_path / cell)
    back = load_model(tmp_path / cell)
    np.testing.assert_array_equal(back.predict_proba(seqs), model.predict_proba(seqs))


@pytest.mark.parametrize("name", ["lr", "svm", "mlp", "cheung", "majority"])
def test_save_load_round_trip_identical_predictions(name: str, tmp_path: Path) -> None:
    X, y = _blobs(200)
    model = make_model(name, **FAST.get(name, {})).fit(X, y)
    save_model(model, tmp_path / name)
    back = load_model(tmp_path / name)
    np.testing.assert_array_equal(back.predict(X), model.predict(X))
    np.testing.assert_array_equal(back.predict_proba(X), model.predict_proba(X))


class Foreign:  # a type outside the allow-list
    pass


def test_load_refuses_untrusted_types_and_pickles(tmp_path: Path) -> None:
    import skops.io as sio

    folder = tmp_path / "evil"
    folder.mkdir()
    sio.dump({"x": Foreign()}, folder / "model.skops")
    (folder / "config.json").write_text('{"kind": "sklearn"}')
    with pytest.raises(ModelError, match="untrusted"):
        load_model(folder)
    X, y = _blobs(50)
    mlp_dir = save_model(MLPClassifier(epochs=1, min_updates=0).fit(X, y), tmp_path / "mlp")
    torch.save({"weights": Foreign()}, mlp_dir / "weights.pt")  # a pickled object, not tensors
    with pytest.raises(ModelError, match="cannot read weights"):
        load_model(mlp_dir)


def test_unfitted_and_bad_input_errors() -> None:
    with pytest.raises(NotFittedModelError):
        MLPClassifier().predict(np.zeros((2, 3)))
    with pytest.raises(ModelError, match="two classes"):
        MLPClassifier(epochs=1).fit(np.zeros((4, 2)), ["a"] * 4)
    with pytest.raises(ModelError, match="non-finite"):
        MLPClassifier(epochs=1).fit(np.array([[np.nan, 1.0], [0.0, 1.0]]), ["a", "b"])
    with pytest.raises(ModelError, match="loss"):
        MLPClassifier(loss="hinge").fit(np.zeros((4, 2)), ["a", "b"] * 2)
    with pytest.raises(ModelError, match="unknown model"):
        make_model("xgboost")


def test_same_seed_same_model_and_global_rng_untouched() -> None:
    X, y = _blobs(120)
    torch.manual_seed(123)
    before = torch.rand(1)
    torch.manual_seed(123)
    a = MLPClassifier(epochs=5, random_state=7, min_updates=0).fit(X, y).predict_proba(X)
    after = torch.rand(1)
    b = MLPClassifier(epochs=5, random_state=7, min_updates=0).fit(X, y).predict_proba(X)
    np.testing.assert_array_equal(a, b)
    assert torch.equal(before, after)  # the fit ran in a forked RNG


def test_paper_loss_is_weighted_squared_error_of_softmax() -> None:
    logits = torch.tensor([[2.0, 0.0], [0.5, 1.5], [0.0, 0.0]])
    targets = torch.tensor([0, 0, 1])
    weights = torch.tensor([1.0, 2.0, 0.5])
    p = np.exp(logits.numpy()) / np.exp(logits.numpy()).sum(axis=1, keepdims=True)
    onehot = np.eye(2)[targets.numpy()]
    per = ((p - onehot) ** 2).sum(axis=1)
    expected = (per * weights.numpy()).sum() / weights.numpy().sum()
    got = behaviour_loss(logits, targets, weights, "squared_error").item()
    assert got == pytest.approx(expected, rel=1e-6)
    ce = behaviour_loss(logits, targets, weights, "cross_entropy").item()
    nll = -np.log(p[np.arange(3), targets.numpy()])
    assert ce == pytest.approx((nll * weights.numpy()).sum() / weights.numpy().sum(), rel=1e-6)


def test_balanced_weights_match_sklearn() -> None:
    codes = np.array([0, 0, 0, 1, 0, 1, 0])
    ours = balanced_class_weights(codes, 2)
    ref = compute_class_weight("balanced", classes=np.array([0, 1]), y=codes)
    np.testing.assert_allclose(ours, ref)


def test_mlp_both_losses_learn_imbalanced_problem() -> None:
    X, y = _blobs(400, seed=5)
    Xt, yt = _blobs(400, seed=6)
    from stylepredict.evaluation.scores import weighted_accuracy

    for loss in ("squared_error", "cross_entropy"):
        model = MLPClassifier(loss=loss, epochs=30, min_updates=60).fit(X, y)
        assert weighted_accuracy(yt, model.predict(Xt)) > 0.9
        assert model.predict_proba(Xt).sum(axis=1) == pytest.approx(np.ones(len(Xt)))


def _track(agent: str, x: np.ndarray, y: np.ndarray, lane: list[int] | None) -> pl.DataFrame:
    n = x.size
    frames = np.arange(n, dtype=np.int32)
    return pl.DataFrame(
        {
            "episode_id": ["e"] * n,
            "frame": frames,
            "t": frames / 10.0,
            "agent_id": [agent] * n,
            "x": x,
            "y": y,
            "vx": np.gradient(x, 0.1),
            "vy": np.gradient(y, 0.1),
            "lane": pl.Series(lane if lane is not None else [None] * n, dtype=pl.Int16),
        }
    )


def test_trajectory_features_against_direct_computation() -> None:
    t = np.arange(201) / 10.0
    steady = _track("steady", 20.0 * t, np.zeros_like(t), [0] * t.size)
    accel = _track("accel", 10.0 * t + 0.5 * 2.0 * t**2, np.full_like(t, 3.5), [1] * t.size)
    # two lane changes of 3.5 m with no lane column: counted from the lateral offset
    s = np.clip((t - 5) / 2, 0, 1)
    s2 = np.clip((t - 12) / 2, 0, 1)
    lateral = 3.5 * (s * s * (3 - 2 * s)) - 3.5 * (s2 * s2 * (3 - 2 * s2)) + 7.0
    weave = _track("weave", 25.0 * t, lateral, None)
    lanes = [0] * 50 + [1] * 100 + [2] * 51
    laned = _track("laned", 25.0 * t, np.zeros_like(t), lanes)
    feats = trajectory_features(pl.concat([steady, accel, weave, laned])).sort("agent_id")
    rows = {r["agent_id"]: r for r in feats.iter_rows(named=True)}
    assert set(feats.columns) == {"episode_id", "agent_id", *CHEUNG_FEATURES}
    assert rows["steady"]["speed_mean"] == pytest.approx(20.0)
    assert rows["steady"]["accel_abs_mean"] == pytest.approx(0.0, abs=1e-9)
    assert rows["steady"]["lane_changes"] == 0
    # v = 10 + 2 t: mean over [0, 20] s is 30 m/s; |a| = 2 except where smoothing meets the ends
    assert rows["accel"]["speed_mean"] == pytest.approx(30.0, rel=1e-3)
    assert np.median([rows["accel"]["accel_abs_mean"]]) == pytest.approx(2.0, rel=0.05)
    assert rows["weave"]["lane_changes"] == 2
    assert rows["laned"]["lane_changes"] == 2
    assert rows["laned"]["lane_changes_per_min"] == pytest.approx(2 / (20.0 / 60.0))


def test_traffic_adjacency_and_dane_embedding() -> None:
    keys = pl.DataFrame({"episode_id": ["e"] * 4 + ["f"] * 2, "agent_id": list("abcdab")})
    edges = pl.DataFrame(
        {
            "episode_id": ["e", "e", "f", "e"],
            "agent_i": ["a", "b", "a", "a"],
            "agent_j": ["b", "c", "b", "zz"],
        }
    )
    adj = traffic_adjacency(keys, edges).toarray()
    expected = np.zeros((6, 6))
    for i, j in ((0, 1), (1, 2), (4, 5)):
        expected[i, j] = expected[j, i] = 1
    np.testing.assert_array_equal(adj, expected)
    rng = np.random.default_rng(0)
    n = 80
    big_keys = pl.DataFrame({"episode_id": ["e"] * n, "agent_id": [str(i) for i in range(n)]})
    attrs = np.r_[rng.normal(0, 1, (40, 3)), rng.normal(6, 1, (40, 3))]
    emb = dane_embedding(big_keys, edges.head(0), attrs, n_components=4, n_neighbors=5)
    assert emb.shape == (n, 4)
    # two well-separated attribute clusters: the first non-trivial eigenvector splits them
    sign = np.sign(emb[:, 0])
    assert abs(sign[:40].sum()) == 40 and abs(sign[40:].sum()) == 40
    assert sign[0] != sign[-1]


def test_spectral_embedding_matches_sklearn() -> None:
    import scipy.sparse as sp
    from sklearn.manifold import spectral_embedding

    from stylepredict.models.dane import _normalised_spectral_embedding

    rng = np.random.default_rng(4)
    n = 300
    dense = (rng.random((n, n)) < 0.03).astype(float)
    dense = np.maximum(dense, dense.T)
    np.fill_diagonal(dense, 0)
    dense[np.arange(n - 1), np.arange(1, n)] = dense[np.arange(1, n), np.arange(n - 1)] = 1.0
    W = sp.csr_matrix(dense)
    ours = _normalised_spectral_embedding(W, 3, random_state=0)
    ref = spectral_embedding(W, n_components=3, drop_first=True, random_state=0)
    for k in range(3):
        assert abs(np.corrcoef(ours[:, k], ref[:, k])[0, 1]) > 0.999


def test_graph_alone_embeds_each_component_on_its_own() -> None:
    import scipy.sparse as sp
    from sklearn.manifold import spectral_embedding

    from stylepredict.models.dane import _per_component_embedding

    rng = np.random.default_rng(11)
    blocks = []
    for size in (30, 25, 3, 1):  # the last two: fewer agents than columns, a lone agent
        dense = (rng.random((size, size)) < 0.3).astype(float)
        dense = np.maximum(dense, dense.T)
        np.fill_diagonal(dense, 0)
        if size > 1:  # connected: a path through all of them
            dense[np.arange(size - 1), np.arange(1, size)] = 1.0
            dense[np.arange(1, size), np.arange(size - 1)] = 1.0
        blocks.append(dense)
    W = sp.block_diag(blocks).tocsr()
    perm = rng.permutation(W.shape[0])  # components interleaved in node order
    Wp = W[perm][:, perm]
    emb = _per_component_embedding(Wp, 4, 0)
    again = _per_component_embedding(Wp, 4, 0)
    np.testing.assert_array_equal(emb, again)
    start = 0
    for dense in blocks:
        size = dense.shape[0]
        rows = np.flatnonzero((perm >= start) & (perm < start + size))
        rows = rows[np.argsort(perm[rows])]  # back in the block's own order
        got = emb[rows]
        if size == 1:
            np.testing.assert_array_equal(got, 0.0)
        elif size <= 4:
            assert np.all(got[:, size - 1 :] == 0.0)
            assert np.any(got[:, : size - 1] != 0.0)
        else:  # each component's spectrum, as scikit-learn embeds it alone
            ref = spectral_embedding(
                sp.csr_matrix(dense), n_components=4, drop_first=True, random_state=0
            )
            for k in range(4):
                assert abs(np.corrcoef(got[:, k], ref[:, k])[0, 1]) > 0.999
        start += size


def test_spectral_embedding_repeated_in_one_process_is_identical() -> None:
    """Five identical all-ones blocks: eigenvalue 1 is five-fold, so Lanczos reaches an
    invariant subspace and ARPACK asks for fresh random vectors. Those must come from the seed
    (scipy's default is OS entropy), or two calls return different vectors of that eigenspace."""
    import scipy.sparse as sp

    from stylepredict.models.dane import _normalised_spectral_embedding

    W = sp.csr_matrix(sp.block_diag([np.ones((4, 4))] * 5))
    first = _normalised_spectral_embedding(W, 3, random_state=0)
    second = _normalised_spectral_embedding(W, 3, random_state=0)
    np.testing.assert_array_equal(first, second)
    # still eigenvectors: D^1/2 u is one of the normalised adjacency's for eigenvalue 1
    D = np.sqrt(np.asarray(W.sum(axis=1)).ravel())
    u = first * D[:, None]
    M = W.toarray() / np.outer(D, D)
    np.testing.assert_allclose(M @ u, u, atol=1e-8)
