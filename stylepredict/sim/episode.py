"""What one simulated episode is, whichever engine ran it: the scenario, the labels and tracks
schemas, the recording on the 10 Hz grid and its tables, and writing it (MCAP + sidecars).

Recording choices: see ``stylepredict.sim.recorder``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import polars as pl

from stylepredict.errors import ConfigError
from stylepredict.sim.drivers import (
    DRIVER_CLASSES,
    DriverParams,
)
from stylepredict.sim.maneuvers import (
    ManeuverConfig,
)
from stylepredict.tracks import DEFAULT_RATE_HZ, TRACKS_SCHEMA

Stepping = Literal["road", "env"]
Engine = Literal["highway-env", "vector"]
ENGINES: tuple[str, ...] = ("highway-env", "vector")

LABELS_SCHEMA: dict[str, pl.DataType] = {
    "episode_id": pl.String(),
    "agent_id": pl.String(),
    "behavior": pl.String(),
    "is_ego": pl.Boolean(),
    "desired_speed_drawn": pl.Float64(),
    "idm_delta": pl.Float64(),
    **{name: pl.Float64() for name in DriverParams.field_names()},
    "crashed": pl.Boolean(),
    "crash_frame": pl.Int32(),
}
SIM_TRACKS_SCHEMA: dict[str, pl.DataType] = {**TRACKS_SCHEMA, "heading": pl.Float64()}


class SimulationError(ConfigError):
    """A scenario is inconsistent or an episode cannot be simulated or written."""


@dataclass(frozen=True)
class ScenarioConfig:
    """One traffic scenario (the paper's Table II axes and the recording options).

    Attributes:
        vehicles: vehicles besides the ego N (the ego is one more IDM/MOBIL driver).
        lanes: lanes L.
        aggressive_share: share of aggressive drivers among all vehicles [0, 1].
        duration: episode length [s].
        simulation_frequency: integration rate [Hz]; a multiple of ``record_rate``.
        record_rate: recording grid [Hz] (default the project's 10 Hz).
        vehicles_density: highway-env's spawn density factor [-].
        driver_params: optional per-class parameter overrides (calibration).
        maneuvers: ground-truth thresholds.
        name: prefix of the episode ids.
    """

    vehicles: int = 20
    lanes: int = 4
    aggressive_share: float = 0.3
    duration: float = 40.0
    simulation_frequency: int = 20
    record_rate: float = DEFAULT_RATE_HZ
    vehicles_density: float = 1.0
    driver_params: Mapping[str, DriverParams] | None = None
    maneuvers: ManeuverConfig = field(default_factory=ManeuverConfig)
    name: str = "sim"

    def validate(self) -> ScenarioConfig:
        """Check the options.

        Returns:
            self.

        Raises:
            SimulationError: an option is out of range or the rates do not fit.
        """
        if self.vehicles < 1 or self.lanes < 1:
            raise SimulationError(
                f"vehicles and lanes must be >= 1, got {self.vehicles}, {self.lanes}"
            )
        if not 0.0 <= self.aggressive_share <= 1.0:
            raise SimulationError(
                f"aggressive_share must be in [0, 1], got {self.aggressive_share}"
            )
        if not (self.duration > 0 and math.isfinite(self.duration)):
            raise SimulationError(f"duration must be > 0 s, got {self.duration}")
        if not self.record_rate > 0:
            raise SimulationError(f"record_rate must be > 0 Hz, got {self.record_rate}")
        ratio = self.simulation_frequency / self.record_rate
        if self.simulation_frequency <= 0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise SimulationError(
                f"simulation_frequency {self.simulation_frequency} Hz must be a positive multiple "
                f"of record_rate {self.record_rate} Hz"
            )
        frames = self.duration * self.record_rate
        if abs(frames - round(frames)) > 1e-6:
            raise SimulationError(
                f"duration {self.duration} s is not a whole number of {self.record_rate} Hz frames"
            )
        if not self.name or any(c in self.name for c in "/\\ "):
            raise SimulationError(
                f"name must be non-empty without '/', '\\' or spaces: {self.name!r}"
            )
        for cls_name in self.driver_params or {}:
            if cls_name not in DRIVER_CLASSES:
                raise SimulationError(f"unknown driver class {cls_name!r} in driver_params")
        self.maneuvers.validate()
        return self

    @property
    def steps_per_frame(self) -> int:
        """Simulation steps per recorded frame."""
        return round(self.simulation_frequency / self.record_rate)

    @property
    def n_frames(self) -> int:
        """Recorded frames, frame 0 included."""
        return round(self.duration * self.record_rate) + 1

    def episode_id(self, seed: int) -> str:
        """The id of the episode simulated with ``seed``."""
        share = f"{self.aggressive_share:.2f}".replace(".", "p")
        return f"{self.name}-n{self.vehicles}-l{self.lanes}-a{share}-s{seed}"

    def as_dict(self) -> dict[str, Any]:
        """Flat JSON-friendly parameters (for metadata and tracking)."""
        d = asdict(self)
        d["driver_params"] = (
            {k: v.as_dict() for k, v in self.driver_params.items()} if self.driver_params else None
        )
        return d


@dataclass
class SimEpisode:
    """A recorded episode.

    Attributes:
        episode_id: the id (file stem of its MCAP and sidecars).
        seed: the seed it was simulated with.
        config: the scenario.
        tracks: the tracks table (``SIM_TRACKS_SCHEMA``: the tracks schema plus ``heading``).
        labels: one row per agent (``LABELS_SCHEMA``).
        maneuvers: ground-truth intervals (``maneuvers.MANEUVERS_SCHEMA``).
        sim_steps: simulation steps taken.
        engine: the simulator that produced it (``highway-env`` or ``vector``).
    """

    episode_id: str
    seed: int
    config: ScenarioConfig
    tracks: pl.DataFrame
    labels: pl.DataFrame
    maneuvers: pl.DataFrame
    sim_steps: int
    engine: Engine = "highway-env"

    def write(self, out_dir: str | Path) -> dict[str, Path]:
        """Write ``<id>.mcap``, ``<id>.labels.parquet`` and ``<id>.maneuvers.parquet``.

        Returns:
            The paths by kind (``mcap``, ``labels``, ``maneuvers``).

        Raises:
            SimulationError: the folder cannot be written.
        """
        from stylepredict.ingest.writer import write_tracks_mcap

        out = Path(out_dir)
        try:
            out.mkdir(parents=True, exist_ok=True)
            paths = {
                "mcap": out / f"{self.episode_id}.mcap",
                "labels": out / f"{self.episode_id}.labels.parquet",
                "maneuvers": out / f"{self.episode_id}.maneuvers.parquet",
            }
            behaviors = dict(
                zip(
                    self.labels["agent_id"].to_list(),
                    self.labels["behavior"].to_list(),
                    strict=True,
                )
            )
            metadata = {
                "source": "stylepredict.sim (highway-env)",
                "seed": str(self.seed),
                "rate_hz": str(self.config.record_rate),
                "vehicles": str(self.config.vehicles),
                "lanes": str(self.config.lanes),
                "aggressive_share": str(self.config.aggressive_share),
                "duration_s": str(self.config.duration),
                "simulation_frequency_hz": str(self.config.simulation_frequency),
            }
            if self.engine == "vector":
                from stylepredict.sim.vector_mcap import write_sim_mcap

                metadata["source"] = "stylepredict.sim (vector, highway-env semantics)"
                metadata["engine"] = "vector"
                write_sim_mcap(self.tracks, paths["mcap"], labels=behaviors, metadata=metadata)
            else:
                write_tracks_mcap(self.tracks, paths["mcap"], labels=behaviors, metadata=metadata)
            self.labels.write_parquet(paths["labels"])
            self.maneuvers.write_parquet(paths["maneuvers"])
        except OSError as exc:
            raise SimulationError(
                f"cannot write episode {self.episode_id} to {out}: {exc}"
            ) from exc
        return paths


def _slip_velocity(v: Any, dt: float) -> tuple[float, float]:
    """Velocity of the centre over the vehicle's last integration step [m/s].

    highway-env's ``Vehicle.step`` moves the centre by speed·(cos(ψ+β), sin(ψ+β))·dt with the
    speed and heading *before* the step and β = arctan(tan(δ)/2), then updates ψ and the speed
    with the (clipped) command stored in ``v.action``. Undoing those two updates recovers the
    pre-step speed and heading, so the value equals the last step's displacement / dt.
    """
    steering = float(v.action["steering"])
    beta = math.atan(0.5 * math.tan(steering))
    speed_before = float(v.speed) - float(v.action["acceleration"]) * dt
    heading_before = float(v.heading) - speed_before * math.sin(beta) / (v.LENGTH / 2) * dt
    return (
        speed_before * math.cos(heading_before + beta),
        speed_before * math.sin(heading_before + beta),
    )


class _Recording:
    """Per-frame arrays (frames × vehicles) filled while stepping."""

    def __init__(self, n_frames: int, n_vehicles: int, dt: float) -> None:
        shape = (n_frames, n_vehicles)
        self.dt = dt
        self.x = np.zeros(shape)
        self.y = np.zeros(shape)
        self.vx = np.zeros(shape)
        self.vy = np.zeros(shape)
        self.speed = np.zeros(shape)
        self.heading = np.zeros(shape)
        self.lateral = np.zeros(shape)
        self.heading_error = np.zeros(shape)
        self.lane = np.zeros(shape, dtype=np.int16)
        self.target = np.zeros(shape, dtype=np.int16)
        self.crashed = np.zeros(shape, dtype=bool)

    def record(self, frame: int, vehicles: list[Any]) -> None:
        for i, v in enumerate(vehicles):
            px, py = float(v.position[0]), float(v.position[1])
            speed, heading = float(v.speed), float(v.heading)
            self.x[frame, i] = px
            self.y[frame, i] = py
            self.speed[frame, i] = speed
            self.heading[frame, i] = heading
            if frame == 0:  # nothing has moved yet: the spawn speed along the heading
                self.vx[frame, i] = speed * math.cos(heading)
                self.vy[frame, i] = speed * math.sin(heading)
            else:
                self.vx[frame, i], self.vy[frame, i] = _slip_velocity(v, self.dt)
            lane = v.lane
            longitudinal, lateral = lane.local_coordinates(v.position)
            self.lateral[frame, i] = lateral
            self.heading_error[frame, i] = lane.local_angle(heading, longitudinal)
            self.lane[frame, i] = v.lane_index[2]
            target = getattr(v, "target_lane_index", None) or v.lane_index
            self.target[frame, i] = target[2]
            self.crashed[frame, i] = bool(v.crashed)


def _tracks(episode_id: str, agent_ids: list[str], rec: _Recording, rate: float) -> pl.DataFrame:
    n_frames, n = rec.x.shape
    frames = np.repeat(np.arange(n_frames, dtype=np.int32), n)
    cols: dict[str, Any] = {
        "episode_id": [episode_id] * (n_frames * n),
        "frame": frames,
        "t": frames / rate,
        "agent_id": agent_ids * n_frames,
        "x": rec.x.ravel(),
        "y": rec.y.ravel(),
        "vx": rec.vx.ravel(),
        "vy": rec.vy.ravel(),
        "agent_type": ["car"] * (n_frames * n),
        "lane": rec.lane.ravel(),
        "heading": rec.heading.ravel(),
    }
    return pl.DataFrame(cols, schema=SIM_TRACKS_SCHEMA).sort("frame", "agent_id")
