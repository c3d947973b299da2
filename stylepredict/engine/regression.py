"""Centrality polynomials (SPEC §4): sliding-window Tikhonov fits as fixed linear filters.

The series ζ[t] becomes a polynomial of degree d on a window of T frames centred at each frame,

    β̃ = (MᵀM + α² I)⁻¹ Mᵀ ζ,       M the T×(d+1) Vandermonde matrix of the window's times,

and since M depends only on (T, d) the value and the first and second derivatives at the window
centre are correlations of ζ with fixed kernels. At the ends of a track the window is shortened
to what fits (asymmetric), and the degree drops to ``len − 1`` when the window has fewer than
d + 1 frames (one frame: derivative 0).

**Bases.** ``"raw"``: the window's frames numbered 1..T, the paper's raw time stamps, whose
Vandermonde matrix is badly conditioned (κ grows fast with T). ``"scaled"`` (default): time
centred and scaled to [−1, 1] on the window, which removes most of the ill-conditioning before
any regularisation. Derivatives are returned per second either way.

**α rule** (chosen once per T): ``"condition"`` — the smallest α on a grid (0 first) whose
regularised condition number ``κ(MᵀM + α²I) = (σ_max² + α²)/(σ_min² + α²)`` is at most the
target δ (default 100); ``"gcv"`` — generalised cross-validation over the given series; or a
fixed number. κ(M), κ for the scaled basis, κ(MᵀM + α²I) and α are returned as data for every
T used (the paper's Fig. 5).

**Causal mode** (``causal=True``): the window ends at the current frame (T − 1 frames before
it, none after; fewer at the start of a run) and the fit is evaluated at its last frame, so a
value never depends on later frames. The window's Vandermonde matrix is the centred one (the
scaled basis maps any window onto [−1, 1]), so the α rules pick the same α.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal

import numpy as np
import polars as pl

from stylepredict.errors import ConfigError

Basis = Literal["raw", "scaled"]
DEFAULT_WINDOW = 15  # [frames] 1.5 s at 10 Hz: long enough to span a lane change's onset
DEFAULT_DEGREE = 2  # the paper's quadratic
DEFAULT_TARGET_KAPPA = 100.0  # δ, the target regularised condition number
ALPHA_GRID = np.concatenate([[0.0], np.logspace(-6, 6, 121)])


def _times(n_left: int, n_right: int, basis: Basis) -> tuple[np.ndarray, float, float]:
    """Window times, the centre's time, and d(time)/d(frame)."""
    k = np.arange(-n_left, n_right + 1, dtype=np.float64)
    if basis == "raw":
        return k + n_left + 1.0, float(n_left + 1), 1.0
    # a one-frame window has no extent: any scale will do (only the value is used there)
    half = (n_left + n_right) / 2.0 if n_left + n_right > 0 else 1.0
    mid = (n_right - n_left) / 2.0
    return (k - mid) / half, -mid / half, 1.0 / half


def design_matrix(window: int, degree: int = DEFAULT_DEGREE, basis: Basis = "raw") -> np.ndarray:
    """The T×(d+1) Vandermonde matrix M of a full, centred window (columns 1, t, t², ...)."""
    _check(window, degree)
    h = (window - 1) // 2
    t, _, _ = _times(h, window - 1 - h, basis)
    return np.vander(t, degree + 1, increasing=True)


def _check(window: int, degree: int) -> None:
    if window < 1:
        raise ConfigError(f"window must be at least 1 frame, got {window}")
    if window % 2 == 0:
        raise ConfigError(f"window must be odd (centred on a frame), got {window}")
    if degree < 0:
        raise ConfigError(f"polynomial degree must be ≥ 0, got {degree}")


def regularised_condition(m: np.ndarray, alpha: float) -> float:
    """κ(MᵀM + α²I), the 2-norm condition number."""
    gram = m.T @ m + alpha**2 * np.eye(m.shape[1])
    return float(np.linalg.cond(gram))


def alpha_by_condition(
    window: int,
    degree: int = DEFAULT_DEGREE,
    basis: Basis = "scaled",
    target: float = DEFAULT_TARGET_KAPPA,
    grid: np.ndarray = ALPHA_GRID,
) -> float:
    """The smallest α on ``grid`` with κ(MᵀM + α²I) ≤ ``target``."""
    if target < 1:
        raise ConfigError(f"target condition number must be ≥ 1, got {target}")
    m = design_matrix(window, degree, basis)
    s = np.linalg.svd(m, compute_uv=False)
    smax2, smin2 = s.max() ** 2, s.min() ** 2 if len(s) == m.shape[1] else 0.0
    for alpha in np.sort(grid):
        if (smax2 + alpha**2) / (smin2 + alpha**2) <= target:
            return float(alpha)
    return float(np.max(grid))


