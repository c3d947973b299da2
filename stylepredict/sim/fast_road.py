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
from highway_env.road.road import LaneIndex, Road
from highway_env.vehicle.objects import Landmark

COLLISION_SLACK_M = 1e-6  # [m] margin on highway-env's spherical pre-check bound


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
        for order, v in enumerate(self.vehicles + self.objects):
            if isinstance(v, Landmark):
                continue
            s_v, lat_v = lane.local_coordinates(v.position)
            if lane.on_lane(v.position, s_v, lat_v, margin=1):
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
            return super().neighbour_vehicles(vehicle, lane_index)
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
