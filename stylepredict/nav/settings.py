"""What defines one navigation environment: traffic setting, sizes, rates, observation."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from stylepredict.nav.errors import NavConfigError
from stylepredict.nav.networks import FEATURES_RANGE, OBS_FEATURES

TRAFFIC_SETTINGS: tuple[str, ...] = ("default", "conservative", "aggressive")
DEFAULT_AGGRESSIVE_SHARE = 0.5  # share of AggressiveDriver among the other vehicles in "aggressive"
LANES = 4
DEFAULT_OBSERVED_VEHICLES = 10  # V: the ego plus its 9 nearest vehicles


@dataclass(frozen=True)
class EnvSettings:
    """Everything that defines one navigation environment.

    Attributes:
        traffic: ``default``, ``conservative`` or ``aggressive`` (mixed).
        vehicles: number of other vehicles n.
        simulation_frequency: simulation steps per second [Hz].
        policy_frequency: ego decisions per second [Hz]; must divide ``simulation_frequency``.
        duration: episode length [s] (truncation).
        observed_vehicles: rows V of the observation (ego included).
        aggressive_share: share of aggressive drivers in the ``aggressive`` setting.
        lanes: number of lanes.
    """

    traffic: str = "default"
    vehicles: int = 20
    simulation_frequency: int = 15
    policy_frequency: int = 1
    duration: float = 40.0
    observed_vehicles: int = DEFAULT_OBSERVED_VEHICLES
    aggressive_share: float = DEFAULT_AGGRESSIVE_SHARE
    lanes: int = LANES

    def validate(self) -> EnvSettings:
        """Check the settings and return them.

        Raises:
            NavConfigError: a value is out of range or inconsistent.
        """
        if self.traffic not in TRAFFIC_SETTINGS:
            raise NavConfigError(f"traffic must be one of {TRAFFIC_SETTINGS}, got {self.traffic!r}")
        if self.vehicles < 1:
            raise NavConfigError(f"vehicles must be >= 1, got {self.vehicles}")
        if self.lanes < 2:
            raise NavConfigError(f"lanes must be >= 2, got {self.lanes}")
        if self.policy_frequency < 1 or self.simulation_frequency % self.policy_frequency:
            raise NavConfigError(
                f"policy_frequency ({self.policy_frequency} Hz) must be >= 1 and divide "
                f"simulation_frequency ({self.simulation_frequency} Hz)"
            )
        if not self.duration > 0:
            raise NavConfigError(f"duration must be > 0 s, got {self.duration}")
        if self.observed_vehicles < 2:
            raise NavConfigError(f"observed_vehicles must be >= 2, got {self.observed_vehicles}")
        if not 0.0 <= self.aggressive_share <= 1.0:
            raise NavConfigError(f"aggressive_share must be in [0, 1], got {self.aggressive_share}")
        return self

    def highway_config(self) -> dict[str, Any]:
        """Return the highway-env config dict for these settings."""
        return {
            "lanes_count": self.lanes,
            "vehicles_count": self.vehicles,
            "simulation_frequency": self.simulation_frequency,
            "policy_frequency": self.policy_frequency,
            "duration": self.duration,
            "observation": {
                "type": "Kinematics",
                "vehicles_count": self.observed_vehicles,
                "features": list(OBS_FEATURES),
                "features_range": {k: list(v) for k, v in FEATURES_RANGE.items()},
                "absolute": False,
                "normalize": True,
                "clip": True,
                "order": "sorted",
            },
            "action": {"type": "DiscreteMetaAction"},
            "offscreen_rendering": True,
        }
