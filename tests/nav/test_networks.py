"""GCN / MLP feature extractors: hand-computed adjacency products, masking, observation scale."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from gymnasium import spaces

from stylepredict.nav.env import EnvSettings, make_env
from stylepredict.nav.errors import NavConfigError
from stylepredict.nav.networks import (
    FEATURES_RANGE,
    GCNExtractor,
    GraphConvolution,
    MLPExtractor,
    adjacency_from_positions,
    normalized_adjacency,
    positions_from_observation,
    presence_mask,
)

X_SCALE = FEATURES_RANGE["x"][1]
Y_SCALE = FEATURES_RANGE["y"][1]


def _obs(rows: list[tuple[float, float, float, float, float]]) -> torch.Tensor:
    """Build a (1, V, 5) observation from (presence, x [m], y [m], vx, vy) rows in metres."""
    data = [[p, x / X_SCALE, y / Y_SCALE, vx, vy] for p, x, y, vx, vy in rows]
    return torch.tensor([data], dtype=torch.float64)


def _space(v: int) -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, shape=(v, 5), dtype=np.float32)


# ego at the origin (its absolute x in the observation must be ignored), a vehicle 10 m ahead,
# one 25 m ahead (joined to the second, 15 m, but not to the ego, 25 m), one absent row.
HAND_ROWS = [
    (1.0, 150.0, 8.0, 0.3, 0.0),  # ego: absolute x/y, to be treated as the origin
    (1.0, 10.0, 0.0, -0.1, 0.0),
    (1.0, 25.0, 0.0, 0.05, 0.0),
    (0.0, 0.0, 0.0, 0.0, 0.0),
]

# D̃^{-1/2}(A + I)D̃^{-1/2} by hand: edges 0-1 and 1-2; degrees with self-loops 2, 3, 2, 0.
HAND_A_NORM = np.array(
    [
        [1 / 2, 1 / math.sqrt(6), 0, 0],
        [1 / math.sqrt(6), 1 / 3, 1 / math.sqrt(6), 0],
        [0, 1 / math.sqrt(6), 1 / 2, 0],
        [0, 0, 0, 0],
    ]
)


def test_normalized_adjacency_matches_hand_computation() -> None:
    obs = _obs(HAND_ROWS)
    mask = presence_mask(obs)
    a_norm = normalized_adjacency(
        adjacency_from_positions(positions_from_observation(obs), mask), mask
    )
    np.testing.assert_allclose(a_norm[0].numpy(), HAND_A_NORM, atol=1e-12)


def test_graph_convolution_is_the_hand_product() -> None:
    torch.manual_seed(0)
    obs = _obs(HAND_ROWS)
    mask = presence_mask(obs)
    a_norm = normalized_adjacency(
        adjacency_from_positions(positions_from_observation(obs), mask), mask
    )
    layer = GraphConvolution(5, 3).double()
    with torch.no_grad():
        layer.bias.copy_(torch.tensor([0.1, -0.2, 0.3], dtype=torch.float64))
        out = layer(obs, a_norm, mask)[0].numpy()
    h = obs[0].numpy()
    w = layer.linear.weight.detach().numpy().T
    expected = HAND_A_NORM @ h @ w + np.array([0.1, -0.2, 0.3])
    expected[3] = 0.0  # absent vehicle: output zeroed, bias included
    np.testing.assert_allclose(out, expected, atol=1e-12)


def test_radius_is_strict_and_uses_metres() -> None:
    # 20 m apart exactly: not joined (||d||² < r²); 19.99 m: joined. Lateral offsets in metres too.
    rows = [(1.0, 0, 0, 0, 0), (1.0, 20.0, 0.0, 0, 0), (1.0, 12.0, 15.99, 0, 0)]
    obs = _obs(rows)
    mask = presence_mask(obs)
    adj = adjacency_from_positions(positions_from_observation(obs), mask, radius=20.0)[0].numpy()
    # 0-1: 20 m → no; 0-2: sqrt(144 + 255.68) ≈ 19.99 m → yes; 1-2: sqrt(64 + 255.68) → yes
    np.testing.assert_array_equal(adj, [[0, 0, 1], [0, 0, 1], [1, 1, 0]])


def test_adjacency_matches_brute_force_on_random_scenes() -> None:
    rng = np.random.default_rng(3)
    obs = rng.uniform(-0.2, 0.2, size=(8, 9, 5))
    obs[..., 0] = rng.uniform(size=(8, 9)) < 0.7
    obs[:, 0, 0] = 1.0
    tensor = torch.tensor(obs)
    mask = presence_mask(tensor)
    adj = adjacency_from_positions(positions_from_observation(tensor), mask, radius=20.0).numpy()
    for b in range(8):
        pos = np.stack([obs[b, :, 1] * X_SCALE, obs[b, :, 2] * Y_SCALE], axis=1)
        pos[0] = 0.0
        for i in range(9):
            for j in range(9):
                expected = (
                    i != j
                    and obs[b, i, 0] > 0.5
                    and obs[b, j, 0] > 0.5
                    and float(np.hypot(*(pos[i] - pos[j]))) < 20.0
                )
                assert adj[b, i, j] == float(expected), (b, i, j)


def test_absent_vehicles_change_nothing() -> None:
    torch.manual_seed(1)
    extractor = GCNExtractor(_space(4), hidden=8).double()
    present = _obs(HAND_ROWS[:3])
    with_absent = _obs(HAND_ROWS)
    garbage = with_absent.clone()
    garbage[0, 3, 1:] = torch.tensor([0.01, 0.0, 0.7, -0.3])  # absent row, presence 0, at ego
    with torch.no_grad():
        reference = extractor(present)  # same weights: GCN parameters do not depend on V
        np.testing.assert_allclose(extractor(with_absent).numpy(), reference.numpy(), atol=1e-12)
        np.testing.assert_allclose(extractor(garbage).numpy(), reference.numpy(), atol=1e-12)


def test_gcn_is_invariant_to_the_order_of_other_vehicles() -> None:
    torch.manual_seed(2)
    extractor = GCNExtractor(_space(4), hidden=8).double()
    obs = _obs(HAND_ROWS)
    permuted = obs[:, [0, 3, 2, 1], :]
    with torch.no_grad():
        np.testing.assert_allclose(extractor(obs).numpy(), extractor(permuted).numpy(), atol=1e-12)


def test_mlp_extractor_shape_and_bad_space() -> None:
    extractor = MLPExtractor(_space(10), hidden=32)
    out = extractor(torch.zeros(3, 10, 5))
    assert out.shape == (3, 32)
    with pytest.raises(NavConfigError, match="observation space"):
        MLPExtractor(spaces.Box(-1, 1, shape=(50,)))
    with pytest.raises(NavConfigError, match="radius"):
        GCNExtractor(_space(10), radius=0.0)


def test_denormalised_positions_match_the_simulator() -> None:
    env = make_env(EnvSettings(traffic="default", vehicles=20, simulation_frequency=5), seed=4)
    obs, _ = env.reset(seed=4)
    road = env.unwrapped.road
    ego = env.unwrapped.vehicle
    positions = positions_from_observation(torch.tensor(obs[None], dtype=torch.float64))[0].numpy()
    relative = np.array([v.position - ego.position for v in road.vehicles if v is not ego])
    # present and not clipped at the edge of the normalisation range
    inside = (obs[:, 0] > 0.5) & (np.abs(obs[:, 1]) < 1.0) & (np.abs(obs[:, 2]) < 1.0)
    inside[0] = False
    assert inside.sum() >= 3
    for row in np.flatnonzero(inside):
        gaps = np.hypot(*(relative - positions[row]).T)
        assert gaps.min() < 1e-3, (row, positions[row])
