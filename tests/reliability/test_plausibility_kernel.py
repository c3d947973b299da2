"""The plausibility check's numba kernels against the numpy versions they replaced: the
deviation test (``deviation``) and, further down, a whole pass (``check_pass``).

``_deviation_reference`` and ``_noise_scale_reference`` below are
``stylepredict.tracks.plausibility``'s code before the kernel (commit 8ece1a8), unchanged but
for their names; the kernel must give the same deviations and blame the same samples on
tracks built to reach every branch: track starts and ends, tracks of one and two samples,
repeated stamps, spikes, overflowing values, missing velocities and the noise widening.
"""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from stylepredict.tracks import plausibility
from stylepredict.tracks._plausibility_kernels import deviation

MIN_NOISE_SAMPLES = plausibility._MIN_NOISE_SAMPLES
RAYLEIGH_MEDIAN = float(np.sqrt(2.0 * np.log(2.0)))


def _deviation(
    t: np.ndarray,
    v: list[np.ndarray],
    same: np.ndarray,
    accel: float,
    slack: float,
    velocity: bool = False,
    noise_factor: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The kernel under test, called as the reference is."""
    f64 = np.float64
    c0, c1 = (np.ascontiguousarray(c, f64) for c in v)
    same = np.ascontiguousarray(same, np.bool_)
    args = (float(accel), float(slack), bool(velocity), float(noise_factor))
    dev, blame = deviation(np.ascontiguousarray(t, f64), c0, c1, same, *args, MIN_NOISE_SAMPLES)
    return dev, blame


def _noise_scale_reference(dev: np.ndarray, interior: np.ndarray, same: np.ndarray) -> np.ndarray:
    """Per sorted sample, its track's noise scale: the median interior deviation from the
    neighbours' path as a Gaussian standard deviation (``/ RAYLEIGH_MEDIAN``; robust to a
    few spikes), 0 for a track with fewer than ``MIN_NOISE_SAMPLES`` interior samples."""
    track = np.concatenate([[0], np.cumsum(~same)])  # track index of every sorted sample
    frame = pl.DataFrame({"track": track[interior], "dev": dev[interior]})
    per = frame.group_by("track").agg(pl.col("dev").median(), pl.len().alias("n"))
    scale = np.zeros(int(track[-1]) + 1 if track.size else 0)
    ok = per["n"].to_numpy() >= MIN_NOISE_SAMPLES
    scale[per["track"].to_numpy()[ok]] = per["dev"].to_numpy()[ok] / RAYLEIGH_MEDIAN
    out: np.ndarray = scale[track]
    return out


def _deviation_reference(
    t: np.ndarray,
    v: list[np.ndarray],
    same: np.ndarray,
    accel: float,
    slack: float,
    velocity: bool = False,
    noise_factor: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Per sorted sample: distance from the neighbours' path, and whether to blame it.

    ``v`` holds the coordinates (x, y or vx, vy) in sorted order; ``same[k]`` says samples
    k and k+1 belong to one agent. The bound is what an acceleration of at most ``accel``
    allows: for positions ``accel (t1 − t0)(t2 − t1) / 2`` off the chord, for velocities
    (``velocity``) ``2 accel (t1 − t0)(t2 − t1) / (t2 − t0)`` (a velocity is Lipschitz, not
    smooth: a vehicle may start braking or steering between two samples), plus ``slack``,
    or, where larger, ``noise_factor`` times the track's noise scale (``_noise_scale``; twice
    that at a track's ends, whose extrapolated deviation has twice the spread).
    """
    n = t.size
    dev = np.zeros(n)
    bound = np.full(n, np.inf)
    if n < 3:
        return dev, np.zeros(n, bool)
    mid = same[:-1] & same[1:]  # sample k+1 has both neighbours
    t0, t1, t2 = t[:-2], t[1:-1], t[2:]
    span = t2 - t0
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        w = np.where(span > 0, (t1 - t0) / span, 0.5)
        sq = sum((c[1:-1] - (c[:-2] + (c[2:] - c[:-2]) * w)) ** 2 for c in v)
        e_mid = np.sqrt(sq)
        b_mid = (
            2 * accel * (t1 - t0) * (t2 - t1) / np.where(span > 0, span, 1.0) + slack
            if velocity
            else accel * (t1 - t0) * (t2 - t1) / 2 + slack
        )
        # ends: extrapolate from the two samples inside the track
        ext = np.where(t2 - t1 > 0, (t1 - t0) / np.where(t2 > t1, t2 - t1, 1.0), 1.0)
        e_first = np.sqrt(sum((c[:-2] - (c[1:-1] - (c[2:] - c[1:-1]) * ext)) ** 2 for c in v))
        b_first = accel * (t1 - t0) * (t2 - t0) / 2 + slack
        ext_l = np.where(t1 - t0 > 0, (t2 - t1) / np.where(t1 > t0, t1 - t0, 1.0), 1.0)
        e_last = np.sqrt(sum((c[2:] - (c[1:-1] + (c[1:-1] - c[:-2]) * ext_l)) ** 2 for c in v))
        b_last = accel * (t2 - t1) * (t2 - t0) / 2 + slack
    dev[1:-1] = np.where(mid, e_mid, 0.0)
    bound[1:-1] = np.where(mid, b_mid, np.inf)
    starts = np.zeros(n, bool)
    starts[0] = True
    starts[1:] = ~same
    ends = np.zeros(n, bool)
    ends[-1] = True
    ends[:-1] = ~same
    first_ok = starts[:-2] & mid  # a track start followed by two samples of its agent
    last_ok = ends[2:] & mid
    dev[:-2] = np.where(first_ok, e_first, dev[:-2])
    bound[:-2] = np.where(first_ok, b_first, bound[:-2])
    dev[2:] = np.where(last_ok, e_last, dev[2:])
    bound[2:] = np.where(last_ok, b_last, bound[2:])
    dev = np.nan_to_num(dev, nan=0.0, posinf=np.finfo(float).max)
    if noise_factor > 0:
        interior = np.zeros(n, bool)
        interior[1:-1] = mid
        scale = _noise_scale_reference(dev, interior, same)
        widen = np.maximum(noise_factor * scale - slack, 0.0)
        edge = np.zeros(n, bool)
        edge[:-2] |= first_ok
        edge[2:] |= last_ok
        bound = bound + np.where(edge & ~interior, 2.0 * widen, widen)
    over = dev > bound
    left = np.zeros(n)
    right = np.zeros(n)
    left[1:] = np.where(same, dev[:-1], 0.0)
    right[:-1] = np.where(same, dev[1:], 0.0)
    return dev, over & (dev >= left) & (dev >= right)


