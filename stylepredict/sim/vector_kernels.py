"""numba kernels of the vector simulator: highway-env 1.12.1's IDM/MOBIL traffic over arrays.

Every function mirrors one highway-env method on a straight road of parallel lanes along +x
(``RoadNetwork.straight_road_network`` with angle 0), with the same floating-point operations in
the same order:

=====================================  ============================================================
kernel                                 highway-env
=====================================  ============================================================
``neighbours``                         ``Road.neighbour_vehicles`` (``on_lane`` margin 1, tie rules)
``idm_acceleration``, ``desired_gap``  ``IDMVehicle.acceleration`` / ``desired_gap`` (projected dv)
``mobil``                              ``IDMVehicle.mobil`` (no route)
``change_lane_policy``                 ``IDMVehicle.change_lane_policy`` (abort rule, timer)
``steering_control``                   ``ControlledVehicle.steering_control``
``act_all``                            ``Road.act``: ``IDMVehicle.act`` / ``ControlledVehicle.act``
``step_all``                           ``Road.step``: ``Vehicle.step`` (clip, bicycle model,
                                       impact, closest lane), then ``handle_collisions``
                                       (:mod:`stylepredict.sim.vector_collisions`)
=====================================  ============================================================

On such a road ``local_coordinates`` is an exact subtraction (the lane direction is (1, 0) and its
start x is 0), the lane heading is exactly 0 and ``np.dot`` of two 2-vectors is written out as
``a0·b0 + a1·b1``. The transcendental functions are libm's, as numpy's scalar ones are when its
AVX-512 kernels are not dispatched (``NPY_DISABLE_CPU_FEATURES``) and OpenBLAS runs its plain
kernels (``OPENBLAS_CORETYPE=Prescott``); under those settings the trajectories are identical to
highway-env's, otherwise they differ by rounding in the last bits (tests/sim/test_vector.py).

Vehicles are indexed in ``road.vehicles`` order, and ``act_all`` decides them one after the other
(MOBIL's abort rule reads the targets already chosen in the same pass), as ``Road.act`` does.
"""

from __future__ import annotations

import math

import numpy as np

from stylepredict._numba import njit
from stylepredict.sim.vector_collisions import collide_all

VEHICLE_LENGTH = 5.0  # [m] highway-env Vehicle.LENGTH
HALF_LENGTH = VEHICLE_LENGTH / 2  # [m] LENGTH / 2 of the bicycle model
LANE_WIDTH = 4.0  # [m] StraightLane.DEFAULT_WIDTH
LANE_VEHICLE_LENGTH = 5.0  # [m] AbstractLane.VEHICLE_LENGTH (on_lane / is_reachable_from bounds)
ON_LANE_MARGIN = 1.0  # [m] margin of neighbour_vehicles' on_lane test
MAX_SPEED = 40.0  # [m/s] Vehicle.MAX_SPEED
MIN_SPEED = -40.0  # [m/s] Vehicle.MIN_SPEED
TAU_PURSUIT = 0.5 * 0.2  # [s] ControlledVehicle.TAU_PURSUIT = 0.5 × TAU_HEADING
KP_A = 1 / 0.6  # [1/s] ControlledVehicle.KP_A
KP_HEADING = 1 / 0.2  # [1/s] ControlledVehicle.KP_HEADING
KP_LATERAL = 1 / 0.6  # [1/s] ControlledVehicle.KP_LATERAL
MAX_STEERING_ANGLE = np.pi / 3  # [rad] ControlledVehicle.MAX_STEERING_ANGLE
LANE_CHANGE_DELAY = 1.0  # [s] IDMVehicle.LANE_CHANGE_DELAY
NOT_ZERO_EPS = 1e-2  # utils.not_zero's eps
PI = np.pi

KIND_IDM = 0  # an IDMVehicle (the paper's drivers or highway-env's stock traffic)
KIND_CONTROLLED = 1  # a ControlledVehicle/MDPVehicle ego: steering + speed control to targets

