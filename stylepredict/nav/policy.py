"""A trained navigation policy: SB3 ``DQNPolicy`` + its description, saved without pickle.

On disk a policy is a folder with two files:

- ``policy.json``: :class:`PolicySpec` (architecture, observation shape, training setting) and a
  format version — plain JSON;
- ``policy.pt``: the ``DQNPolicy`` ``state_dict`` (online and target Q-networks), written with
  ``torch.save`` and read back with ``torch.load(..., weights_only=True)``, which only unpickles
  tensors and plain containers and refuses arbitrary objects.

stable-baselines3's own ``model.save`` zip is *not* used: it pickles parts of the model (the
spaces, schedules, class references) and ``DQN.load`` unpickles them, which is unsafe for files one
did not write. The network is rebuilt from the JSON spec instead; optimizer state and replay buffer
are not kept (a saved policy is for acting, not for resuming training).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from stylepredict.nav.errors import NavConfigError, PolicyFileError
from stylepredict.nav.networks import DEFAULT_RADIUS, OBS_FEATURES, GCNExtractor, MLPExtractor

POLICY_KINDS: tuple[str, ...] = ("mlp", "gcn")
FORMAT_VERSION = 1
N_ACTIONS = 5  # DiscreteMetaAction: LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER
SPEC_FILE = "policy.json"
WEIGHTS_FILE = "policy.pt"


@dataclass(frozen=True)
class PolicySpec:
    """What is needed to rebuild a Q-network, plus the setting it was trained in.

    Attributes:
        policy: ``mlp`` or ``gcn``.
        observed_vehicles: V, rows of the observation.
        hidden: extractor width (MLP layer width; GCN per-vehicle size).
        net_arch: hidden layers of SB3's Q head above the extractor.
        radius: GCN graph radius [m] (unused by the MLP).
        gcn_layers: number of graph convolutions (unused by the MLP).
        train: the training setting (traffic, vehicles, preset, seed...), informational.
    """

    policy: str
    observed_vehicles: int
    hidden: int
    net_arch: tuple[int, ...] = (64,)
    radius: float = DEFAULT_RADIUS
    gcn_layers: int = 2
    train: dict[str, Any] = field(default_factory=dict)

    def validate(self) -> PolicySpec:
        """Check the spec and return it.

        Raises:
            NavConfigError: a value is out of range.
        """
        if self.policy not in POLICY_KINDS:
            raise NavConfigError(f"policy must be one of {POLICY_KINDS}, got {self.policy!r}")
        if self.observed_vehicles < 2 or self.hidden < 1 or any(w < 1 for w in self.net_arch):
            raise NavConfigError(
                f"bad network sizes: observed_vehicles={self.observed_vehicles}, "
                f"hidden={self.hidden}, net_arch={self.net_arch}"
            )
        return self

    def observation_space(self) -> spaces.Box:
        """Return the ``Box(V, F)`` observation space the network expects."""
        return spaces.Box(
            low=-np.inf,
            high=np.inf,
            shape=(self.observed_vehicles, len(OBS_FEATURES)),
            dtype=np.float32,
        )

    def policy_kwargs(self) -> dict[str, Any]:
        """Return SB3 ``policy_kwargs`` (features extractor class and sizes, Q-head layers)."""
        if self.policy == "mlp":
            extractor: type = MLPExtractor
            extractor_kwargs: dict[str, Any] = {"hidden": self.hidden}
        else:
            extractor = GCNExtractor
            extractor_kwargs = {
                "hidden": self.hidden,
                "radius": self.radius,
                "layers": self.gcn_layers,
            }
        return {
            "features_extractor_class": extractor,
            "features_extractor_kwargs": extractor_kwargs,
            "net_arch": list(self.net_arch),
        }

    def to_json(self) -> dict[str, Any]:
        """Return the spec as a JSON-ready dict."""
        data = asdict(self)
        data["net_arch"] = list(self.net_arch)
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any], *, path: str | None = None) -> PolicySpec:
        """Rebuild a spec from :meth:`to_json` output.

        Raises:
            PolicyFileError: a field is missing or has the wrong type.
        """
        try:
            spec = cls(
                policy=str(data["policy"]),
                observed_vehicles=int(data["observed_vehicles"]),
                hidden=int(data["hidden"]),
                net_arch=tuple(int(w) for w in data.get("net_arch", (64,))),
                radius=float(data.get("radius", DEFAULT_RADIUS)),
                gcn_layers=int(data.get("gcn_layers", 2)),
                train=dict(data.get("train", {})),
            )
        except KeyError as exc:
            raise PolicyFileError("missing field", path=path, field=str(exc.args[0])) from None
        except (TypeError, ValueError) as exc:
            raise PolicyFileError(f"bad value: {exc}", path=path) from None
        try:
            return spec.validate()
        except NavConfigError as exc:
            raise PolicyFileError(str(exc), path=path) from None


def build_q_policy(spec: PolicySpec, device: str | torch.device = "cpu") -> Any:
    """Build an untrained SB3 ``DQNPolicy`` for ``spec`` (no environment needed).

    Args:
        spec: the network description.
        device: torch device.

    Returns:
        A ``stable_baselines3.dqn.policies.DQNPolicy`` on ``device`` in eval mode.
    """
    from stable_baselines3.dqn.policies import DQNPolicy

    spec.validate()
    policy = DQNPolicy(
        spec.observation_space(),
        spaces.Discrete(N_ACTIONS),
        lr_schedule=lambda _progress: 0.0,
        **spec.policy_kwargs(),
    )
    policy = policy.to(torch.device(device))
    policy.set_training_mode(False)
    return policy


class NavPolicy:
    """A Q-network policy that acts greedily on kinematics observations.

    Args:
        spec: the network description.
        q_policy: the SB3 ``DQNPolicy`` holding the weights.
    """

    def __init__(self, spec: PolicySpec, q_policy: Any) -> None:
        self.spec = spec
        self.q_policy = q_policy

    @property
    def device(self) -> torch.device:
        """The torch device of the weights."""
        return torch.device(self.q_policy.device)

    def q_values(self, observations: np.ndarray) -> np.ndarray:
        """Return the Q-values ``(B, 5)`` for ``(B, V, F)`` (or one ``(V, F)``) observations."""
        obs = np.asarray(observations, dtype=np.float32)
        if obs.ndim == 2:
            obs = obs[None]
        with torch.no_grad():
            tensor = torch.as_tensor(obs, device=self.device)
            q: np.ndarray = self.q_policy.q_net(tensor).cpu().numpy()
            return q

    def act(self, observation: np.ndarray) -> int:
        """Return the greedy action (argmax Q) for one ``(V, F)`` observation."""
        return int(np.argmax(self.q_values(observation)[0]))

    def save(self, folder: str | Path) -> Path:
        """Write ``policy.json`` and ``policy.pt`` into ``folder`` (created) and return it."""
        out = Path(folder)
        out.mkdir(parents=True, exist_ok=True)
        payload = {"format_version": FORMAT_VERSION, **self.spec.to_json()}
        (out / SPEC_FILE).write_text(json.dumps(payload, indent=2, sort_keys=True) + "\n")
        state = {k: v.detach().cpu() for k, v in self.q_policy.state_dict().items()}
        torch.save(state, out / WEIGHTS_FILE)
        return out


def load_policy(folder: str | Path, device: str | torch.device = "cpu") -> NavPolicy:
    """Load a policy saved by :meth:`NavPolicy.save` (weights read with ``weights_only=True``).

    Args:
        folder: the policy folder (or its ``policy.json`` / ``policy.pt`` file).
        device: torch device to load onto.

    Returns:
        The policy, in eval mode.

    Raises:
        PolicyFileError: a file is missing, not JSON, not a weights-only torch file, or the
            weights do not fit the spec.
    """
    root = Path(folder)
    if root.is_file():
        root = root.parent
    spec_path, weights_path = root / SPEC_FILE, root / WEIGHTS_FILE
    for path in (spec_path, weights_path):
        if not path.is_file():
            raise PolicyFileError("file not found", path=str(path))
    try:
        data = json.loads(spec_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise PolicyFileError(f"not valid JSON: {exc}", path=str(spec_path)) from None
    if not isinstance(data, dict):
        raise PolicyFileError("top level must be an object", path=str(spec_path))
    version = data.pop("format_version", None)
    if version != FORMAT_VERSION:
        raise PolicyFileError(
            f"unsupported format version {version!r} (expected {FORMAT_VERSION})",
            path=str(spec_path),
            field="format_version",
        )
    spec = PolicySpec.from_json(data, path=str(spec_path))
    from stylepredict.safeload import UntrustedFileError, audit_torch_weights, check_state_dict

    try:
        audit_torch_weights(weights_path)
    except UntrustedFileError as exc:
        raise PolicyFileError(
            f"not a weights-only torch file, refused: {' '.join(str(exc).split())[:300]}",
            path=str(weights_path),
        ) from None
    try:
        state = torch.load(weights_path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises assorted errors (UnpicklingError, RuntimeError...)
        raise PolicyFileError(
            f"not a weights-only torch file: {' '.join(str(exc).split())[:200]}",
            path=str(weights_path),
        ) from None
    try:
        state = check_state_dict(state, weights_path)
    except UntrustedFileError as exc:
        raise PolicyFileError(
            f"refused: {' '.join(str(exc).split())[:300]}", path=str(weights_path)
        ) from None
    if not isinstance(state, dict):
        raise PolicyFileError("expected a state_dict", path=str(weights_path))
    q_policy = build_q_policy(spec, device="cpu")
    try:
        q_policy.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise PolicyFileError(
            f"weights do not fit the spec: {' '.join(str(exc).split())[:200]}",
            path=str(weights_path),
        ) from None
    q_policy = q_policy.to(torch.device(device))
    q_policy.set_training_mode(False)
    return NavPolicy(spec, q_policy)