def _hat_trace_and_residual(
    m: np.ndarray, alpha: float, windows: np.ndarray
) -> tuple[float, float]:
    gram = m.T @ m + alpha**2 * np.eye(m.shape[1])
    hat = m @ np.linalg.solve(gram, m.T)
    resid = windows - windows @ hat.T
    return float(np.trace(hat)), float(np.sum(resid**2))


def alpha_by_gcv(
    series: Sequence[np.ndarray],
    window: int,
    degree: int = DEFAULT_DEGREE,
    basis: Basis = "scaled",
    grid: np.ndarray = ALPHA_GRID,
    max_windows: int = 20000,
    seed: int = 0,
) -> float:
    """α minimising generalised cross-validation over every full window of ``series``.

    GCV(α) = n·Σ‖(I − H)ζ_w‖² / (n − W·tr H)² with H the window's hat matrix, W windows and
    n = W·T points (one block-diagonal system). At most ``max_windows`` windows are used,
    sampled with ``seed``.
    """
    m = design_matrix(window, degree, basis)
    blocks = [
        np.lib.stride_tricks.sliding_window_view(np.asarray(s, dtype=np.float64), window)
        for s in series
        if len(s) >= window
    ]
    if not blocks:
        return 0.0
    windows = np.concatenate(blocks)
    if len(windows) > max_windows:
        pick = np.random.default_rng(seed).choice(len(windows), max_windows, replace=False)
        windows = windows[pick]
    n = windows.size
    best, best_score = 0.0, np.inf
    for alpha in np.sort(grid):
        tr, rss = _hat_trace_and_residual(m, float(alpha), windows)
        denom = (n - len(windows) * tr) ** 2
        score = n * rss / denom if denom > 0 else np.inf
        # the first finite score always wins (inf - 1e-15·inf is NaN, which nothing beats)
        if not np.isfinite(best_score) or score < best_score - 1e-15 * abs(best_score):
            best, best_score = float(alpha), score
    return best