# Columns of the per-vehicle parameter matrix (highway-env attribute in the comment).
P_ACC_MAX = 0  # ACC_MAX [m/s²]
P_COMFORT_ACC_MAX = 1  # COMFORT_ACC_MAX [m/s²]
P_COMFORT_ACC_MIN = 2  # COMFORT_ACC_MIN [m/s²] (negative)
P_DISTANCE_WANTED = 3  # DISTANCE_WANTED [m] (s0 + length)
P_TIME_WANTED = 4  # TIME_WANTED [s]
P_DELTA = 5  # DELTA [-]
P_POLITENESS = 6  # POLITENESS [-]
P_MIN_ACC_GAIN = 7  # LANE_CHANGE_MIN_ACC_GAIN [m/s²]
P_MAX_BRAKING_IMPOSED = 8  # LANE_CHANGE_MAX_BRAKING_IMPOSED [m/s²]
N_PARAMS = 9

# Status codes returned by the stepping kernels.
OK = 0
PAST_ROAD_END = 1  # a vehicle reached the end of its target lane (follow_road would switch)


@njit(cache=True)
def not_zero(x: float) -> float:
    """``utils.not_zero`` with eps 1e-2."""
    if abs(x) > NOT_ZERO_EPS:
        return x
    if x >= 0:
        return NOT_ZERO_EPS
    return -NOT_ZERO_EPS


@njit(cache=True)
def wrap_to_pi(x: float) -> float:
    """``utils.wrap_to_pi``: ((x + π) mod 2π) − π with Python's modulo sign rule."""
    return ((x + PI) % (2 * PI)) - PI


@njit(cache=True)
def clip(x: float, low: float, high: float) -> float:
    """``np.clip`` of a scalar."""
    return min(max(x, low), high)


@njit(cache=True)
def neighbours(
    i: int, lane: int, x: np.ndarray, y: np.ndarray, lane_y: np.ndarray, lane_length: float
) -> tuple[int, int]:
    """Front and rear vehicle of ``i`` on ``lane`` (−1 for none), ``Road.neighbour_vehicles``.

    The stock loop keeps the last vehicle (in road order) among those with the smallest
    s_v >= s as front and the first among those with the largest s_v < s as rear.
    """
    s = x[i]
    half = LANE_WIDTH / 2 + ON_LANE_MARGIN
    s_front = 0.0
    s_rear = 0.0
    front = -1
    rear = -1
    y0 = lane_y[lane]
    for v in range(x.shape[0]):
        if v == i:
            continue
        s_v = x[v]
        lat_v = y[v] - y0
        if not (
            abs(lat_v) <= half and -LANE_VEHICLE_LENGTH <= s_v < lane_length + LANE_VEHICLE_LENGTH
        ):
            continue
        if s <= s_v and (front < 0 or s_v <= s_front):
            s_front = s_v
            front = v
        if s_v < s and (rear < 0 or s_v > s_rear):
            s_rear = s_v
            rear = v
    return front, rear


@njit(cache=True)
def desired_gap(
    dec: int, ego: int, front: int, speed: np.ndarray, heading: np.ndarray, params: np.ndarray
) -> float:
    """``IDMVehicle.desired_gap`` (projected) with the parameters of vehicle ``dec``."""
    d0 = params[dec, P_DISTANCE_WANTED]
    tau = params[dec, P_TIME_WANTED]
    ab = -params[dec, P_COMFORT_ACC_MAX] * params[dec, P_COMFORT_ACC_MIN]
    ce = math.cos(heading[ego])
    se = math.sin(heading[ego])
    dvx = speed[ego] * ce - speed[front] * math.cos(heading[front])
    dvy = speed[ego] * se - speed[front] * math.sin(heading[front])
    dv = dvx * ce + dvy * se
    gap: float = d0 + speed[ego] * tau + speed[ego] * dv / (2 * math.sqrt(ab))
    return gap


