"""A highway-env ``Road`` that gives the same results as the stock one, with less Python per step.

Profiling highway-env 1.12 at N = 20, L = 4 puts ~40 % of a step in ``Road.neighbour_vehicles``
(every IDM and MOBIL evaluation loops over all vehicles and projects each onto a lane with
``local_coordinates``) and ~20 % in the all-pairs collision check. Two changes, neither of which
alters a single floating-point operation whose result reaches the state:

- **Lane index.** ``neighbour_vehicles`` computes, for each (lane, vehicle), the same
  ``lane.local_coordinates`` and ``lane.on_lane(..., margin=1)`` as the stock method, but once
  per lane between two position changes instead of once per query, keeps the objects on the
  lane sorted by (longitudinal coordinate, list order), and finds front and rear by bisection
  with the stock loop's tie rules. Positions change only in ``step``; the index is cleared at
  the start of ``act`` and of ``step`` (and after the vehicles moved).
- **Collision pre-filter.** Pairs whose centres are farther apart than highway-env's own
  spherical pre-check bound (plus 1e-6 m, so rounding can never drop a pair that the stock check
  would examine) cannot interact; the remaining pairs go through the stock
  ``handle_collisions`` in the stock (i, j) order.

With ``neighbour_vehicles_connected_lanes`` or road objects present, the stock code runs.
Bit-identity with the stock ``Road`` is tested (tests/sim/test_fast_road.py) and checked again
by the benchmark.
"""

from __future__ import annotations

from bisect import bisect_left
from typing import Any

import numpy as np
from highway_env.road.lane import StraightLane
from highway_env.road.road import LaneIndex, Road, RoadNetwork
from highway_env.utils import wrap_to_pi
from highway_env.vehicle.objects import Landmark

COLLISION_SLACK_M = 1e-6  # [m] margin on highway-env's spherical pre-check bound


def is_axis_aligned(lane: Any) -> bool:
    """A ``StraightLane`` along +x: its projections are plain subtractions, bit for bit.

    With direction (1, 0) and lateral direction (−0, 1), ``np.dot(delta, direction)`` is
    dx·1 + dy·0 = dx exactly (products by 0 and 1 are exact; an FMA gives the same), so
    ``local_coordinates`` is (x − x0, y − y0) and ``heading_at`` is ``lane.heading`` = 0.
    """
    return (
        type(lane) is StraightLane
        and float(lane.direction[0]) == 1.0
        and float(lane.direction[1]) == 0.0
        and float(lane.direction_lateral[0]) == 0.0
        and float(lane.direction_lateral[1]) == 1.0
    )


class FastNetwork(RoadNetwork):
    """``RoadNetwork`` whose ``get_closest_lane_index`` inlines the stock arithmetic.

    For a network of axis-aligned straight lanes it evaluates, per lane and in the stock order,
    exactly the stock expression ``|r| + max(s − length, 0) + max(0 − s, 0) + 1.0·|wrap(ψ − ψ_l)|``
    and keeps the first minimum (``np.argmin``'s rule); any other network uses the stock code.
    """

    def __init__(self) -> None:
        super().__init__()
        self._flat: list[tuple[LaneIndex, Any]] | None = None
        self._aligned = False

    def add_lane(self, _from: str, _to: str, lane: Any) -> None:
        self._flat = None
        super().add_lane(_from, _to, lane)

    def _lanes(self) -> list[tuple[LaneIndex, Any]]:
        if self._flat is None:
            self._flat = [
                ((_from, _to, _id), lane)
                for _from, to_dict in self.graph.items()
                for _to, lanes in to_dict.items()
                for _id, lane in enumerate(lanes)
            ]
            self._aligned = all(is_axis_aligned(lane) for _, lane in self._flat)
        return self._flat

    def get_closest_lane_index(
        self, position: np.ndarray, heading: float | None = None
    ) -> LaneIndex:
        """The stock closest-lane rule (position and heading distance), inlined."""
        lanes = self._lanes()
        if heading is None or not self._aligned or not lanes:
            return super().get_closest_lane_index(position, heading)
        px = position[0]
        py = position[1]
        best_index = lanes[0][0]
        best = None
        for index, lane in lanes:
            s = float(px - lane.start[0])
            r = float(py - lane.start[1])
            angle = np.abs(wrap_to_pi(heading - lane.heading))
            d = abs(r) + max(s - lane.length, 0) + max(0 - s, 0) + 1.0 * angle
            if best is None or d < best:
                best = d
                best_index = index
        return best_index