@lru_cache(maxsize=4096)
def _kernels(
    n_left: int, n_right: int, degree: int, alpha: float, basis: Basis
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value, first- and second-derivative kernels (per frame) for one window shape."""
    length = n_left + n_right + 1
    d = min(degree, length - 1)
    t, tc, dt_dframe = _times(n_left, n_right, basis)
    m = np.vander(t, d + 1, increasing=True)
    gram = m.T @ m + alpha**2 * np.eye(d + 1)
    proj = (
        np.linalg.solve(gram, m.T)
        if np.linalg.matrix_rank(gram) == d + 1
        else np.linalg.pinv(gram) @ m.T
    )
    powers = np.arange(d + 1)
    v0 = tc**powers
    v1 = np.where(powers >= 1, powers * tc ** np.maximum(powers - 1, 0), 0.0)
    v2 = np.where(powers >= 2, powers * (powers - 1) * tc ** np.maximum(powers - 2, 0), 0.0)
    h0 = v0 @ proj
    h1 = (v1 @ proj) * dt_dframe
    h2 = (v2 @ proj) * dt_dframe**2
    for h in (h0, h1, h2):
        h.setflags(write=False)
    return h0, h1, h2


@dataclass(frozen=True)
class PolynomialFilter:
    """A sliding-window Tikhonov polynomial fit as fixed linear filters.

    Attributes:
        window: T, odd, in frames.
        degree: d.
        alpha: α (Tikhonov).
        basis: ``"scaled"`` or ``"raw"`` (see the module docstring).
        rate: frame rate [Hz]; derivatives are returned per second.
        causal: one-sided windows ending at each frame (see the module docstring).
    """

    window: int = DEFAULT_WINDOW
    degree: int = DEFAULT_DEGREE
    alpha: float = 0.0
    basis: Basis = "scaled"
    rate: float = 10.0
    causal: bool = False

    def __post_init__(self) -> None:
        _check(self.window, self.degree)
        if not (self.alpha >= 0 and np.isfinite(self.alpha)):
            raise ConfigError(f"alpha must be a finite number ≥ 0, got {self.alpha}")
        if self.basis not in ("raw", "scaled"):
            raise ConfigError(f"basis must be 'raw' or 'scaled', got {self.basis!r}")
        if not self.rate > 0:
            raise ConfigError(f"rate must be positive, got {self.rate}")

    def kernels(self, n_left: int, n_right: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-second value/derivative kernels for a window with the given frames each side."""
        h0, h1, h2 = _kernels(n_left, n_right, self.degree, float(self.alpha), self.basis)
        return h0, h1 * self.rate, h2 * self.rate**2

    def apply(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fitted value, first and second derivative at every frame of one contiguous series."""
        z = np.asarray(values, dtype=np.float64)
        n = len(z)
        out = np.zeros((3, n))
        if n == 0:
            return out[0], out[1], out[2]
        if self.causal:
            return self._apply_causal(z, out)
        half = (self.window - 1) // 2
        if n >= self.window:
            hs = self.kernels(half, half)
            for m in range(3):
                out[m, half : n - half] = np.correlate(z, hs[m], mode="valid")
            edge = list(range(half)) + list(range(n - half, n))
        else:
            edge = list(range(n))
        for i in edge:
            nl = min(half, i)
            nr = min(half, n - 1 - i)
            hs = self.kernels(nl, nr)
            seg = z[i - nl : i + nr + 1]
            for m in range(3):
                out[m, i] = hs[m] @ seg
        return out[0], out[1], out[2]

    def causal_table(self) -> np.ndarray:
        """The one-sided kernels of windows of 1..T frames as a (3, T, T) table (see
        ``stylepredict.engine._causal_kernels.kernel_table``)."""
        return _causal_table(self)

    def _apply_causal(
        self, z: np.ndarray, out: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # the live engine's dot-product loop (engine._causal_kernels): bit-identical fits
        from stylepredict.engine._causal_kernels import causal_fit_series

        out[:] = causal_fit_series(np.ascontiguousarray(z), self.causal_table())
        return out[0], out[1], out[2]

    def apply_segments(
        self, values: np.ndarray, starts: np.ndarray, ends: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``apply`` on every ``values[starts[k]:ends[k]]`` (contiguous runs of one agent)."""
        out = np.zeros((3, len(values)))
        for s, e in zip(starts, ends, strict=True):
            v, d1, d2 = self.apply(values[s:e])
            out[0, s:e], out[1, s:e], out[2, s:e] = v, d1, d2
        return out[0], out[1], out[2]


@lru_cache(maxsize=256)
def _causal_table(filt: PolynomialFilter) -> np.ndarray:
    from stylepredict.engine._causal_kernels import kernel_table

    table = kernel_table([filt.kernels(m - 1, 0) for m in range(1, filt.window + 1)])
    table.setflags(write=False)
    return table


@dataclass(frozen=True)
class AlphaChoice:
    """How α was chosen for one window length, with the condition numbers (Fig. 5)."""

    window: int
    degree: int
    basis: Basis
    rule: str
    alpha: float
    kappa_raw: float  # κ(M), raw time stamps
    kappa_scaled: float  # κ(M), time centred and scaled to [−1, 1]
    kappa_reg: float  # κ(MᵀM + α²I) in the basis used
    alpha_raw: float  # α the same rule picks for the raw basis
    kappa_reg_raw: float  # κ(MᵀM + α_raw²I), raw basis
    extra: dict[str, float] = field(default_factory=dict)


def choose_alpha(
    window: int,
    degree: int = DEFAULT_DEGREE,
    basis: Basis = "scaled",
    rule: str | float = "condition",
    target: float = DEFAULT_TARGET_KAPPA,
    series: Sequence[np.ndarray] | None = None,
) -> AlphaChoice:
    """Pick α for one window length and report the condition numbers.

    Args:
        window: T [frames], odd.
        degree: d.
        basis: the basis the filter uses.
        rule: ``"condition"`` (target δ), ``"gcv"`` (needs ``series``) or a fixed α ≥ 0.
        target: δ for the condition rule.
        series: centrality series for GCV.

    Raises:
        ConfigError: unknown rule, GCV without series, bad window.
    """

    def pick(b: Basis) -> float:
        if isinstance(rule, int | float) and not isinstance(rule, bool):
            return float(rule)
        if rule == "condition":
            return alpha_by_condition(window, degree, b, target)
        if rule == "gcv":
            if series is None:
                raise ConfigError("the GCV rule needs the series to cross-validate on")
            return alpha_by_gcv(series, window, degree, b)
        raise ConfigError(f"unknown alpha rule {rule!r} (use 'condition', 'gcv' or a number)")

    alpha = pick(basis)
    alpha_raw = alpha if basis == "raw" else pick("raw")
    m_raw = design_matrix(window, degree, "raw")
    m_scaled = design_matrix(window, degree, "scaled")
    m_used = m_raw if basis == "raw" else m_scaled
    return AlphaChoice(
        window=window,
        degree=degree,
        basis=basis,
        rule=str(rule),
        alpha=alpha,
        kappa_raw=float(np.linalg.cond(m_raw)),
        kappa_scaled=float(np.linalg.cond(m_scaled)),
        kappa_reg=regularised_condition(m_used, alpha),
        alpha_raw=alpha_raw,
        kappa_reg_raw=regularised_condition(m_raw, alpha_raw),
    )


def condition_table(
    windows: Sequence[int],
    degree: int = DEFAULT_DEGREE,
    basis: Basis = "scaled",
    rule: str | float = "condition",
    target: float = DEFAULT_TARGET_KAPPA,
    series: Sequence[np.ndarray] | None = None,
) -> pl.DataFrame:
    """``choose_alpha`` for several window lengths, as a table (the data of the paper's Fig. 5)."""
    rows = [choose_alpha(t, degree, basis, rule, target, series).__dict__ for t in windows]
    for r in rows:
        r.pop("extra", None)
    return pl.DataFrame(rows)
