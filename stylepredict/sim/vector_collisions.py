"""numba kernels of highway-env 1.12.1's collision check: ``RoadObject.handle_collisions``.

For every pair i < j in road order (``Road.step``): the spherical pre-check of
``_is_colliding`` (centre distance against the half diagonals plus i's travel in one step),
then ``utils.are_polygons_intersecting`` (separating axes over both rectangles' edges, with the
displacements over one step) and the impact translation, split half and half between the two
vehicles; a later pair overwrites an earlier impact, as highway-env's assignments do. Products
and sums are written in highway-env's order (``rotation @ points``, 2-vector dot products as
``a0·b0 + a1·b1``), see :mod:`stylepredict.sim.vector_kernels`.
"""

from __future__ import annotations

import math

import numpy as np

from stylepredict._numba import njit

VEHICLE_LENGTH = 5.0  # [m] highway-env Vehicle.LENGTH
VEHICLE_WIDTH = 2.0  # [m] highway-env Vehicle.WIDTH


@njit(cache=True)
def _polygon(x: float, y: float, heading: float, out: np.ndarray) -> None:
    """``RoadObject.polygon``: the 4 corners (and the first again) of the rotated rectangle."""
    c = math.cos(heading)
    s = math.sin(heading)
    hl = VEHICLE_LENGTH / 2
    hw = VEHICLE_WIDTH / 2
    px = (-hl, -hl, hl, hl)
    py = (-hw, hw, hw, -hw)
    for k in range(4):
        out[k, 0] = c * px[k] + -s * py[k] + x
        out[k, 1] = s * px[k] + c * py[k] + y
    out[4, 0] = out[0, 0]
    out[4, 1] = out[0, 1]


@njit(cache=True)
def _project(poly: np.ndarray, ax: float, ay: float) -> tuple[float, float]:
    min_p = 0.0
    max_p = 0.0
    for k in range(5):
        p = poly[k, 0] * ax + poly[k, 1] * ay
        if k == 0 or p < min_p:
            min_p = p
        if k == 0 or p > max_p:
            max_p = p
    return min_p, max_p


@njit(cache=True)
def _interval_distance(min_a: float, max_a: float, min_b: float, max_b: float) -> float:
    return min_b - max_a if min_a < min_b else min_a - max_b


@njit(cache=True)
def polygons_intersecting(
    a: np.ndarray, b: np.ndarray, dax: float, day: float, dbx: float, dby: float
) -> tuple[bool, bool, float, float]:
    """``utils.are_polygons_intersecting`` (separating axes): intersecting, will, translation."""
    intersecting = True
    will_intersect = True
    min_distance = np.inf
    tax = 0.0
    tay = 0.0
    for which in range(2):
        poly = a if which == 0 else b
        for k in range(4):
            nx = -poly[k + 1, 1] + poly[k, 1]
            ny = poly[k + 1, 0] - poly[k, 0]
            norm = math.sqrt(nx * nx + ny * ny)
            nx = nx / norm
            ny = ny / norm
            min_a, max_a = _project(a, nx, ny)
            min_b, max_b = _project(b, nx, ny)
            if _interval_distance(min_a, max_a, min_b, max_b) > 0:
                intersecting = False
            velocity_projection = nx * (dax - dbx) + ny * (day - dby)
            if velocity_projection < 0:
                min_a += velocity_projection
            else:
                max_a += velocity_projection
            distance = _interval_distance(min_a, max_a, min_b, max_b)
            if distance > 0:
                will_intersect = False
            if not intersecting and not will_intersect:
                break
            if abs(distance) < min_distance:
                min_distance = abs(distance)
                cax = ((a[0, 0] + a[1, 0]) + a[2, 0] + a[3, 0]) / 4
                cay = ((a[0, 1] + a[1, 1]) + a[2, 1] + a[3, 1]) / 4
                cbx = ((b[0, 0] + b[1, 0]) + b[2, 0] + b[3, 0]) / 4
                cby = ((b[0, 1] + b[1, 1]) + b[2, 1] + b[3, 1]) / 4
                dx = cax - cbx
                dy = cay - cby
                if dx * nx + dy * ny > 0:
                    tax, tay = nx, ny
                else:
                    tax, tay = -nx, -ny
    return intersecting, will_intersect, min_distance * tax, min_distance * tay


@njit(cache=True)
def collide_all(
    x: np.ndarray,
    y: np.ndarray,
    speed: np.ndarray,
    heading: np.ndarray,
    crashed: np.ndarray,
    has_impact: np.ndarray,
    impact: np.ndarray,
    dt: float,
) -> None:
    """``handle_collisions`` for every pair (i < j): impacts for the next step, crash flags."""
    n = x.shape[0]
    diagonal = math.sqrt(VEHICLE_LENGTH**2 + VEHICLE_WIDTH**2)
    poly_a = np.empty((5, 2))
    poly_b = np.empty((5, 2))
    for i in range(n):
        for j in range(i + 1, n):
            dx = x[j] - x[i]
            dy = y[j] - y[i]
            if math.sqrt(dx * dx + dy * dy) > (diagonal + diagonal) / 2 + speed[i] * dt:
                continue
            _polygon(x[i], y[i], heading[i], poly_a)
            _polygon(x[j], y[j], heading[j], poly_b)
            ci = math.cos(heading[i])
            si = math.sin(heading[i])
            cj = math.cos(heading[j])
            sj = math.sin(heading[j])
            intersecting, will_intersect, tx, ty = polygons_intersecting(
                poly_a,
                poly_b,
                speed[i] * ci * dt,
                speed[i] * si * dt,
                speed[j] * cj * dt,
                speed[j] * sj * dt,
            )
            if will_intersect:
                impact[i, 0] = tx / 2
                impact[i, 1] = ty / 2
                impact[j, 0] = -tx / 2
                impact[j, 1] = -ty / 2
                has_impact[i] = True
                has_impact[j] = True
            if intersecting:
                crashed[i] = True
                crashed[j] = True
