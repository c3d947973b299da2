"""Q-network feature extractors over highway-env's F × V kinematics observation: MLP and GCN.

The observation (``KinematicObservation``, :data:`OBS_FEATURES`, ``absolute=False``) is a V × F
matrix: row 0 is the ego vehicle, rows 1.. the V − 1 nearest other vehicles sorted by distance,
each ``(presence, x, y, vx, vy)``. Other vehicles' positions and velocities are relative to the
ego; the ego row holds its own absolute values (highway-env's convention). Every feature is
mapped linearly from :data:`FEATURES_RANGE` to [−1, 1] and clipped; rows for absent vehicles are
all zeros (``presence = 0``).

The GCN joins two vehicles by the engine's traffic-graph rule (SPEC §2): an edge iff
``||p_i − p_j||² < r²`` with the radius ``r`` in metres (default 20 m), on positions denormalised
back to metres. The ego's own position is taken as the origin (its absolute x is clipped and
meaningless after normalisation). Absent vehicles have no edges and no self-loop, so they carry no
message and receive none; their hidden states are zeroed after every layer and they are left out
of the readout. The layer is Kipf & Welling's graph convolution
``H' = D̃^{-1/2} (A + I) D̃^{-1/2} H W + b`` (self-loops only on present vehicles).

Both extractors are stable-baselines3 ``BaseFeaturesExtractor`` subclasses, so SB3's DQN puts its
own Q head (``net_arch``) on top.
"""

from __future__ import annotations

import itertools
from typing import Any

import gymnasium as gym
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

#: Observed features per vehicle, in order (highway-env's stock Kinematics features).
OBS_FEATURES: tuple[str, ...] = ("presence", "x", "y", "vx", "vy")

#: Normalisation ranges [m] and [m/s], set explicitly so that positions can be denormalised.
#: x: ±100 m (highway-env's documented example range; vehicles farther ahead or behind clip to
#: ±1, which still says "far"); y: ±4 lanes × 4 m; velocities ±40 m/s (= Vehicle.MAX_SPEED, so
#: the ego's own absolute speed, 20–30 m/s, is not clipped). highway-env's defaults (±200 m,
#: ±80 m/s) squeeze typical gaps and speed differences into a few hundredths, which slowed DQN
#: learning markedly in the quick preset.
FEATURES_RANGE: dict[str, list[float]] = {
    "x": [-100.0, 100.0],
    "y": [-16.0, 16.0],
    "vx": [-40.0, 40.0],
    "vy": [-40.0, 40.0],
}

#: Default radius of the traffic graph [m] (SPEC §2).
DEFAULT_RADIUS = 20.0


def _half_span(feature: str) -> float:
    low, high = FEATURES_RANGE[feature]
    return (high - low) / 2.0


def positions_from_observation(obs: torch.Tensor) -> torch.Tensor:
    """Denormalise the observation's relative positions to metres, ego at the origin.

    Args:
        obs: ``(B, V, F)`` observations laid out as :data:`OBS_FEATURES`.

    Returns:
        ``(B, V, 2)`` positions in metres relative to the ego; row 0 (the ego) is ``(0, 0)``.
    """
    x_index = OBS_FEATURES.index("x")
    y_index = OBS_FEATURES.index("y")
    # The ranges are symmetric, so lmap to [-1, 1] is a pure scaling.
    scale = obs.new_tensor([_half_span("x"), _half_span("y")])
    positions = obs[..., [x_index, y_index]] * scale
    positions = positions.clone()
    positions[:, 0, :] = 0.0
    return positions


def presence_mask(obs: torch.Tensor) -> torch.Tensor:
    """Return the ``(B, V)`` float mask of present vehicles (1.0 present, 0.0 absent)."""
    return (obs[..., OBS_FEATURES.index("presence")] > 0.5).to(obs.dtype)


def adjacency_from_positions(
    positions: torch.Tensor, mask: torch.Tensor, radius: float = DEFAULT_RADIUS
) -> torch.Tensor:
    """Build the traffic graph's adjacency: joined iff both present and ``||p_i − p_j||² < r²``.

    Args:
        positions: ``(B, V, 2)`` positions in metres.
        mask: ``(B, V)`` presence mask (1.0 / 0.0).
        radius: the graph radius ``r`` in metres.

    Returns:
        ``(B, V, V)`` symmetric 0/1 adjacency without self-loops.
    """
    diff = positions[:, :, None, :] - positions[:, None, :, :]
    squared = (diff * diff).sum(-1)
    joined = (squared < radius * radius).to(positions.dtype)
    joined = joined * mask[:, :, None] * mask[:, None, :]
    eye = torch.eye(positions.shape[1], dtype=positions.dtype, device=positions.device)
    return joined * (1.0 - eye)


