"""Tikhonov polynomial filters, α rules and condition numbers (SPEC §4).

References are built here from the definitions in ``stylepredict.engine.regression``'s docstring:
the window's own Vandermonde matrix (raw: frames numbered 1..L; scaled: the window's frames
mapped onto [−1, 1]) and a direct solve of (MᵀM + α²I)β = Mᵀζ per window.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stylepredict.engine.regression import (
    ALPHA_GRID,
    PolynomialFilter,
    alpha_by_condition,
    alpha_by_gcv,
    choose_alpha,
    condition_table,
    design_matrix,
)
from stylepredict.errors import ConfigError

FAST = settings(max_examples=80, deadline=None)
coef = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)


def _window_times(i: int, n: int, window: int, basis: str) -> tuple[np.ndarray, float, float]:
    """The local times of the (possibly shortened) window at frame i, its centre, dt/dframe."""
    half = (window - 1) // 2
    lo, hi = max(0, i - half), min(n - 1, i + half)
    frames = np.arange(lo, hi + 1, dtype=np.float64)
    if basis == "raw":
        return frames - lo + 1.0, float(i - lo + 1), 1.0
    if hi == lo:
        return np.zeros(1), 0.0, 1.0
    scale = 2.0 / (hi - lo)
    return (frames - lo) * scale - 1.0, (i - lo) * scale - 1.0, scale


def direct_fit(
    z: np.ndarray, window: int, degree: int, alpha: float, basis: str, rate: float
) -> np.ndarray:
    """Value, first and second derivative (per second) at every frame by a direct solve."""
    n = len(z)
    half = (window - 1) // 2
    out = np.zeros((3, n))
    for i in range(n):
        lo, hi = max(0, i - half), min(n - 1, i + half)
        t, tc, scale = _window_times(i, n, window, basis)
        d = min(degree, len(t) - 1)
        m = np.vander(t, d + 1, increasing=True)
        beta = np.linalg.solve(m.T @ m + alpha**2 * np.eye(d + 1), m.T @ z[lo : hi + 1])
        p = np.polynomial.Polynomial(beta)
        out[0, i] = p(tc)
        out[1, i] = p.deriv(1)(tc) * scale * rate if d >= 1 else 0.0
        out[2, i] = p.deriv(2)(tc) * (scale * rate) ** 2 if d >= 2 else 0.0
    return out


@FAST
@given(
    c=st.tuples(coef, coef, coef, coef),
    degree=st.integers(1, 3),
    half=st.integers(2, 10),
    n=st.integers(1, 40),
    rate=st.floats(1.0, 50.0),
    basis=st.sampled_from(["raw", "scaled"]),
)
def test_alpha_zero_reproduces_polynomials_exactly(
    c: tuple[float, ...], degree: int, half: int, n: int, rate: float, basis: str
) -> None:
    """Any polynomial of degree ≤ d comes back with its exact value and derivatives.

    Interior frames use the full window; frames near the ends the shortened one. Every
    shortened window keeps at least d + 1 frames when T ≥ 2d + 1 and the track has ≥ d + 1.
    """
    window = max(2 * half + 1, 2 * degree + 1)
    n = max(n, degree + 1)
    coeffs = np.array(c[: degree + 1])
    p = np.polynomial.Polynomial(coeffs)
    s = np.arange(n) / rate  # seconds
    filt = PolynomialFilter(window=window, degree=degree, alpha=0.0, basis=basis, rate=rate)
    value, d1, d2 = filt.apply(p(s))
    scale = 1.0 + np.abs(coeffs).sum() * max(1.0, s.max(initial=0.0)) ** degree
    np.testing.assert_allclose(value, p(s), rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(d1, p.deriv(1)(s), rtol=0, atol=1e-7 * scale * rate)
    np.testing.assert_allclose(d2, p.deriv(2)(s), rtol=0, atol=1e-6 * scale * rate**2)


@FAST
@given(
    a=coef,
    b=coef,
    cq=coef,
    n=st.integers(1, 30),
    rate=st.floats(1.0, 30.0),
    basis=st.sampled_from(["raw", "scaled"]),
)
def test_window_three_quadratic_interior_and_linear_ends(
    a: float, b: float, cq: float, n: int, rate: float, basis: str
) -> None:
    """T = 3: exact for a quadratic at interior frames; the 2-frame ends fit a line exactly."""
    s = np.arange(n) / rate
    filt = PolynomialFilter(window=3, degree=2, alpha=0.0, basis=basis, rate=rate)
    v, d1, d2 = filt.apply(a + b * s + cq * s**2)
    tol = 1e-8 * (1 + abs(a) + abs(b) + abs(cq)) * (1 + rate**2)
    if n >= 3:
        inner = slice(1, n - 1)
        np.testing.assert_allclose(v[inner], (a + b * s + cq * s**2)[inner], atol=tol, rtol=0)
        np.testing.assert_allclose(d1[inner], (b + 2 * cq * s)[inner], atol=tol, rtol=0)
        np.testing.assert_allclose(d2[inner], 2 * cq, atol=tol, rtol=0)
    lv, l1, l2 = filt.apply(a + b * s)
    np.testing.assert_allclose(lv, a + b * s, atol=tol, rtol=0)
    np.testing.assert_allclose(l1, b if n > 1 else 0.0, atol=tol, rtol=0)
    np.testing.assert_allclose(l2, 0.0, atol=tol, rtol=0)


@FAST
@given(
    seed=st.integers(0, 2**32 - 1),
    half=st.integers(1, 8),
    degree=st.integers(0, 3),
    n=st.integers(1, 30),
    alpha=st.floats(1e-4, 1e3),
    rate=st.floats(1.0, 30.0),
    basis=st.sampled_from(["raw", "scaled"]),
)
def test_filter_equals_direct_regularised_solve(
    seed: int, half: int, degree: int, n: int, alpha: float, rate: float, basis: str
) -> None:
    window = 2 * half + 1
    z = np.random.default_rng(seed).normal(size=n)
    filt = PolynomialFilter(window=window, degree=degree, alpha=alpha, basis=basis, rate=rate)
    got = np.stack(filt.apply(z))
    want = direct_fit(z, window, degree, alpha, basis, rate)
    size = 1 + np.abs(z).max()
    for k, unit in enumerate((1.0, rate, rate**2)):
        np.testing.assert_allclose(got[k], want[k], rtol=1e-7, atol=1e-9 * unit * size)


def test_filter_equals_augmented_lstsq() -> None:
    """Tikhonov as ordinary least squares on [M; αI] β ≈ [ζ; 0] (an independent solver)."""
    rng = np.random.default_rng(3)
    window, degree, alpha, rate = 11, 2, 0.7, 10.0
    z = rng.normal(size=11)
    filt = PolynomialFilter(window=window, degree=degree, alpha=alpha, basis="scaled", rate=rate)
    value, d1, d2 = filt.apply(z)
    t = np.linspace(-1.0, 1.0, window)
    m = np.vander(t, degree + 1, increasing=True)
    aug = np.vstack([m, alpha * np.eye(degree + 1)])
    beta = np.linalg.lstsq(aug, np.concatenate([z, np.zeros(degree + 1)]), rcond=None)[0]
    centre = window // 2  # time 0 of the scaled window
    half = (window - 1) / 2
    assert value[centre] == pytest.approx(beta[0], abs=1e-12)
    assert d1[centre] == pytest.approx(beta[1] / half * rate, abs=1e-10)
    assert d2[centre] == pytest.approx(2 * beta[2] / half**2 * rate**2, abs=1e-9)


def test_apply_segments_is_apply_per_segment() -> None:
    z = np.random.default_rng(0).normal(size=40)
    filt = PolynomialFilter(window=7, alpha=0.1)
    starts, ends = np.array([0, 13, 14]), np.array([13, 14, 40])
    got = np.stack(filt.apply_segments(z, starts, ends))
    for s, e in zip(starts, ends, strict=True):
        np.testing.assert_array_equal(got[:, s:e], np.stack(filt.apply(z[s:e])))


def _design(window: int, degree: int, basis: str) -> np.ndarray:
    t = np.arange(1, window + 1, dtype=float) if basis == "raw" else np.linspace(-1, 1, window)
    return np.vander(t, degree + 1, increasing=True)


@pytest.mark.parametrize("basis", ["raw", "scaled"])
@pytest.mark.parametrize("window", [3, 5, 9, 15, 31, 61])
@pytest.mark.parametrize("degree", [1, 2, 3])
def test_kappas_equal_numpy_cond(basis: str, window: int, degree: int) -> None:
    m = _design(window, degree, basis)
    np.testing.assert_allclose(design_matrix(window, degree, basis), m, rtol=0, atol=1e-15)
    choice = choose_alpha(window, degree, basis=basis, rule=0.3)
    assert choice.alpha == 0.3
    assert choice.kappa_raw == pytest.approx(np.linalg.cond(_design(window, degree, "raw")))
    assert choice.kappa_scaled == pytest.approx(np.linalg.cond(_design(window, degree, "scaled")))
    gram = m.T @ m + 0.3**2 * np.eye(degree + 1)
    assert choice.kappa_reg == pytest.approx(np.linalg.cond(gram), rel=1e-9)
    raw = _design(window, degree, "raw")
    gram_raw = raw.T @ raw + choice.alpha_raw**2 * np.eye(degree + 1)
    assert choice.kappa_reg_raw == pytest.approx(np.linalg.cond(gram_raw), rel=1e-9)


@pytest.mark.parametrize("basis", ["raw", "scaled"])
@pytest.mark.parametrize("target", [2.0, 10.0, 100.0, 1e4])
@pytest.mark.parametrize("window", [5, 15, 41])
def test_condition_rule_picks_smallest_grid_alpha_meeting_target(
    basis: str, target: float, window: int
) -> None:
    m = _design(window, 2, basis)
    conds = np.array([np.linalg.cond(m.T @ m + a**2 * np.eye(3)) for a in np.sort(ALPHA_GRID)])
    ok = np.flatnonzero(conds <= target * (1 + 1e-9))
    want = float(np.sort(ALPHA_GRID)[ok[0]])
    got = alpha_by_condition(window, 2, basis, target)
    assert got == want
    choice = choose_alpha(window, 2, basis=basis, rule="condition", target=target)
    assert choice.alpha == want
    assert choice.kappa_reg <= target * (1 + 1e-9)


def test_condition_table_rows_match_choose_alpha() -> None:
    windows = [5, 9, 15]
    table = condition_table(windows, rule="condition", target=50.0)
    assert table["window"].to_list() == windows
    for row in table.iter_rows(named=True):
        m = _design(row["window"], 2, "scaled")
        assert row["kappa_scaled"] == pytest.approx(np.linalg.cond(m))
        assert row["kappa_raw"] == pytest.approx(np.linalg.cond(_design(row["window"], 2, "raw")))
        gram = m.T @ m + row["alpha"] ** 2 * np.eye(3)
        assert row["kappa_reg"] == pytest.approx(np.linalg.cond(gram), rel=1e-9)


def _gcv(series: list[np.ndarray], window: int, alpha: float) -> float:
    """GCV(α) = n·RSS / (n − W·tr H)², computed window by window."""
    m = _design(window, 2, "scaled")
    hat = m @ np.linalg.inv(m.T @ m + alpha**2 * np.eye(3)) @ m.T
    rss, n, w = 0.0, 0, 0
    for s in series:
        for k in range(len(s) - window + 1):
            seg = s[k : k + window]
            rss += float(np.sum((seg - hat @ seg) ** 2))
            n += window
            w += 1
    return n * rss / (n - w * np.trace(hat)) ** 2


def test_gcv_picks_the_minimiser_of_the_formula() -> None:
    rng = np.random.default_rng(7)
    t = np.linspace(0, 6, 80)
    series = [np.sin(t) + rng.normal(0, 0.3, t.size), np.cos(2 * t) + rng.normal(0, 0.3, t.size)]
    grid = np.concatenate([[0.0], np.logspace(-3, 3, 25)])
    got = alpha_by_gcv(series, 9, 2, "scaled", grid=grid)
    scores = np.array([_gcv(series, 9, a) for a in grid])
    assert got == grid[int(np.argmin(scores))]
    assert got > 0  # noisy data: regularisation helps
    via_choice = choose_alpha(9, 2, "scaled", rule="gcv", series=series)
    grid_scores = {a: _gcv(series, 9, a) for a in (via_choice.alpha,)}
    all_scores = [_gcv(series, 9, a) for a in ALPHA_GRID[::5]]
    assert grid_scores[via_choice.alpha] <= min(all_scores) * (1 + 1e-9)


def test_bad_parameters_raise_config_error() -> None:
    for kwargs in ({"window": 4}, {"window": 0}, {"degree": -1}, {"alpha": -1.0}, {"rate": 0.0}):
        with pytest.raises(ConfigError):
            PolynomialFilter(**kwargs)  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        choose_alpha(9, rule="gcv")
    with pytest.raises(ConfigError):
        choose_alpha(9, rule="nonsense")