class FastRoad(Road):
    """Drop-in ``Road`` with a per-step lane index of projections and a collision pre-filter."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # lane -> (sorted longitudinal coordinates, entries (s, order, vehicle) sorted alike)
        self._lane_index: dict[Any, tuple[list[float], list[tuple[float, int, Any]]]] = {}

    def _lane_entries(self, lane: Any) -> tuple[list[float], list[tuple[float, int, Any]]]:
        """The objects on ``lane`` (stock ``on_lane`` with margin 1), sorted by (s, order)."""
        cached = self._lane_index.get(lane)
        if cached is not None:
            return cached
        entries = []
        aligned = is_axis_aligned(lane)
        x0, y0 = lane.start[0], lane.start[1]
        half_width = lane.width / 2 + 1  # on_lane(..., margin=1) of a StraightLane
        s_min, s_max = -lane.VEHICLE_LENGTH, lane.length + lane.VEHICLE_LENGTH
        for order, v in enumerate(self.vehicles + self.objects):
            if isinstance(v, Landmark):
                continue
            if aligned:
                s_v = float(v.position[0] - x0)
                lat_v = float(v.position[1] - y0)
                on = np.abs(lat_v) <= half_width and s_min <= s_v < s_max
            else:
                s_v, lat_v = lane.local_coordinates(v.position)
                on = lane.on_lane(v.position, s_v, lat_v, margin=1)
            if on:
                entries.append((s_v, order, v))
        entries.sort(key=lambda e: (e[0], e[1]))
        result = ([e[0] for e in entries], entries)
        self._lane_index[lane] = result
        return result

    def neighbour_vehicles(
        self, vehicle: Any, lane_index: LaneIndex = None
    ) -> tuple[Any | None, Any | None]:
        """The preceding and following vehicles on a lane (highway-env semantics, indexed).

        The stock loop keeps, as front, the *last* object in ``vehicles + objects`` order among
        those with the smallest s_v >= s, and as rear the *first* among those with the largest
        s_v < s; the sorted index reproduces both tie rules.
        """
        if self.neighbour_vehicles_connected_lanes:
            front, rear = super().neighbour_vehicles(vehicle, lane_index)
            return front, rear
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        lane = self.network.get_lane(lane_index)
        s = lane.local_coordinates(vehicle.position)[0]
        keys, entries = self._lane_entries(lane)
        n = len(entries)
        k = bisect_left(keys, s)
        v_front = None
        i = k
        while i < n:
            # the group of equal s_v starting at i; take its last member that is not the vehicle
            j = i
            while j + 1 < n and keys[j + 1] == keys[i]:
                j += 1
            for m in range(j, i - 1, -1):
                if entries[m][2] is not vehicle:
                    v_front = entries[m][2]
                    break
            if v_front is not None:
                break
            i = j + 1
        v_rear = None
        if k > 0:
            i = k - 1
            while i > 0 and keys[i - 1] == keys[k - 1]:
                i -= 1
            for m in range(i, k):
                if entries[m][2] is not vehicle:
                    v_rear = entries[m][2]
                    break
        return v_front, v_rear

    def act(self) -> None:
        """Decide every vehicle's action (the index is rebuilt from the current positions)."""
        self._lane_index.clear()
        super().act()

    def step(self, dt: float) -> None:
        """Step every vehicle, then handle collisions (highway-env order, pre-filtered pairs)."""
        self._lane_index.clear()
        vehicles = self.vehicles
        for vehicle in vehicles:
            vehicle.step(dt)
        self._lane_index.clear()
        if self.objects or len(vehicles) < 2:
            for i, vehicle in enumerate(vehicles):
                for other in vehicles[i + 1 :]:
                    vehicle.handle_collisions(other, dt)
                for obj in self.objects:
                    vehicle.handle_collisions(obj, dt)
            return
        positions = np.array([v.position for v in vehicles], dtype=float)
        diagonal = np.array([v.diagonal for v in vehicles], dtype=float)
        speed = np.array([v.speed for v in vehicles], dtype=float)
        delta = positions[:, None, :] - positions[None, :, :]
        distance = np.sqrt((delta**2).sum(axis=-1))
        reach = (diagonal[:, None] + diagonal[None, :]) / 2 + speed[:, None] * dt
        candidates = np.triu(distance <= reach + COLLISION_SLACK_M, k=1)
        for i, j in zip(*np.nonzero(candidates), strict=True):  # row-major: the stock order
            vehicles[i].handle_collisions(vehicles[j], dt)