@njit(cache=True)
def idm_acceleration(
    dec: int,
    ego: int,
    front: int,
    x: np.ndarray,
    speed: np.ndarray,
    heading: np.ndarray,
    target_speed: np.ndarray,
    params: np.ndarray,
    speed_limit: float,
) -> float:
    """``IDMVehicle.acceleration`` of ``ego`` behind ``front`` as judged by vehicle ``dec``.

    ``ego`` < 0 gives 0 (no vehicle); ``front`` < 0 means a free road. ``speed_limit`` is NaN
    when the lanes have none.
    """
    if ego < 0:
        return 0.0
    ego_target_speed = target_speed[ego]
    if not math.isnan(speed_limit):
        ego_target_speed = clip(ego_target_speed, 0.0, speed_limit)
    a_max = params[dec, P_COMFORT_ACC_MAX]
    acceleration: float = a_max * (
        1 - math.pow(max(speed[ego], 0.0) / abs(not_zero(ego_target_speed)), params[dec, P_DELTA])
    )
    if front >= 0:
        d = x[front] - x[ego]
        r = desired_gap(dec, ego, front, speed, heading, params) / not_zero(d)
        acceleration -= a_max * (r * r)
    return acceleration


@njit(cache=True)
def mobil(
    i: int,
    lane: int,
    x: np.ndarray,
    y: np.ndarray,
    speed: np.ndarray,
    heading: np.ndarray,
    lane_index: np.ndarray,
    target_speed: np.ndarray,
    params: np.ndarray,
    lane_y: np.ndarray,
    lane_length: float,
    speed_limit: float,
) -> bool:
    """``IDMVehicle.mobil``: is the change of ``i`` to ``lane`` safe and worth it?"""
    new_preceding, new_following = neighbours(i, lane, x, y, lane_y, lane_length)
    new_following_a = idm_acceleration(
        i, new_following, new_preceding, x, speed, heading, target_speed, params, speed_limit
    )
    new_following_pred_a = idm_acceleration(
        i, new_following, i, x, speed, heading, target_speed, params, speed_limit
    )
    if new_following_pred_a < -params[i, P_MAX_BRAKING_IMPOSED]:
        return False
    old_preceding, old_following = neighbours(i, lane_index[i], x, y, lane_y, lane_length)
    self_pred_a = idm_acceleration(
        i, i, new_preceding, x, speed, heading, target_speed, params, speed_limit
    )
    self_a = idm_acceleration(
        i, i, old_preceding, x, speed, heading, target_speed, params, speed_limit
    )
    old_following_a = idm_acceleration(
        i, old_following, i, x, speed, heading, target_speed, params, speed_limit
    )
    old_following_pred_a = idm_acceleration(
        i, old_following, old_preceding, x, speed, heading, target_speed, params, speed_limit
    )
    jerk = (
        self_pred_a
        - self_a
        + params[i, P_POLITENESS]
        * (new_following_pred_a - new_following_a + old_following_pred_a - old_following_a)
    )
    return not (jerk < params[i, P_MIN_ACC_GAIN])


@njit(cache=True)
def change_lane_policy(
    i: int,
    x: np.ndarray,
    y: np.ndarray,
    speed: np.ndarray,
    heading: np.ndarray,
    lane_index: np.ndarray,
    target_lane: np.ndarray,
    target_speed: np.ndarray,
    timer: np.ndarray,
    params: np.ndarray,
    lane_y: np.ndarray,
    lane_length: float,
    speed_limit: float,
) -> None:
    """``IDMVehicle.change_lane_policy``: abort a change into a contested lane, or ask MOBIL."""
    n = x.shape[0]
    if lane_index[i] != target_lane[i]:
        for v in range(n):
            if v != i and lane_index[v] != target_lane[i] and target_lane[v] == target_lane[i]:
                d = x[v] - x[i]
                d_star = desired_gap(i, i, v, speed, heading, params)
                if 0 < d < d_star:
                    target_lane[i] = lane_index[i]
                    break
        return
    if not timer[i] > LANE_CHANGE_DELAY:  # utils.do_every(LANE_CHANGE_DELAY, timer)
        return
    timer[i] = 0.0
    n_lanes = lane_y.shape[0]
    current = lane_index[i]
    for side in (current - 1, current + 1):
        if side < 0 or side >= n_lanes:
            continue
        lateral = y[i] - lane_y[side]
        if not (abs(lateral) <= 2 * LANE_WIDTH and 0 <= x[i] < lane_length + LANE_VEHICLE_LENGTH):
            continue
        if abs(speed[i]) < 1:
            continue
        if mobil(
            i,
            side,
            x,
            y,
            speed,
            heading,
            lane_index,
            target_speed,
            params,
            lane_y,
            lane_length,
            speed_limit,
        ):
            target_lane[i] = side


