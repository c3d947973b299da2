"""The DANE baseline: spectral embedding of the attributed traffic graph, then a classifier.

The paper's DANE baseline (Gao & Huang, "Deep attributed network embedding", IJCAI 2018)
embeds each vehicle from the graph's structure and its node attributes, then classifies the
embedding. **Decision** (SPEC §7 reads DANE as a spectral method): the affinity matrix is

    W = A + λ · S

with A the accumulated traffic graph (``graph.accumulated_edges``: agents that were ever within
the radius of each other, per episode) and S the symmetric k-nearest-neighbour graph of the
standardised node attributes (by default the Cheung trajectory features). The embedding is the
first ``n_components`` non-trivial eigenvectors of the normalised Laplacian of W
(Lanczos on D^-1/2 W D^-1/2, see ``_normalised_spectral_embedding``), and the classifier
is a class-weighted logistic regression on it. S links agents across episodes, so the
Laplacian has one component instead of one per episode (whose indicator vectors would
otherwise fill the embedding); components S leaves apart are chained by weak links. The graph
alone (λ = 0, Table IV's ``dane_graph`` row) has one component per episode at least, and each
is embedded on its own (its own spectrum; see ``_per_component_embedding``).

The embedding is **transductive and unsupervised**: it is computed once over every agent to be
classified (training and test), using no label, as DANE does; only the classifier sees labels,
and only those of its training fold.
"""

from __future__ import annotations

import numpy as np
import polars as pl
import scipy.sparse as sp
from sklearn.neighbors import kneighbors_graph
from sklearn.pipeline import Pipeline

from stylepredict.models.base import ModelError, as_feature_matrix
from stylepredict.models.linear import make_logistic_regression


