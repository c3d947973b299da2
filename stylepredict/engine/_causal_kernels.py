"""numba kernels of the causal engine, shared by the batch causal mode and the live engine.

Both call the same dot-product loop (oldest frame first, no fast-math), so the batch
``PolynomialFilter(causal=True)`` and ``stylepredict.live`` give bit-identical fits. The live
step also runs the causal weaving detector of ``stylepredict.engine.causal`` one frame at a time for
every agent of a frame (per-agent state in flat arrays indexed by slot).
"""

from __future__ import annotations

import numpy as np

from stylepredict._numba import njit


def kernel_table(kernels: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> np.ndarray:
    """Stack the one-sided kernels of windows of 1..T frames into a (3, T, T) table, row
    ``m − 1`` holding the m-frame kernel in its first m entries (oldest frame first)."""
    window = len(kernels)
    table = np.zeros((3, window, window))
    for m, hs in enumerate(kernels, start=1):
        for q in range(3):
            table[q, m - 1, :m] = hs[q]
    return table


@njit(cache=True, nogil=True)
def _dot(h: np.ndarray, w: np.ndarray, m: int, w0: int) -> float:
    acc = 0.0
    for j in range(m):
        acc += h[j] * w[w0 + j]
    return acc


@njit(cache=True, nogil=True)
def causal_fit_series(z: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Value, first and second derivative (3, n) of the causal fits of one contiguous run."""
    n = z.shape[0]
    window = table.shape[1]
    out = np.zeros((3, n))
    for i in range(n):
        m = min(window, i + 1)
        for q in range(3):
            out[q, i] = _dot(table[q, m - 1], z, m, i - m + 1)
    return out


@njit(cache=True, nogil=True)
def live_step(
    slots: np.ndarray,
    closeness: np.ndarray,
    degree: np.ndarray,
    new_run: np.ndarray,
    zc: np.ndarray,
    zd: np.ndarray,
    run: np.ndarray,
    table: np.ndarray,
    fit_hist: np.ndarray,
    w_sign: np.ndarray,
    w_index: np.ndarray,
    w_d1: np.ndarray,
    w_emit: np.ndarray,
    eps: int,
    tol: float,
    fits: np.ndarray,
    weave: np.ndarray,
) -> None:
    """One frame for the agents in ``slots``: buffers, causal fits and weaving.

    Writes ``fits[k] = (ζ_c fit, ζ_c′, ζ_c″, ζ_d fit, ζ_d′, ζ_d″)`` and ``weave[k] = (SLE,
    SIE)`` of weaving. ``w_emit[s]`` holds the run indices of the agent's last kept points
    (a ring as long as the weaving window, −2⁶² when empty).
    """
    window = zc.shape[1]
    hist = fit_hist.shape[1]
    span = w_emit.shape[1]
    for k in range(slots.shape[0]):
        s = slots[k]
        if new_run[k]:
            run[s] = 0
            w_sign[s] = 0.0
            w_index[s] = -1
            w_d1[s] = 0.0
            for j in range(span):
                w_emit[s, j] = -(1 << 62)
        for j in range(window - 1):
            zc[s, j] = zc[s, j + 1]
            zd[s, j] = zd[s, j + 1]
        zc[s, window - 1] = closeness[k]
        zd[s, window - 1] = degree[k]
        i = run[s]
        run[s] = i + 1
        m = min(window, i + 1)
        w0 = window - m
        for q in range(3):
            fits[k, q] = _dot(table[q, m - 1], zc[s], m, w0)
            fits[k, 3 + q] = _dot(table[q, m - 1], zd[s], m, w0)
        # weaving (stylepredict.engine.causal, one frame at a time)
        cf = fits[k, 0]
        d1 = fits[k, 1]
        for j in range(hist - 1):
            fit_hist[s, j] = fit_hist[s, j + 1]
        fit_hist[s, hist - 1] = cf
        sie = 0.0
        sign = 1.0 if d1 > 0 else (-1.0 if d1 < 0 else 0.0)
        if sign != 0.0:
            if w_sign[s] != 0.0 and sign == -w_sign[s]:
                p = w_index[s]
                c = (i if abs(d1) < abs(w_d1[s]) else p) if p == i - 1 else (p + i) // 2
                c = max(c, i - hist + 1, 0)
                pc = hist - 1 - (i - c)
                lo = max(pc - eps, hist - 1 - i, 0)
                value = fit_hist[s, pc]
                best = 0.0
                for j in range(lo, pc + 1):
                    best = max(best, abs(fit_hist[s, j] - value))
                sharp = best / (1.0 + abs(value))
                if sharp > tol:
                    sie = sharp
                    w_emit[s, i % span] = i
            w_sign[s] = sign
            w_index[s] = i
            w_d1[s] = d1
        count = 0
        for j in range(span):
            if w_emit[s, j] > i - span:
                count += 1
        weave[k, 0] = float(count)
        weave[k, 1] = sie