@njit(cache=True)
def steering_control(
    i: int, lane: int, y: np.ndarray, speed: np.ndarray, heading: np.ndarray, lane_y: np.ndarray
) -> float:
    """``ControlledVehicle.steering_control`` towards the centre of ``lane`` (heading 0)."""
    lateral = y[i] - lane_y[lane]
    lateral_speed_command = -KP_LATERAL * lateral
    heading_command = math.asin(clip(lateral_speed_command / not_zero(speed[i]), -1.0, 1.0))
    heading_ref = 0.0 + clip(heading_command, -PI / 4, PI / 4)
    heading_rate_command = KP_HEADING * wrap_to_pi(heading_ref - heading[i])
    slip_angle = math.asin(
        clip(VEHICLE_LENGTH / 2 / not_zero(speed[i]) * heading_rate_command, -1.0, 1.0)
    )
    steering_angle = math.atan(2 * math.tan(slip_angle))
    return clip(steering_angle, -MAX_STEERING_ANGLE, MAX_STEERING_ANGLE)


@njit(cache=True)
def act_all(
    x: np.ndarray,
    y: np.ndarray,
    speed: np.ndarray,
    heading: np.ndarray,
    lane_index: np.ndarray,
    target_lane: np.ndarray,
    target_speed: np.ndarray,
    timer: np.ndarray,
    crashed: np.ndarray,
    steering: np.ndarray,
    acceleration: np.ndarray,
    kind: np.ndarray,
    params: np.ndarray,
    lane_y: np.ndarray,
    lane_length: float,
    speed_limit: float,
) -> int:
    """``Road.act``: every vehicle decides its steering and acceleration, in road order.

    Returns:
        ``OK``, or ``PAST_ROAD_END`` when a target lane ends under a vehicle (highway-env would
        switch to a next lane, which a straight road does not have).
    """
    n = x.shape[0]
    for i in range(n):
        if kind[i] == KIND_IDM and crashed[i]:
            continue
        if x[i] > lane_length - LANE_VEHICLE_LENGTH / 2:  # follow_road: after_end
            return PAST_ROAD_END
        if kind[i] == KIND_CONTROLLED:
            steering[i] = clip(
                steering_control(i, target_lane[i], y, speed, heading, lane_y),
                -MAX_STEERING_ANGLE,
                MAX_STEERING_ANGLE,
            )
            acceleration[i] = KP_A * (target_speed[i] - speed[i])
            continue
        change_lane_policy(
            i,
            x,
            y,
            speed,
            heading,
            lane_index,
            target_lane,
            target_speed,
            timer,
            params,
            lane_y,
            lane_length,
            speed_limit,
        )
        steer = clip(
            steering_control(i, target_lane[i], y, speed, heading, lane_y),
            -MAX_STEERING_ANGLE,
            MAX_STEERING_ANGLE,
        )
        front, _ = neighbours(i, lane_index[i], x, y, lane_y, lane_length)
        acc = idm_acceleration(i, i, front, x, speed, heading, target_speed, params, speed_limit)
        if lane_index[i] != target_lane[i]:
            front, _ = neighbours(i, target_lane[i], x, y, lane_y, lane_length)
            target_acc = idm_acceleration(
                i, i, front, x, speed, heading, target_speed, params, speed_limit
            )
            acc = min(acc, target_acc)
        acc = clip(acc, -params[i, P_ACC_MAX], params[i, P_ACC_MAX])
        steering[i] = steer
        acceleration[i] = acc
    return OK