def traffic_adjacency(keys: pl.DataFrame, edges: pl.DataFrame) -> sp.csr_matrix:
    """Symmetric 0/1 adjacency of the accumulated traffic graph over the agents in ``keys``.

    Args:
        keys: rows (episode_id, agent_id) in node order.
        edges: (episode_id, agent_i, agent_j, ...) pairs; pairs with an agent outside ``keys``
            are ignored.

    Returns:
        An n × n CSR matrix.

    Raises:
        ModelError: missing columns.
    """
    for col in ("episode_id", "agent_i", "agent_j"):
        if col not in edges.columns:
            raise ModelError(f"edges lack column {col!r}")
    n = keys.height
    index = keys.select(
        pl.col("episode_id").cast(pl.String),
        pl.col("agent_id").cast(pl.String),
        pl.int_range(pl.len(), dtype=pl.Int64).alias("_node"),
    )
    e = edges.select(
        pl.col("episode_id").cast(pl.String),
        pl.col("agent_i").cast(pl.String),
        pl.col("agent_j").cast(pl.String),
    )
    e = e.join(
        index.rename({"agent_id": "agent_i", "_node": "_i"}), on=["episode_id", "agent_i"]
    ).join(index.rename({"agent_id": "agent_j", "_node": "_j"}), on=["episode_id", "agent_j"])
    i = e["_i"].to_numpy()
    j = e["_j"].to_numpy()
    keep = i != j
    i, j = i[keep], j[keep]
    data = np.ones(2 * i.size)
    adj = sp.coo_matrix((data, (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()
    adj.data[:] = 1.0  # duplicates summed by COO -> CSR; an edge is an edge
    return adj


WEAK_LINK = 1e-3  # affinity of the links that join otherwise separate components


def _join_components(W: sp.csr_matrix) -> sp.csr_matrix:
    """Chain separate components with weak links, so the Laplacian's kernel is one-dimensional.

    Without it each component contributes an indicator eigenvector and the embedding says only
    which component an agent is in; with weak links the low eigenvectors still separate the
    components, and also describe their inside.
    """
    from scipy.sparse.csgraph import connected_components

    n_comp, label = connected_components(W, directed=False)
    if n_comp <= 1:
        return W
    first = np.array([np.flatnonzero(label == c)[0] for c in range(n_comp)])
    i, j = first[:-1], first[1:]
    links = sp.coo_matrix(
        (np.full(2 * i.size, WEAK_LINK), (np.r_[i, j], np.r_[j, i])), shape=W.shape
    )
    return (W + links).tocsr()


def _inverse_sqrt_degree(W: sp.csr_matrix | np.ndarray) -> np.ndarray:
    """D^-1/2 of an affinity matrix (sparse or dense), as a vector."""
    degree = np.asarray(W.sum(axis=1)).ravel()
    return np.asarray(1.0 / np.sqrt(np.maximum(degree, 1e-12)), dtype=np.float64)


def _scaled_and_signed(vectors: np.ndarray, inv_sqrt: np.ndarray) -> np.ndarray:
    """The embedding from eigenvectors of D^-1/2 W D^-1/2 in descending eigenvalue order: the
    trivial first one dropped, the rest scaled by D^-1/2 and each sign-flipped so that its
    largest entry is positive (as scikit-learn does)."""
    emb = vectors[:, 1:] * inv_sqrt[:, None]
    flip = np.sign(emb[np.argmax(np.abs(emb), axis=0), np.arange(emb.shape[1])])
    return np.asarray(emb * flip, dtype=np.float64)


def _normalised_spectral_embedding(
    W: sp.csr_matrix, n_components: int, random_state: int
) -> np.ndarray:
    """Eigenvectors of the normalised Laplacian for its smallest non-zero eigenvalues.

    The smallest eigenvalues of L = I − D^-1/2 W D^-1/2 are the largest of D^-1/2 W D^-1/2, which
    Lanczos (``eigsh``, ``which="LA"``) finds directly without the shift-invert factorisation
    ``sklearn.manifold.spectral_embedding`` uses (that took ~490 s for 10,000 agents on the
    shared machine; this takes seconds). As in scikit-learn, the vectors are scaled by
    D^-1/2, the trivial one is dropped, and each is sign-flipped so its largest entry is
    positive.

    Every random number ARPACK uses comes from ``random_state``: the start vector, and the
    fresh vectors it asks for when the Lanczos basis reaches an invariant subspace (repeated
    eigenvalues, e.g. identical components). scipy draws the latter from its ``rng``
    argument, which defaults to OS entropy, so without it two calls on the same graph could
    return different eigenvectors of a repeated eigenvalue.
    """
    from scipy.sparse.linalg import ArpackError, eigsh

    inv_sqrt = _inverse_sqrt_degree(W)
    D = sp.diags(inv_sqrt)
    M = (D @ W @ D).tocsr()
    rng = np.random.default_rng(random_state)
    v0 = rng.uniform(-1, 1, W.shape[0])
    try:
        values, vectors = eigsh(M, k=n_components + 1, which="LA", v0=v0, tol=1e-8, rng=rng)
    except (ArpackError, ValueError) as exc:
        raise ModelError(f"spectral embedding failed: {exc}") from None
    return _scaled_and_signed(vectors[:, np.argsort(values)[::-1]], inv_sqrt)


DENSE_COMPONENT_MAX = 2000  # [agents] larger components are embedded with Lanczos


def _per_component_embedding(W: sp.csr_matrix, n_components: int, random_state: int) -> np.ndarray:
    """The normalised spectral embedding of each connected component of ``W`` on its own.

    For the graph alone (no attribute links), the components are the episodes' traffic graphs
    (or parts of them). Chained into one graph, their near-one eigenvalues crowd together: the
    low eigenvectors then say where an agent's episode sits in the chain, Lanczos needs
    minutes at the paper's sizes (700 episodes) and the vectors it returns in that crowded
    spectrum depend on rounding. Each component's own spectrum is what its structure says:
    per component, the dense eigenvectors of D^-1/2 W D^-1/2 for its largest eigenvalues, the
    trivial one dropped, scaled by D^-1/2 and sign-flipped (``_scaled_and_signed``, as in
    ``_normalised_spectral_embedding``); a component with fewer than ``n_components + 1``
    agents fills only its first columns (the rest stay 0), a lone agent is all zeros; one over
    ``DENSE_COMPONENT_MAX`` agents goes to ``_normalised_spectral_embedding``.
    """
    from scipy.sparse.csgraph import connected_components

    n = W.shape[0]
    _, label = connected_components(W, directed=False)
    emb = np.zeros((n, n_components))
    order = np.argsort(label, kind="stable")
    bounds = np.flatnonzero(np.diff(label[order])) + 1
    for nodes in np.split(order, bounds):
        if nodes.size < 2:
            continue
        if nodes.size > DENSE_COMPONENT_MAX:  # one big graph: Lanczos, as for the attributed one
            emb[nodes] = _normalised_spectral_embedding(
                W[nodes][:, nodes].tocsr(), n_components, random_state
            )
            continue
        sub = W[nodes][:, nodes].toarray()
        inv_sqrt = _inverse_sqrt_degree(sub)
        _, vectors = np.linalg.eigh(inv_sqrt[:, None] * sub * inv_sqrt[None, :])
        k = min(n_components, nodes.size - 1)
        emb[nodes, :k] = _scaled_and_signed(vectors[:, ::-1][:, : k + 1], inv_sqrt)
    return emb


def dane_embedding(
    keys: pl.DataFrame,
    edges: pl.DataFrame,
    attributes: np.ndarray,
    n_components: int = 16,
    n_neighbors: int = 10,
    attribute_weight: float = 1.0,
    random_state: int = 0,
) -> np.ndarray:
    """Spectral embedding of the attributed traffic graph, one row per agent of ``keys``.

    Args:
        keys: (episode_id, agent_id) in node order.
        edges: the accumulated traffic graph's edges.
        attributes: n × F node attributes aligned with ``keys``.
        n_components: embedding dimension.
        n_neighbors: k of the attribute kNN graph.
        attribute_weight: λ, the weight of attribute affinity against graph edges; 0 (the
            graph alone) embeds each connected component on its own
            (``_per_component_embedding``).
        random_state: seed of the eigensolver's start vector.

    Returns:
        An n × n_components float matrix.

    Raises:
        ModelError: mismatched sizes, too few agents, or bad parameters.
    """
    X = as_feature_matrix(attributes)
    n = keys.height
    if X.shape[0] != n:
        raise ModelError(f"{X.shape[0]} attribute rows for {n} agents")
    if n_components < 1 or n_neighbors < 1 or attribute_weight < 0:
        raise ModelError("n_components and n_neighbors must be >= 1, attribute_weight >= 0")
    if n <= n_components + 1:
        raise ModelError(f"{n} agents are too few for a {n_components}-dimensional embedding")
    if attribute_weight == 0:  # the graph alone: one spectrum per episode's component
        return _per_component_embedding(traffic_adjacency(keys, edges), n_components, random_state)
    std = X.std(axis=0)
    std[std < 1e-12] = 1.0
    Xs = (X - X.mean(axis=0)) / std
    knn = kneighbors_graph(Xs, n_neighbors=min(n_neighbors, n - 1), include_self=False)
    S = knn.maximum(knn.T)
    W = (traffic_adjacency(keys, edges) + attribute_weight * S).tocsr()
    W = _join_components(W)
    emb = _normalised_spectral_embedding(W, n_components, random_state)
    return emb


def make_dane_classifier(C: float = 1.0, random_state: int = 0) -> Pipeline:
    """The classifier DANE's embedding feeds: standardise, class-weighted logistic regression."""
    return make_logistic_regression(C=C, random_state=random_state)
