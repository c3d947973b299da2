"""``detect(tracks, ...)``: every detector behind one call, returning the events table."""

from __future__ import annotations

from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any

import polars as pl

from stylepredict.detection.flow import FlowParams, check_track_keys
from stylepredict.detection.lane_change import LaneChangeParams, lane_change_events
from stylepredict.detection.lanes import LaneModelParams, lane_model
from stylepredict.detection.learned import LearnedModel, learned_events
from stylepredict.detection.names import (
    DEFAULT_DETECTOR,
    DETECTORS,
    LANES,
    LEARNED,
    PAPER,
)
from stylepredict.detection.overspeeding import OverspeedingParams, overspeeding_events
from stylepredict.detection.overtaking import OvertakingParams, overtaking_events
from stylepredict.detection.paper import paper_events
from stylepredict.detection.road_paths import RoadPathParams
from stylepredict.detection.schema import EVENT_ORDER, EVENT_STYLES, events_frame
from stylepredict.detection.signals import compute_signals
from stylepredict.detection.weaving import WeavingParams, weaving_events
from stylepredict.engine.graph import check_radius
from stylepredict.errors import ConfigError

DEFAULT_PAPER_RADIUS_M = 20.0  # [m] the engine's default graph radius (SPEC §2)


@dataclass(frozen=True)
class DetectParams:
    """Parameters of the kinematic detector's parts (and the learned detector's model)."""

    flow: FlowParams = field(default_factory=FlowParams)
    lane_change: LaneChangeParams = field(default_factory=LaneChangeParams)
    overtaking: OvertakingParams = field(default_factory=OvertakingParams)
    weaving: WeavingParams = field(default_factory=WeavingParams)
    overspeeding: OverspeedingParams = field(default_factory=OverspeedingParams)
    lanes: LaneModelParams = field(default_factory=LaneModelParams)  # the ``lanes`` detector's
    road_paths: RoadPathParams = field(default_factory=RoadPathParams)  # lane changes' step 9
    learned: LearnedModel | None = None  # the learned detector's model (None: the shipped one)


def detect(
    tracks: pl.DataFrame,
    detector: str = DEFAULT_DETECTOR,
    radius: float | None = None,
    styles: tuple[str, ...] | None = None,
    params: DetectParams | None = None,
) -> pl.DataFrame:
    """Detect driving events in a tracks table.

    Args:
        tracks: a tracks table (``stylepredict.tracks`` schema), any orientation, no map.
        detector: ``"kinematic"`` (graph-relative kinematics), ``"paper"`` (SLE argmax) or
            ``"learned"`` (a small model over relative kinematics for the lane changes, trained
            on simulated scenes; its other styles are the kinematic detector's, built on its
            lane changes) or ``"lanes"`` (the kinematic detector deciding lane changes on lane
            boundaries learned from the episode's traffic, ``stylepredict.detection.lanes``;
            offline only). The default is ``DEFAULT_DETECTOR``.
        radius: the graph radius r [m] (default: 60 m for the flow frame, 20 m for the paper's
            engine).
        styles: keep only these styles (default: all of ``EVENT_STYLES``).
        params: the kinematic detector's parameters (``radius`` overrides ``params.flow``).

    Returns:
        The events table (``stylepredict.detection.schema.EVENTS_SCHEMA``).

    Raises:
        ConfigError: an unknown detector or style, or bad parameters.
        TracksError: a table that breaks the tracks schema.
    """
    if detector not in DETECTORS:
        raise ConfigError(f"unknown detector {detector!r}; choose from {', '.join(DETECTORS)}")
    wanted = tuple(styles) if styles else EVENT_STYLES
    unknown = [s for s in wanted if s not in EVENT_STYLES]
    if unknown:
        raise ConfigError(f"unknown style(s) {', '.join(unknown)}; choose from {EVENT_STYLES}")
    if radius is not None:
        check_radius(radius)
    check_track_keys(tracks)
    if detector == PAPER:
        rows = paper_events(tracks, radius or DEFAULT_PAPER_RADIUS_M)
    else:
        p = params or DetectParams()
        flow = p.flow if radius is None else FlowParams(**{**vars(p.flow), "radius": radius})
        signals = compute_signals(tracks, flow)
        if detector == LEARNED:
            rows = learned_events(
                signals, p.learned, detector=LEARNED, sudden_v_lat=p.lane_change.sudden_v_lat
            )
        elif detector == LANES:
            model = lane_model(signals, p.lanes)
            rows = lane_change_events(
                signals, p.lane_change, detector=LANES, lanes=model, road_paths=p.road_paths
            )
        else:
            rows = lane_change_events(signals, p.lane_change, road_paths=p.road_paths)
        rows += weaving_events(rows, p.weaving)
        rows += overtaking_events(signals, p.overtaking, detector=detector)
        rows += overspeeding_events(signals, p.overspeeding, detector=detector)
    return events_frame([r for r in rows if r["style"] in wanted])


#: Tasks ``detect_on`` splits a table into (whole episodes each).
DETECT_CHUNKS = 8


def detect_on(
    executor: Executor | None,
    tracks: pl.DataFrame,
    detector: str = DEFAULT_DETECTOR,
    chunks: int = DETECT_CHUNKS,
    **kw: Any,
) -> pl.DataFrame:
    """``detect(tracks, detector, **kw)`` on groups of whole episodes, spread over
    ``executor``'s workers (None: the same groups one after the other in this process).

    Every detector decides each episode from that episode's rows alone (its flow frame, lane
    model and graph neighbours are the episode's), so the stacked events of the groups are the
    events of the whole table up to rounding (running sums over the table end in other last
    digits; tested). The groups are the same with or without an executor, so the result is
    the same to the bit either way.

    Raises:
        The errors of ``detect``.
    """
    check_track_keys(tracks)  # a null episode would fall out of every group
    episodes = tracks["episode_id"].unique(maintain_order=True).to_list()
    size = -(-len(episodes) // max(1, chunks))
    groups = [episodes[k : k + size] for k in range(0, len(episodes), size)]
    if len(groups) < 2:
        return detect(tracks, detector=detector, **kw)
    parts_of = [tracks.filter(pl.col("episode_id").is_in(g)) for g in groups]
    if executor is None:
        parts = [detect(part, detector, **kw) for part in parts_of]
    else:
        futures = [executor.submit(detect, part, detector, **kw) for part in parts_of]
        parts = [f.result() for f in futures]
    return pl.concat(parts).sort(*EVENT_ORDER, maintain_order=True)