@njit(cache=True)
def closest_lane(x: float, y: float, heading: float, lane_y: np.ndarray, lane_length: float) -> int:
    """``RoadNetwork.get_closest_lane_index``: the stock distance with heading, first minimum."""
    best = 0
    best_d = 0.0
    for k in range(lane_y.shape[0]):
        s = x - 0.0
        r = y - lane_y[k]
        angle = abs(wrap_to_pi(heading - 0.0))
        d = abs(r) + max(s - lane_length, 0.0) + max(0.0 - s, 0.0) + 1.0 * angle
        if k == 0 or d < best_d:
            best_d = d
            best = k
    return best


@njit(cache=True)
def step_all(
    x: np.ndarray,
    y: np.ndarray,
    speed: np.ndarray,
    heading: np.ndarray,
    lane_index: np.ndarray,
    timer: np.ndarray,
    crashed: np.ndarray,
    has_impact: np.ndarray,
    impact: np.ndarray,
    steering: np.ndarray,
    acceleration: np.ndarray,
    kind: np.ndarray,
    lane_y: np.ndarray,
    lane_length: float,
    dt: float,
) -> None:
    """``Road.step``: integrate every vehicle, then check every pair (i < j) for collisions."""
    n = x.shape[0]
    for i in range(n):
        if kind[i] == KIND_IDM:
            timer[i] += dt
        if crashed[i]:  # Vehicle.clip_actions
            steering[i] = 0.0
            acceleration[i] = -1.0 * speed[i]
        if speed[i] > MAX_SPEED:
            acceleration[i] = min(acceleration[i], 1.0 * (MAX_SPEED - speed[i]))
        elif speed[i] < MIN_SPEED:
            acceleration[i] = max(acceleration[i], 1.0 * (MIN_SPEED - speed[i]))
        beta = math.atan(1 / 2 * math.tan(steering[i]))
        vx = speed[i] * math.cos(heading[i] + beta)
        vy = speed[i] * math.sin(heading[i] + beta)
        x[i] += vx * dt
        y[i] += vy * dt
        if has_impact[i]:
            x[i] += impact[i, 0]
            y[i] += impact[i, 1]
            crashed[i] = True
            has_impact[i] = False
        heading[i] += speed[i] * math.sin(beta) / (VEHICLE_LENGTH / 2) * dt
        speed[i] += acceleration[i] * dt
        lane_index[i] = closest_lane(x[i], y[i], heading[i], lane_y, lane_length)
    collide_all(x, y, speed, heading, crashed, has_impact, impact, dt)


@njit(cache=True)
def record_frame(
    frame: int,
    x: np.ndarray,
    y: np.ndarray,
    speed: np.ndarray,
    heading: np.ndarray,
    lane_index: np.ndarray,
    target_lane: np.ndarray,
    crashed: np.ndarray,
    steering: np.ndarray,
    acceleration: np.ndarray,
    lane_y: np.ndarray,
    dt: float,
    out_f: np.ndarray,
    out_i: np.ndarray,
) -> None:
    """Record one frame as the recorder does (``stylepredict.sim.episode._Recording``).

    ``out_f[frame, :, c]``: x, y, vx, vy, speed, heading, lateral offset, heading error;
    ``out_i[frame, :, c]``: lane, target lane, crashed. The velocity is the last integration
    step's slip velocity (frame 0: the spawn speed along the heading).
    """
    for i in range(x.shape[0]):
        out_f[frame, i, 0] = x[i]
        out_f[frame, i, 1] = y[i]
        if frame == 0:
            out_f[frame, i, 2] = speed[i] * math.cos(heading[i])
            out_f[frame, i, 3] = speed[i] * math.sin(heading[i])
        else:
            beta = math.atan(0.5 * math.tan(steering[i]))
            speed_before = speed[i] - acceleration[i] * dt
            heading_before = heading[i] - speed_before * math.sin(beta) / (VEHICLE_LENGTH / 2) * dt
            out_f[frame, i, 2] = speed_before * math.cos(heading_before + beta)
            out_f[frame, i, 3] = speed_before * math.sin(heading_before + beta)
        out_f[frame, i, 4] = speed[i]
        out_f[frame, i, 5] = heading[i]
        out_f[frame, i, 6] = y[i] - lane_y[lane_index[i]]
        out_f[frame, i, 7] = wrap_to_pi(heading[i] - 0.0)
        out_i[frame, i, 0] = lane_index[i]
        out_i[frame, i, 1] = target_lane[i]
        out_i[frame, i, 2] = 1 if crashed[i] else 0


