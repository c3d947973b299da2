"""The speed-matched control: one desired-speed distribution for both classes, the rest as paper."""

from __future__ import annotations

import numpy as np

from stylepredict.sim.drivers import (
    SPEED_MATCHED_SPREAD,
    SPEED_MATCHED_V0,
    StyleDriver,
    make_traffic_env,
    speed_matched_params,
)


def test_both_classes_draw_desired_speed_from_one_range() -> None:
    env = make_traffic_env(40, 4, 0.5, seed=3, duration=5.0, driver_params=speed_matched_params())
    drivers = [v for v in env.road.vehicles if isinstance(v, StyleDriver)]
    lo, hi = (
        SPEED_MATCHED_V0 * (1 - SPEED_MATCHED_SPREAD),
        SPEED_MATCHED_V0 * (1 + SPEED_MATCHED_SPREAD),
    )
    by_class: dict[str, list[float]] = {"aggressive": [], "conservative": []}
    for v in drivers:
        by_class[v.BEHAVIOR].append(v.desired_speed_drawn)
        assert lo - 1e-9 <= v.desired_speed_drawn <= hi + 1e-9
    assert min(len(x) for x in by_class.values()) >= 10
    # the class means differ by far less than the paper's 40 vs 25 m/s
    gap = abs(np.mean(by_class["aggressive"]) - np.mean(by_class["conservative"]))
    assert gap < 3.0
    # the other parameters stay the paper's and differ between the classes
    agg = next(v for v in drivers if v.BEHAVIOR == "aggressive")
    con = next(v for v in drivers if v.BEHAVIOR == "conservative")
    assert agg.POLITENESS == 0.0 and con.POLITENESS == 0.5
    assert agg.TIME_WANTED == 1.2 and con.TIME_WANTED == 1.5
    env.close()