def _sorted_samples(seed: int) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Sorted samples of ~120 tracks of 1 to 80 samples: smooth paths with noise of a
    per-track scale, repeated and uneven stamps, spikes and a few overflowing values."""
    rng = np.random.default_rng(seed)
    lengths = rng.choice([1, 2, 3, 4, 8, 11, 12, 25, 80], size=120)
    t_parts, x_parts, y_parts, same_parts = [], [], [], []
    for m in lengths:
        steps = rng.choice([0.1, 0.1, 0.1, 0.05, 0.2, 0.0], size=m)
        steps[0] = rng.uniform(0, 5)
        t = np.cumsum(steps)
        speed, heading = rng.uniform(0, 30), rng.uniform(-np.pi, np.pi)
        noise = rng.choice([0.0, 0.05, 0.5])
        x = speed * np.cos(heading) * t + 0.5 * rng.uniform(-3, 3) * t**2 + rng.normal(0, noise, m)
        y = speed * np.sin(heading) * t + rng.normal(0, noise, m)
        spikes = rng.random(m) < 0.04
        x[spikes] += rng.choice([-1, 1], spikes.sum()) * rng.uniform(1, 50, spikes.sum())
        if rng.random() < 0.03:
            x[rng.integers(m)] = 1e300  # squares overflow to inf: nan_to_num's posinf branch
        t_parts.append(t)
        x_parts.append(x)
        y_parts.append(y)
        same_parts.append(np.r_[np.ones(m - 1, bool), False])
    same = np.concatenate(same_parts)[:-1]
    return np.concatenate(t_parts), [np.concatenate(x_parts), np.concatenate(y_parts)], same


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("velocity", [False, True])
@pytest.mark.parametrize("noise_factor", [0.0, 6.0])
def test_the_kernel_matches_the_numpy_reference(
    seed: int, velocity: bool, noise_factor: float
) -> None:
    t, v, same = _sorted_samples(seed)
    if velocity:  # missing velocities split tracks, as check_observations' vel_same does
        same = same & (np.random.default_rng(seed + 100).random(same.size) > 0.02)
    accel, slack = (30.0, 2.0) if velocity else (30.0, 1.0)
    dev_ref, blame_ref = _deviation_reference(t, v, same, accel, slack, velocity, noise_factor)
    dev, blame = _deviation(t, v, same, accel, slack, velocity, noise_factor)
    np.testing.assert_array_equal(dev, dev_ref)
    np.testing.assert_array_equal(blame, blame_ref)
    # the cases reach both outcomes and the overflow branch
    assert 0 < blame.sum() < blame.size // 4
    assert (dev == np.finfo(float).max).any()


@pytest.mark.parametrize("n", [0, 1, 2, 3])
def test_tiny_inputs_match_the_reference(n: int) -> None:
    t = np.arange(n) * 0.1
    v = [np.array([0.0, 5.0, 0.0])[:n], np.zeros(n)]
    same = np.ones(max(n - 1, 0), bool)
    for velocity in (False, True):
        dev_ref, blame_ref = _deviation_reference(t, v, same, 30.0, 1.0, velocity, 6.0)
        dev, blame = _deviation(t, v, same, 30.0, 1.0, velocity, 6.0)
        np.testing.assert_array_equal(dev, dev_ref)
        np.testing.assert_array_equal(blame, blame_ref)


def test_the_noise_median_is_polars_median_to_the_last_bit() -> None:
    """Of an even count, numpy's ``(lo + hi) / 2`` differs from polars' median in the last
    bit now and then; that bit can move a deviation across its bound. A track found by search
    (in review) where it did: sample 0, extrapolated, lies between the two bounds."""
    x = np.array(
        [
            *(5.49207928585528, 0.6657820292821932, 2.346698370861299, -2.630367381307939),
            *(0.7239161378227218, -0.2110471830216745, 0.7793647137401867, 0.8677213780652736),
            *(0.05283808503854799, -1.0159735470221951, -1.3970518935029943, -1.8741786885931646),
        ]
    )
    t, same, v = np.arange(12) * 0.1, np.ones(11, bool), [x, np.zeros(12)]
    interior = _deviation_reference(t, v, same, 30.0, 1.0, False, 0.0)[0][1:11]
    assert pl.Series(interior).median() != np.median(interior)  # the case is the ulp case
    _dev_ref, blame_ref = _deviation_reference(t, v, same, 30.0, 1.0, False, 6.0)
    _dev, blame = _deviation(t, v, same, 30.0, 1.0, False, 6.0)
    np.testing.assert_array_equal(blame, blame_ref)


def test_the_median_kernel_against_polars() -> None:
    from stylepredict.tracks._plausibility_kernels import _median

    rng = np.random.default_rng(5)
    for _ in range(2000):
        values = rng.random(int(rng.integers(1, 30))) * rng.choice([1e-3, 1.0, 37.1, 1e300])
        assert _median(values) == pl.Series(values).median()
    huge = np.full(12, 1.7e308)  # lo + hi overflows; lo + (hi − lo) / 2 does not
    assert _median(huge) == pl.Series(huge).median() == 1.7e308
    for values in ([np.inf] * 4, [1.0, 2.0, np.inf, np.inf], [1.0, 2.0, 3.0, np.inf]):
        assert _median(np.array(values)) == pl.Series(values).median()


def test_an_infinite_noise_factor_leaves_short_tracks_their_plain_bound() -> None:
    """The one deliberate difference: with ``noise_factor = inf`` the reference's bound of a
    track too short for a noise scale was ``inf · 0 = NaN``, so its 5 m spike passed; the
    kernel holds it to the bound without widening, as any finite factor does."""
    x = np.zeros(6)
    x[3] = 5.0
    t, same, v = np.arange(6) * 0.1, np.ones(5, bool), [x, np.zeros(6)]
    with np.errstate(invalid="ignore"):
        assert not _deviation_reference(t, v, same, 30.0, 1.0, False, np.inf)[1].any()
    blamed = _deviation(t, v, same, 30.0, 1.0, False, np.inf)[1]
    np.testing.assert_array_equal(blamed, _deviation(t, v, same, 30.0, 1.0, False, 6.0)[1])
    assert blamed[3]


# -- the whole pass: ``check_pass`` against the numpy pass it replaced ---------------------


def _spikes_reference(bad_pair: np.ndarray, same: np.ndarray) -> np.ndarray:
    """Samples to blame for the bad pairs (pair k joins samples k and k+1 of one agent)."""
    n = bad_pair.size + 1
    d_in = np.zeros(n, bool)
    d_out = np.zeros(n, bool)
    d_in[1:] = bad_pair & same
    d_out[:-1] = bad_pair & same
    first = np.ones(n, bool)
    first[1:] = ~same
    spike = d_in & d_out
    # a track's first sample is the odd one out if its neighbour agrees with the next sample
    next_ok = np.ones(n, bool)
    next_ok[:-1] = ~d_out[1:]
    start = first & d_out & next_ok
    blamed_before = np.zeros(n, bool)
    blamed_before[1:] = (spike | start)[:-1]
    step = d_in & ~d_out & ~blamed_before
    return spike | start | step


def _pass_reference(
    order: np.ndarray,
    codes: np.ndarray,
    t: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    vx: np.ndarray,
    vy: np.ndarray,
    lim: plausibility.Limits,
) -> tuple[np.ndarray, np.ndarray]:
    """One pass of ``check_observations`` as it was at ca3715f (its loop body, with
    ``_spikes`` and ``_deviation`` the numpy references above), as ``check_pass``'s
    ``(what, value)``: 1 off the path, 2 velocity off, 3 jump, 4 velocity step."""
    same = codes[order[1:]] == codes[order[:-1]]
    dt = np.abs(np.diff(t[order]))
    with np.errstate(invalid="ignore", over="ignore"):
        jump = np.hypot(np.diff(x[order]), np.diff(y[order]))
        bad_jump = jump > lim.speed_max_mps * dt + lim.jump_slack_m
        dv = np.hypot(np.diff(vx[order]), np.diff(vy[order]))
        bad_dv = dv > lim.accel_max_mps2 * dt + lim.velocity_slack_mps
    blamed_jump = _spikes_reference(bad_jump, same)
    blamed_dv = _spikes_reference(bad_dv, same) & ~blamed_jump
    ts = t[order]
    dev_p, off_p = _deviation_reference(
        ts,
        [x[order], y[order]],
        same,
        lim.accel_max_mps2,
        lim.position_slack_m,
        noise_factor=lim.noise_factor,
    )
    has_v = np.isfinite(vx[order]) & np.isfinite(vy[order])
    vel_same = same & has_v[1:] & has_v[:-1]
    dev_v, off_v = _deviation_reference(
        ts,
        [np.nan_to_num(vx[order]), np.nan_to_num(vy[order])],
        vel_same,
        lim.accel_max_mps2,
        lim.velocity_slack_mps,
        velocity=True,
        noise_factor=lim.noise_factor,
    )
    off_p &= ~blamed_jump & ~blamed_dv
    off_v &= has_v & ~blamed_jump & ~blamed_dv & ~off_p
    edge = np.zeros(order.size, bool)
    edge[0] = edge[-1] = True
    edge[1:] |= ~same
    edge[:-1] |= ~same
    off_v &= ~edge
    what = np.zeros(order.size, np.int8)
    value = np.zeros(order.size)
    what[off_p], value[off_p] = 1, dev_p[off_p]
    what[off_v], value[off_v] = 2, dev_v[off_v]
    pair_jump = np.concatenate([[0.0], np.where(same, jump, 0.0), [0.0]])
    pair_dv = np.concatenate([[0.0], np.where(same, np.nan_to_num(dv), 0.0), [0.0]])
    for kind, blamed, pair in ((3, blamed_jump, pair_jump), (4, blamed_dv, pair_dv)):
        pos = np.flatnonzero(blamed)
        what[pos], value[pos] = kind, np.maximum(pair[pos], pair[pos + 1])
    return what, value


def _central_velocity(t: np.ndarray, c: np.ndarray, same: np.ndarray) -> np.ndarray:
    """Per sorted sample, the chord of its neighbours within its track (0 where none)."""
    lo = np.arange(t.size)
    hi = lo.copy()
    lo[1:] -= same
    hi[:-1] += same
    span = t[hi] - t[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(span > 0, (c[hi] - c[lo]) / span, 0.0)


def _raw_samples(seed: int) -> tuple[np.ndarray, ...]:
    """Unsorted rows of ~120 tracks (``_sorted_samples``' paths) with reported velocities:
    velocity spikes and steps, missing velocities (one or both components), shuffled rows."""
    rng = np.random.default_rng(seed)
    t, (x, y), same = _sorted_samples(seed)
    codes = np.concatenate([[0], np.cumsum(~same)]).astype(np.int64)
    x = np.where(np.abs(x) > 1e7, 3e6, x)  # the pass sees no sample beyond position_max_m
    vx, vy = _central_velocity(t, x, same), _central_velocity(t, y, same)
    vx += rng.normal(0, rng.choice([0.0, 0.3]), x.size)
    bad = rng.random(x.size) < 0.03
    vx[bad] += rng.choice([-1, 1], bad.sum()) * rng.uniform(3, 60, bad.sum())
    vx[rng.random(x.size) < 0.02] = np.nan
    vy[rng.random(x.size) < 0.01] = np.nan
    vx, vy = np.clip(vx, -70, 70), np.clip(vy, -70, 70)  # within speed_max_mps, or NaN
    perm = rng.permutation(x.size)
    return codes[perm], t[perm], x[perm], y[perm], vx[perm], vy[perm]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("noise_factor", [0.0, 6.0])
def test_the_pass_kernel_matches_the_numpy_pass(seed: int, noise_factor: float) -> None:
    """Same blame and the same value named, sample for sample. (The one difference by
    design, ``sqrt(dx² + dy²)`` for ``hypot``, is at most a last bit of a jump's length: no
    comparison lands on it in these random cases.)"""
    from stylepredict.tracks._plausibility_kernels import check_pass

    codes, t, x, y, vx, vy = _raw_samples(seed)
    lim = plausibility.Limits(noise_factor=noise_factor)
    order = np.lexsort((t, codes))
    what_ref, value_ref = _pass_reference(order, codes, t, x, y, vx, vy, lim)
    what, value = check_pass(
        order,
        codes,
        t,
        x,
        y,
        vx,
        vy,
        lim.speed_max_mps,
        lim.jump_slack_m,
        lim.accel_max_mps2,
        lim.velocity_slack_mps,
        lim.position_slack_m,
        lim.noise_factor,
        MIN_NOISE_SAMPLES,
    )
    np.testing.assert_array_equal(what, what_ref)
    np.testing.assert_allclose(value, value_ref, rtol=1e-15, atol=0)
    # every kind of blame is reached, and most samples are left alone
    assert set(np.unique(what_ref)) == {0, 1, 2, 3, 4}
    assert (what_ref == 0).mean() > 0.6


def test_a_pass_blames_a_lone_position_spike_and_its_value() -> None:
    """A hand-built case: one track at 10 m/s along x, 10 Hz, sample 5 moved 40 m aside.
    The jumps around it are hypot(1, 40) and hypot(1, 40) m: it is blamed for a jump (a
    spike: both of its pairs are over 100 m/s × 0.1 s + 2 m = 12 m), and nothing else is."""
    from stylepredict.tracks._plausibility_kernels import JUMP, check_pass

    t = np.arange(12) * 0.1
    x, y = 10.0 * t, np.zeros(12)
    y[5] = 40.0
    vx, vy = np.full(12, 10.0), np.zeros(12)
    codes, order = np.zeros(12, np.int64), np.arange(12)
    what, value = check_pass(order, codes, t, x, y, vx, vy, 100.0, 2.0, 30.0, 2.0, 1.0, 6.0, 10)
    assert what.tolist() == [0] * 5 + [JUMP] + [0] * 6
    assert value[5] == pytest.approx(np.hypot(1.0, 40.0), rel=1e-12)


# -- cases a review found (2026-12-25) ----------------------------------------------------


def _frame(**cols: object) -> pl.DataFrame:
    return pl.DataFrame(cols, strict=False)


def test_raised_limits_let_huge_jumps_through_without_overflow() -> None:
    """With limits of 1e300 a jump of 2e200 m is within them: ``sqrt(dx² + dy²)`` would
    overflow to inf and blame it; the length is ``hypot``'s there."""
    lim = plausibility.Limits(position_max_m=1e300, speed_max_mps=1e300)
    df = _frame(agent_id=["a", "a"], t=[0.0, 1.0], x=[0.0, 2e200], y=[0.0, 0.0])
    assert plausibility.check_observations(df, limits=lim).dropped == 0
    # and the value named is the jump, not inf
    lim = plausibility.Limits(position_max_m=np.inf)
    df = _frame(agent_id=["a"] * 4, t=[0.0, 0.1, 0.2, 0.3], x=[0.0, 1.0, 1e200, 3.0], y=[0.0] * 4)
    assert "x,y = 1e+200 (jump" in plausibility.check_observations(df, limits=lim).warning


def test_an_absurd_velocity_beside_a_missing_component_is_still_a_step() -> None:
    """``hypot(inf, NaN)`` is inf: a velocity of ±1e308 next to a missing ``vy`` makes an
    infinite step, which is blamed (the numpy pass did the same)."""
    df = _frame(
        agent_id=["a"] * 4,
        t=[0.0, 0.1, 0.2, 0.3],
        x=[0.0, 1.0, 2.0, 3.0],
        y=[0.0] * 4,
        vx=[10.0, 1e308, -1e308, 10.0],
        vy=[0.0, None, None, 0.0],
    )
    out = plausibility.check_observations(df)
    assert out.dropped == 1 and "velocity step" in out.warning


def test_ids_with_a_nul_byte_stay_two_tracks() -> None:
    """Episode ``e\\x00a`` with agent ``b`` and episode ``e`` with agent ``a\\x00b`` are two
    tracks. (The check before 2026-12-25 keyed tracks by ``episode + "\\x00" + agent``, made
    them one zig-zag track and dropped all six samples.)"""
    df = _frame(
        episode_id=["e\x00a"] * 3 + ["e"] * 3,
        agent_id=["b"] * 3 + ["a\x00b"] * 3,
        t=[0.0, 0.1, 0.2, 0.05, 0.15, 0.25],
        x=[0.0, 1.0, 2.0, 500.0, 501.0, 502.0],
        y=[0.0] * 6,
    )
    assert plausibility.check_observations(df).dropped == 0