@njit(cache=True)
def run_episode(
    x: np.ndarray,
    y: np.ndarray,
    speed: np.ndarray,
    heading: np.ndarray,
    lane_index: np.ndarray,
    target_lane: np.ndarray,
    target_speed: np.ndarray,
    timer: np.ndarray,
    crashed: np.ndarray,
    has_impact: np.ndarray,
    impact: np.ndarray,
    steering: np.ndarray,
    acceleration: np.ndarray,
    kind: np.ndarray,
    params: np.ndarray,
    lane_y: np.ndarray,
    lane_length: float,
    speed_limit: float,
    dt: float,
    n_frames: int,
    steps_per_frame: int,
    out_f: np.ndarray,
    out_i: np.ndarray,
) -> int:
    """Step ``(n_frames − 1) × steps_per_frame`` times, recording frame 0 and every k-th step.

    Returns:
        ``OK`` or the first non-OK status of ``act_all``.
    """
    record_frame(
        0,
        x,
        y,
        speed,
        heading,
        lane_index,
        target_lane,
        crashed,
        steering,
        acceleration,
        lane_y,
        dt,
        out_f,
        out_i,
    )
    for frame in range(1, n_frames):
        for _ in range(steps_per_frame):
            status = act_all(
                x,
                y,
                speed,
                heading,
                lane_index,
                target_lane,
                target_speed,
                timer,
                crashed,
                steering,
                acceleration,
                kind,
                params,
                lane_y,
                lane_length,
                speed_limit,
            )
            if status != OK:
                return status
            step_all(
                x,
                y,
                speed,
                heading,
                lane_index,
                timer,
                crashed,
                has_impact,
                impact,
                steering,
                acceleration,
                kind,
                lane_y,
                lane_length,
                dt,
            )
        record_frame(
            frame,
            x,
            y,
            speed,
            heading,
            lane_index,
            target_lane,
            crashed,
            steering,
            acceleration,
            lane_y,
            dt,
            out_f,
            out_i,
        )
    return OK


@njit(cache=True)
def advance(
    x: np.ndarray,
    y: np.ndarray,
    speed: np.ndarray,
    heading: np.ndarray,
    lane_index: np.ndarray,
    target_lane: np.ndarray,
    target_speed: np.ndarray,
    timer: np.ndarray,
    crashed: np.ndarray,
    has_impact: np.ndarray,
    impact: np.ndarray,
    steering: np.ndarray,
    acceleration: np.ndarray,
    kind: np.ndarray,
    params: np.ndarray,
    lane_y: np.ndarray,
    lane_length: float,
    speed_limit: float,
    dt: float,
    n_steps: int,
) -> int:
    """``n_steps`` times ``Road.act(); Road.step(dt)`` (one policy period of an env), unrecorded.

    Returns:
        ``OK`` or the first non-OK status of ``act_all``.
    """
    for _ in range(n_steps):
        status = act_all(
            x, y, speed, heading, lane_index, target_lane, target_speed, timer, crashed,
            steering, acceleration, kind, params, lane_y, lane_length, speed_limit,
        )  # fmt: skip
        if status != OK:
            return status
        step_all(
            x, y, speed, heading, lane_index, timer, crashed, has_impact, impact, steering,
            acceleration, kind, lane_y, lane_length, dt,
        )  # fmt: skip
    return OK
