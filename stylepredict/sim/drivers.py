"""The paper's two driver classes as highway-env ``IDMVehicle`` subclasses, and the traffic env.

Parameters follow the paper's appendix table (SPEC §9). The mapping onto highway-env 1.12's
``IDMVehicle`` (whose attributes every method reads through ``self``, so an instance attribute
overrides the class constant — that is how per-instance parameters work here):

==========================  ==================================  ==============  ==============
paper                       highway-env attribute               conservative    aggressive
==========================  ==================================  ==============  ==============
IDM time gap T              ``TIME_WANTED``                     1.5 s           1.2 s
IDM minimum distance s0     ``DISTANCE_WANTED`` = s0 + length   5.0 m           2.5 m
IDM max. acceleration a     ``COMFORT_ACC_MAX``                 3.0 m/s²        6.0 m/s²
IDM comf. deceleration b    ``COMFORT_ACC_MIN`` = −b            6.0 m/s²        9.0 m/s²
MOBIL politeness p          ``POLITENESS``                      0.5             0
MOBIL min. gain Δa_th       ``LANE_CHANGE_MIN_ACC_GAIN``        0.2 m/s²        0 → 1e-3 m/s²
MOBIL safe decel. b_safe    ``LANE_CHANGE_MAX_BRAKING_IMPOSED`` 3.0 m/s²        9.0 m/s²
desired speed v0            ``target_speed``                    25 m/s ± 10 %   40 m/s
==========================  ==================================  ==============  ==============

Decisions (SPEC §9 pitfalls, measured on highway-env 1.12.1):

- highway-env gaps are centre to centre, so ``DISTANCE_WANTED`` = s0 + ``LENGTH`` (5 m).
- A minimum gain of exactly 0 makes MOBIL flip lanes on an empty road from numerical noise;
  the aggressive "0" is ``AGGRESSIVE_MIN_ACC_GAIN_ZERO`` = 1e-3 m/s².
- ``ACC_MAX`` clips braking as well as acceleration; it is the car's limit, not the driver's,
  and is 9 m/s² for both classes (≥ the larger b), so the aggressive deceleration exists.
  IDM never asks for more than ``COMFORT_ACC_MAX`` forward, so this does not change acceleration.
- highway-v0 lanes cap the desired speed at 30 m/s; the traffic env builds its lanes with no
  speed limit (``speed_limit=None``), so 40 m/s stays 40 m/s. The *posted* limit used to label
  overspeeding is a separate, recording-side number (``stylepredict.sim.maneuvers``).
- MOBIL judges the other vehicles' reactions with the deciding vehicle's own IDM parameters
  (highway-env's ``mobil`` calls ``self.acceleration(ego_vehicle=other, ...)``); kept, as the
  paper ran it.
- Each vehicle's IDM exponent δ is drawn from ``DELTA_RANGE`` with the env's seeded generator,
  so the same seed gives the same traffic, bit for bit.
- The drivers take no external action: ``act(action)`` returns at once (IDM/MOBIL decide in
  ``road.act()``).
  A pure-traffic ego driven through ``env.step`` therefore moves exactly as when the road is
  stepped directly, which is what the benchmark compares.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, ClassVar, Literal

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # headless: pygame must never open a window
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import numpy as np

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    import highway_env  # noqa: F401  (registers highway-v0 with gymnasium)
    from highway_env.envs.highway_env import HighwayEnv
    from highway_env.road.road import Road, RoadNetwork
    from highway_env.vehicle.behavior import IDMVehicle
    from highway_env.vehicle.kinematics import Vehicle as Vehicle

from stylepredict.errors import ConfigError

Behavior = Literal["aggressive", "conservative"]
BEHAVIORS: tuple[str, ...] = ("aggressive", "conservative")

VEHICLE_LENGTH = 5.0  # [m] highway-env's ``Vehicle.LENGTH``; gaps are measured centre to centre
VEHICLE_ACC_LIMIT = 9.0  # [m/s²] the car's |acceleration| limit (highway-env ACC_MAX), SPEC §9
ROAD_LENGTH_DEFAULT = 10_000.0  # [m] highway-env's straight road; lane indices fail past its end
ROAD_LENGTH_MARGIN = 2_000.0  # [m] room for the spawn stretch beyond MAX_SPEED × duration
AGGRESSIVE_MIN_ACC_GAIN_ZERO = 1e-3  # [m/s²] the paper's "0": exactly 0 makes MOBIL flip lanes


class DriversError(ConfigError):
    """Driver parameters or traffic-env options are out of range."""


@dataclass(frozen=True)
class DriverParams:
    """One driver's IDM/MOBIL parameters, in the paper's units (not highway-env's).

    Attributes:
        time_gap: IDM desired time gap T [s].
        min_distance: IDM minimum bumper-to-bumper distance s0 [m].
        max_acceleration: IDM maximum comfortable acceleration a [m/s²].
        comfort_deceleration: IDM comfortable deceleration b [m/s²] (positive).
        politeness: MOBIL politeness p [-], in [0, 1].
        min_acc_gain: MOBIL minimum acceleration gain Δa_th [m/s²].
        safe_deceleration: MOBIL safe deceleration limit b_safe [m/s²] (positive).
        desired_speed: centre of the desired speed v0 [m/s].
        desired_speed_spread: relative half-width of the uniform v0 range [-] (0.1 = ±10 %).
    """

    time_gap: float
    min_distance: float
    max_acceleration: float
    comfort_deceleration: float
    politeness: float
    min_acc_gain: float
    safe_deceleration: float
    desired_speed: float
    desired_speed_spread: float = 0.0

    def validate(self) -> DriverParams:
        """Check ranges.

        Returns:
            self.

        Raises:
            DriversError: a parameter is out of range.
        """
        positive = ("time_gap", "max_acceleration", "comfort_deceleration", "desired_speed")
        for name in positive:
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise DriversError(f"driver parameter {name} must be > 0, got {value}")
        for name in ("min_distance", "min_acc_gain", "safe_deceleration"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise DriversError(f"driver parameter {name} must be >= 0, got {value}")
        if not 0.0 <= self.politeness <= 1.0:
            raise DriversError(
                f"driver parameter politeness must be in [0, 1], got {self.politeness}"
            )
        if not 0.0 <= self.desired_speed_spread < 1.0:
            raise DriversError(
                f"driver parameter desired_speed_spread must be in [0, 1), "
                f"got {self.desired_speed_spread}"
            )
        if self.desired_speed * (1 + self.desired_speed_spread) > Vehicle.MAX_SPEED:
            raise DriversError(
                f"desired speed up to {self.desired_speed * (1 + self.desired_speed_spread):g} m/s "
                f"exceeds highway-env's Vehicle.MAX_SPEED = {Vehicle.MAX_SPEED:g} m/s"
            )
        return self

    def as_dict(self) -> dict[str, float]:
        """The parameters as a flat dict (for the labels table and MLflow)."""
        return asdict(self)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The parameter names, in declaration order."""
        return tuple(f.name for f in fields(cls))


class StyleDriver(IDMVehicle):
    """An IDM/MOBIL driver with the paper's parameters; subclasses set the class constants.

    Class constants are the paper's defaults; ``apply_params`` overrides them per instance.
    """

    BEHAVIOR: ClassVar[str] = ""
    """The driver class name recorded in the labels ('aggressive' | 'conservative')."""

    ACC_MAX = VEHICLE_ACC_LIMIT  # [m/s²] car limit, clips braking too (SPEC §9)
    DESIRED_SPEED = 25.0  # [m/s] centre of the desired speed v0
    DESIRED_SPEED_SPREAD = 0.0  # [-] relative half-width of the uniform v0 range

    desired_speed_drawn: float
    """The v0 drawn for this vehicle [m/s] (also its ``target_speed``)."""

    @classmethod
    def default_params(cls) -> DriverParams:
        """The class's paper parameters in paper units."""
        return DriverParams(
            time_gap=float(cls.TIME_WANTED),
            min_distance=float(cls.DISTANCE_WANTED - VEHICLE_LENGTH),
            max_acceleration=float(cls.COMFORT_ACC_MAX),
            comfort_deceleration=float(-cls.COMFORT_ACC_MIN),
            politeness=float(cls.POLITENESS),
            min_acc_gain=float(cls.LANE_CHANGE_MIN_ACC_GAIN),
            safe_deceleration=float(cls.LANE_CHANGE_MAX_BRAKING_IMPOSED),
            desired_speed=float(cls.DESIRED_SPEED),
            desired_speed_spread=float(cls.DESIRED_SPEED_SPREAD),
        )

    def apply_params(self, params: DriverParams, rng: np.random.Generator) -> None:
        """Set this vehicle's IDM/MOBIL parameters and draw its v0 and δ.

        Args:
            params: the parameters (paper units).
            rng: the generator for v0 (uniform in ±spread) and δ (uniform in ``DELTA_RANGE``).
        """
        params.validate()
        highway_env_attributes = {
            "TIME_WANTED": params.time_gap,
            "DISTANCE_WANTED": params.min_distance + VEHICLE_LENGTH,
            "COMFORT_ACC_MAX": params.max_acceleration,
            "COMFORT_ACC_MIN": -params.comfort_deceleration,
            "ACC_MAX": max(VEHICLE_ACC_LIMIT, params.comfort_deceleration),
            "POLITENESS": params.politeness,
            "LANE_CHANGE_MIN_ACC_GAIN": params.min_acc_gain,
            "LANE_CHANGE_MAX_BRAKING_IMPOSED": params.safe_deceleration,
        }
        for name, value in highway_env_attributes.items():
            setattr(self, name, float(value))  # instance attribute shadows the class constant
        spread = params.desired_speed_spread
        v0 = params.desired_speed
        if spread > 0:
            v0 = float(rng.uniform(v0 * (1 - spread), v0 * (1 + spread)))
        self.target_speed = v0
        self.desired_speed_drawn = v0
        self.DELTA = float(rng.uniform(self.DELTA_RANGE[0], self.DELTA_RANGE[1]))
        self.params = params

    def act(self, action: dict[str, Any] | str | None = None) -> None:
        """Decide with IDM/MOBIL; a call with an external ``action`` returns at once.

        ``env.step`` hands the gym action to the controlled vehicle before ``road.act()``; a
        pure-traffic ego ignores it, so both loops make exactly the same calls.
        """
        if action is not None:
            return
        super().act()

    def randomize_behavior(self) -> None:
        """Disabled: δ is drawn once in ``apply_params`` with the env's seeded generator."""


class ConservativeDriver(StyleDriver):
    """The paper's conservative driver (appendix table)."""

    BEHAVIOR: ClassVar[str] = "conservative"
    TIME_WANTED = 1.5  # [s] IDM time gap T (paper appendix)
    DISTANCE_WANTED = 5.0 + VEHICLE_LENGTH  # [m] s0 = 5.0 m + length (centre-to-centre gaps)
    COMFORT_ACC_MAX = 3.0  # [m/s²] IDM max comfortable acceleration a (paper appendix)
    COMFORT_ACC_MIN = -6.0  # [m/s²] −b, IDM comfortable deceleration b = 6.0 (paper appendix)
    POLITENESS = 0.5  # [-] MOBIL politeness p (paper appendix)
    LANE_CHANGE_MIN_ACC_GAIN = 0.2  # [m/s²] MOBIL Δa_th (paper appendix)
    LANE_CHANGE_MAX_BRAKING_IMPOSED = 3.0  # [m/s²] MOBIL b_safe (paper appendix)
    DESIRED_SPEED = 25.0  # [m/s] v0 centre (paper appendix)
    DESIRED_SPEED_SPREAD = 0.10  # [-] v0 uniform in 25 m/s ± 10 % (paper appendix)


class AggressiveDriver(StyleDriver):
    """The paper's aggressive driver (appendix table)."""

    BEHAVIOR: ClassVar[str] = "aggressive"
    TIME_WANTED = 1.2  # [s] IDM time gap T (paper appendix)
    DISTANCE_WANTED = 2.5 + VEHICLE_LENGTH  # [m] s0 = 2.5 m + length (centre-to-centre gaps)
    COMFORT_ACC_MAX = 6.0  # [m/s²] IDM max comfortable acceleration a (paper appendix)
    COMFORT_ACC_MIN = -9.0  # [m/s²] −b, IDM comfortable deceleration b = 9.0 (paper appendix)
    POLITENESS = 0.0  # [-] MOBIL politeness p (paper appendix)
    LANE_CHANGE_MIN_ACC_GAIN = AGGRESSIVE_MIN_ACC_GAIN_ZERO  # [m/s²] paper: 0 (see module doc)
    LANE_CHANGE_MAX_BRAKING_IMPOSED = 9.0  # [m/s²] MOBIL b_safe (paper appendix)
    DESIRED_SPEED = 40.0  # [m/s] v0 (paper appendix)
    DESIRED_SPEED_SPREAD = 0.0  # [-] fixed v0


DRIVER_CLASSES: dict[str, type[StyleDriver]] = {
    "conservative": ConservativeDriver,
    "aggressive": AggressiveDriver,
}

EgoMode = Literal["idm", "rl"]


class TrafficEnv(HighwayEnv):
    """highway-v0 with the paper's two driver classes, a lifted lane speed limit and a mix ratio.

    Extra config keys (besides highway-v0's):

    - ``aggressive_share`` [-]: share of aggressive drivers among all IDM/MOBIL vehicles; the
      count is ``round(share × n)``, the positions drawn with the seeded generator.
    - ``ego_driver``: ``"idm"`` (pure traffic: the ego is one more IDM/MOBIL driver whose class
      is drawn like the others; gym actions are ignored) or ``"rl"`` (the ego is highway-env's
      action-type vehicle, e.g. ``MDPVehicle`` for ``DiscreteMetaAction``).
    - ``lane_speed_limit`` [m/s] or None (default None: no cap on desired speeds).
    - ``road_length`` [m]: length of the straight road (``make_traffic_env`` sizes it).
    - ``fast_road``: use ``stylepredict.sim.fast_road.FastRoad`` (same results, faster; default
      True) instead of highway-env's stock ``Road``.
    - ``driver_params``: optional ``{"aggressive": DriverParams, "conservative": DriverParams}``
      overriding the class defaults (the calibration loop uses it).

    After ``reset``, ``self.behaviors`` maps each vehicle (by position in ``road.vehicles``) to
    its class, and ``self.road.vehicles[0]`` is the ego.
    """

    behaviors: list[str]

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        config: dict[str, Any] = super().default_config()
        config.update(
            {
                "aggressive_share": 0.5,
                "ego_driver": "idm",
                "lane_speed_limit": None,
                "road_length": ROAD_LENGTH_DEFAULT,
                "fast_road": True,
                "driver_params": None,
                "simulation_frequency": 20,
                "policy_frequency": 10,
            }
        )
        return config

    def _create_road(self) -> None:
        road_class = Road
        network = RoadNetwork()
        if self.config["fast_road"]:
            from stylepredict.sim.fast_road import FastNetwork, FastRoad

            road_class = FastRoad
            network = FastNetwork()
        self.road = road_class(
            network=RoadNetwork.straight_road_network(
                self.config["lanes_count"],
                speed_limit=self.config["lane_speed_limit"],
                length=float(self.config["road_length"]),
                net=network,
            ),
            np_random=self.np_random,
            record_history=self.config["show_trajectories"],
            neighbour_vehicles_connected_lanes=self.config["neighbour_vehicles_connected_lanes"],
        )

    def _create_vehicles(self) -> None:
        rng: np.random.Generator = self.np_random
        n_others = int(self.config["vehicles_count"])
        ego_is_idm = self.config["ego_driver"] == "idm"
        n_idm = n_others + (1 if ego_is_idm else 0)
        share = float(self.config["aggressive_share"])
        n_aggressive = round(share * n_idm)
        classes = np.array(["conservative"] * n_idm, dtype=object)
        if n_aggressive:
            classes[rng.permutation(n_idm)[:n_aggressive]] = "aggressive"
        overrides: dict[str, DriverParams] = self.config["driver_params"] or {}

        def driver(behavior: str, template: Vehicle) -> StyleDriver:
            cls = DRIVER_CLASSES[behavior]
            v = cls(self.road, template.position, template.heading, template.speed)
            v.apply_params(overrides.get(behavior, cls.default_params()), rng)
            return v

        self.controlled_vehicles = []
        self.behaviors = []
        spawn = Vehicle.create_random(
            self.road,
            speed=25.0,
            lane_id=self.config["initial_lane_id"],
            spacing=self.config["ego_spacing"],
        )
        k = 0
        ego: Vehicle
        if ego_is_idm:
            ego = driver(str(classes[k]), spawn)
            self.behaviors.append(str(classes[k]))
            k += 1
        else:
            ego = self.action_type.vehicle_class(
                self.road, spawn.position, spawn.heading, spawn.speed
            )
            self.behaviors.append("ego")
        self.controlled_vehicles.append(ego)
        self.road.vehicles.append(ego)
        for _ in range(n_others):
            spawn = Vehicle.create_random(self.road, spacing=1 / self.config["vehicles_density"])
            behavior = str(classes[k])
            k += 1
            self.road.vehicles.append(driver(behavior, spawn))
            self.behaviors.append(behavior)


def _check_options(vehicles: int, lanes: int, aggressive_share: float, duration: float) -> None:
    if vehicles < 1:
        raise DriversError(f"vehicles must be >= 1, got {vehicles}")
    if lanes < 1:
        raise DriversError(f"lanes must be >= 1, got {lanes}")
    if not 0.0 <= aggressive_share <= 1.0:
        raise DriversError(f"aggressive_share must be in [0, 1], got {aggressive_share}")
    if not duration > 0:
        raise DriversError(f"duration must be > 0 s, got {duration}")


def make_traffic_env(
    vehicles: int,
    lanes: int,
    aggressive_share: float,
    seed: int,
    duration: float = 40.0,
    *,
    ego: EgoMode = "idm",
    simulation_frequency: int = 20,
    policy_frequency: int = 10,
    vehicles_density: float = 1.0,
    driver_params: dict[str, DriverParams] | None = None,
    lane_speed_limit: float | None = None,
    fast_road: bool = True,
    extra_config: dict[str, Any] | None = None,
) -> TrafficEnv:
    """Build and reset (with ``seed``) a highway env of the paper's drivers.

    Args:
        vehicles: number of vehicles besides the ego (highway-env's ``vehicles_count``).
        lanes: number of lanes.
        aggressive_share: share of aggressive drivers among the IDM/MOBIL vehicles [0, 1].
        seed: seed of the env's generator (spawn, classes, v0, δ); same seed → same traffic.
        duration: episode length [s] (``env.step`` truncates after it).
        ego: ``"idm"`` (pure traffic, default) or ``"rl"`` (the ego follows gym actions).
        simulation_frequency: integration rate [Hz]; default 20 (a multiple of the 10 Hz grid).
        policy_frequency: ``env.step`` rate [Hz]; must divide ``simulation_frequency``.
        vehicles_density: highway-env's spawn density factor.
        driver_params: optional per-class parameter overrides.
        lane_speed_limit: lane speed cap [m/s]; None (default) lifts highway-v0's 30 m/s.
        fast_road: step with ``FastRoad`` (bit-identical to the stock ``Road``, faster).
        extra_config: more highway-env config keys (observation, action, rewards, ...).

    Returns:
        The reset env (no wrappers). ``env.road`` can be stepped directly.

    Raises:
        DriversError: an option is out of range.
    """
    _check_options(vehicles, lanes, aggressive_share, duration)
    if simulation_frequency <= 0 or policy_frequency <= 0:
        raise DriversError("simulation_frequency and policy_frequency must be positive")
    if simulation_frequency % policy_frequency:
        raise DriversError(
            f"policy_frequency {policy_frequency} Hz must divide "
            f"simulation_frequency {simulation_frequency} Hz"
        )
    if ego not in ("idm", "rl"):
        raise DriversError(f"ego must be 'idm' or 'rl', got {ego!r}")
    for name, params in (driver_params or {}).items():
        if name not in DRIVER_CLASSES:
            raise DriversError(f"unknown driver class {name!r} (expected {sorted(DRIVER_CLASSES)})")
        params.validate()
    # Past the road's end lane indices are unreliable: make it long enough for the episode.
    road_length = max(ROAD_LENGTH_DEFAULT, Vehicle.MAX_SPEED * duration + ROAD_LENGTH_MARGIN)
    config: dict[str, Any] = {
        "road_length": road_length,
        "vehicles_count": int(vehicles),
        "lanes_count": int(lanes),
        "aggressive_share": float(aggressive_share),
        "duration": float(duration),
        "ego_driver": ego,
        "simulation_frequency": int(simulation_frequency),
        "policy_frequency": int(policy_frequency),
        "vehicles_density": float(vehicles_density),
        "driver_params": dict(driver_params) if driver_params else None,
        "lane_speed_limit": lane_speed_limit,
        "fast_road": bool(fast_road),
    }
    config.update(extra_config or {})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = TrafficEnv(config=config)
        env.reset(seed=int(seed))
    return env


#: The speed-matched control: both classes draw the desired speed v0 uniformly from one range,
#: SPEED_MATCHED_V0 ± SPEED_MATCHED_SPREAD (26–39 m/s, between the paper's 25 ± 10 % and 40),
#: and differ only in the appendix's other parameters: IDM time gap T, minimum distance s0,
#: maximum acceleration a, comfortable deceleration b, MOBIL politeness p, minimum gain Δa_th
#: and safe deceleration b_safe. Without it, the classes differ in v0 (40 vs 25 m/s), and
#: a speed threshold alone separates them.
SPEED_MATCHED_V0 = 32.5  # [m/s] centre of both classes' desired speed
SPEED_MATCHED_SPREAD = 0.2  # [-] relative half-width of the uniform v0 range


def speed_matched_params() -> dict[str, DriverParams]:
    """Per-class parameters of the speed-matched control (see ``SPEED_MATCHED_V0``).

    Returns:
        ``{"conservative": ..., "aggressive": ...}``: each class's paper parameters with the
        same desired-speed distribution.
    """
    return {
        name: with_params(
            name, desired_speed=SPEED_MATCHED_V0, desired_speed_spread=SPEED_MATCHED_SPREAD
        )
        for name in DRIVER_CLASSES
    }


def with_params(behavior: str, **changes: float) -> DriverParams:
    """The default parameters of a class with some fields changed (a convenience for sweeps).

    Raises:
        DriversError: unknown class or field.
    """
    if behavior not in DRIVER_CLASSES:
        raise DriversError(f"unknown driver class {behavior!r} (expected {sorted(DRIVER_CLASSES)})")
    unknown = set(changes) - set(DriverParams.field_names())
    if unknown:
        raise DriversError(f"unknown driver parameter(s) {sorted(unknown)}")
    return replace(DRIVER_CLASSES[behavior].default_params(), **changes).validate()