def normalized_adjacency(adjacency: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Return ``D̃^{-1/2} (A + I_present) D̃^{-1/2}`` with self-loops only on present vehicles.

    Args:
        adjacency: ``(B, V, V)`` 0/1 adjacency without self-loops.
        mask: ``(B, V)`` presence mask; absent vehicles get a zero row and column.

    Returns:
        ``(B, V, V)`` normalised adjacency; rows and columns of absent vehicles are zero.
    """
    with_loops = adjacency + torch.diag_embed(mask)
    degree = with_loops.sum(-1)
    inv_sqrt = torch.where(degree > 0, degree.clamp(min=1e-12).rsqrt(), torch.zeros_like(degree))
    return inv_sqrt[:, :, None] * with_loops * inv_sqrt[:, None, :]


class GraphConvolution(nn.Module):
    """One graph-convolution layer ``Â H W + b`` with absent vehicles' outputs zeroed.

    Args:
        in_features: input feature size per vehicle.
        out_features: output feature size per vehicle.
    """

    def __init__(self, in_features: int, out_features: int) -> None:
        super().__init__()
        self.linear = nn.Linear(in_features, out_features, bias=False)
        self.bias = nn.Parameter(torch.zeros(out_features))

    def forward(self, h: torch.Tensor, a_norm: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Apply the layer.

        Args:
            h: ``(B, V, in_features)`` vehicle features.
            a_norm: ``(B, V, V)`` normalised adjacency (:func:`normalized_adjacency`).
            mask: ``(B, V)`` presence mask.

        Returns:
            ``(B, V, out_features)``; rows of absent vehicles are zero.
        """
        out = torch.bmm(a_norm, self.linear(h)) + self.bias
        return out * mask[:, :, None]


def _check_space(observation_space: gym.Space[Any]) -> tuple[int, int]:
    from stylepredict.nav.errors import NavConfigError

    shape = getattr(observation_space, "shape", None)
    if shape is None or len(shape) != 2 or shape[1] != len(OBS_FEATURES):
        raise NavConfigError(
            f"observation space must be V x {len(OBS_FEATURES)} kinematics {OBS_FEATURES}, "
            f"got shape {shape}"
        )
    return int(shape[0]), int(shape[1])


class MLPExtractor(BaseFeaturesExtractor):
    """Flatten the V × F matrix and apply two ReLU layers.

    Args:
        observation_space: the env's ``Box(V, F)`` observation space.
        hidden: width of both layers (= ``features_dim``).
    """

    def __init__(self, observation_space: gym.Space[Any], hidden: int = 128) -> None:
        vehicles, features = _check_space(observation_space)
        super().__init__(observation_space, features_dim=hidden)
        self.net = nn.Sequential(
            nn.Flatten(),
            nn.Linear(vehicles * features, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
        )

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """Return ``(B, hidden)`` features."""
        out: torch.Tensor = self.net(observations)
        return out


class GCNExtractor(BaseFeaturesExtractor):
    """Two graph convolutions over the vehicles, read out as [ego state ‖ masked mean].

    Args:
        observation_space: the env's ``Box(V, F)`` observation space.
        hidden: hidden size per vehicle; ``features_dim`` is ``2 * hidden``.
        radius: traffic-graph radius in metres (engine rule, SPEC §2).
        layers: number of graph-convolution layers (≥ 1).
    """

    def __init__(
        self,
        observation_space: gym.Space[Any],
        hidden: int = 64,
        radius: float = DEFAULT_RADIUS,
        layers: int = 2,
    ) -> None:
        from stylepredict.nav.errors import NavConfigError

        _, features = _check_space(observation_space)
        if layers < 1:
            raise NavConfigError(f"GCN layers must be >= 1, got {layers}")
        if not radius > 0:
            raise NavConfigError(f"GCN radius must be > 0 m, got {radius}")
        super().__init__(observation_space, features_dim=2 * hidden)
        self.radius = float(radius)
        sizes = [features] + [hidden] * layers
        self.convs = nn.ModuleList(GraphConvolution(a, b) for a, b in itertools.pairwise(sizes))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """Return ``(B, 2 * hidden)`` features: the ego's node state and the mean over present."""
        mask = presence_mask(observations)
        positions = positions_from_observation(observations)
        a_norm = normalized_adjacency(adjacency_from_positions(positions, mask, self.radius), mask)
        h = observations * mask[:, :, None]
        for conv in self.convs:
            h = torch.relu(conv(h, a_norm, mask))
        count = mask.sum(-1, keepdim=True).clamp(min=1.0)
        mean = h.sum(1) / count
        return torch.cat([h[:, 0, :], mean], dim=-1)
