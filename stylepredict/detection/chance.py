"""Exact chance references for timing a detection inside a window: a random frame, the centre.

One place for the two references that both event scoring (``stylepredict.detection.scoring``)
and the time deviation error (``stylepredict.evaluation.tde``) put beside a detector's error.
Both are exact, not draws: a frame drawn uniformly from the window's frames is scored by the
mean of ``|frame − ref|`` over those frames and by the fraction of them within the tolerance;
the window's centre is the midpoint of its first and last frame.

The frames may be frame numbers (then ``rate`` [Hz] turns them into seconds) or times in
seconds (``rate = 1``).
"""

from __future__ import annotations

import numpy as np

DEFAULT_TOLERANCE_S = 1.0  # [s] the "within" tolerance of the random-frame reference
_EPS = 1e-9  # [s] a frame exactly at the tolerance counts as within it


def random_frame_expectation(
    frames: np.ndarray, ref: float, rate: float = 1.0, tol_s: float = DEFAULT_TOLERANCE_S
) -> tuple[float, float]:
    """Exact E|U − ref| / f and P(|U − ref| / f ≤ tol_s) for U uniform over ``frames``.

    Args:
        frames: the window's frames (frame numbers, or seconds with ``rate = 1``); not empty.
        ref: the reference, in the same unit as ``frames``.
        rate: frames per second [Hz].
        tol_s: the tolerance [s].

    Returns:
        (expected absolute error [s], probability within ``tol_s``).

    Raises:
        ValueError: an empty window or a non-positive rate.
    """
    f = np.asarray(frames, dtype=np.float64)
    if f.size == 0:
        raise ValueError("random-frame expectation of an empty window")
    if not rate > 0:
        raise ValueError(f"frame rate must be positive, got {rate}")
    d = np.abs(f - ref) / rate
    return float(d.mean()), float((d <= tol_s + _EPS).mean())


def window_centre_error(frames: np.ndarray, ref: float, rate: float = 1.0) -> float:
    """|centre − ref| / f, the centre being the midpoint of the window's first and last frame.

    Args:
        frames: the window's frames, sorted (frame numbers, or seconds with ``rate = 1``).
        ref: the reference, in the same unit as ``frames``.
        rate: frames per second [Hz].

    Returns:
        The centre's absolute error [s].

    Raises:
        ValueError: an empty window or a non-positive rate.
    """
    f = np.asarray(frames, dtype=np.float64)
    if f.size == 0:
        raise ValueError("window-centre error of an empty window")
    if not rate > 0:
        raise ValueError(f"frame rate must be positive, got {rate}")
    return float(abs(0.5 * (f.min() + f.max()) - ref) / rate)
