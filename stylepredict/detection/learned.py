"""The learned lane-change detector: a small temporal model over per-frame relative kinematics.

Per frame, ``lane_change_features`` describes the agent's motion relative to its flow frame
(``stylepredict.detection.signals``) over a few seconds about the frame: the lateral
displacement over centred windows of ± 0.5–3 s and its asymmetry (which part of a move the frame
is in), the smoothed lateral speed at offsets of −2 s … +2 s, the heading relative to the flow,
the speed, the agent's degree in the flow graph (``FlowFrame.n_flow``, its number of
same-direction neighbours: the per-frame centrality) and the time to the track's start and end
(a move cut by the track looks different). The lateral features are turned to the side of the
frame's move (multiplied by the sign of its displacement over ± 1.5 s), so one model serves both
directions and the sign gives the event's direction.

A multilayer perceptron (``LearnedModel``: standardisation, ReLU hidden layers, a logistic output)
gives per frame the probability that a lane-boundary crossing lies within ± 0.4 s. Events are the
maxima of stretches where that probability is at least ``threshold`` (stretches closer than
``merge_gap_s`` are one), timed at the probability-weighted centre of the frames within
``PEAK_SHARE`` of the maximum; the turn veto and the minimum speed of the kinematic detector
(``stylepredict.detection.lane_change``) then apply, since the simulator it learns from has no
turns.

The weights are data, not code: a JSON file (``learned_lane_change.json`` in this package)
holding plain lists of numbers, read with ``json`` and checked for shape. They were trained by
``scripts/train_learned_detector.py`` on augmented simulator episodes
(``stylepredict.detection.devset``) only, never on real data. The detector is offline: its
features look ahead of the frame.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from stylepredict.detection.flow import span_bounds, window_mean
from stylepredict.detection.lane_change import (
    DEFAULT_MIN_SPEED,
    DEFAULT_SMOOTH_S,
    DEFAULT_SUDDEN_V_LAT,
    DEFAULT_V_ON,
    TurnVeto,
)
from stylepredict.detection.schema import LANE_CHANGE, SUDDEN_LANE_CHANGE
from stylepredict.detection.signals import Signals
from stylepredict.errors import ConfigError

WEIGHTS_FILE = "learned_lane_change.json"
DISPLACEMENT_HALF_S: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0)  # [s] centred windows
SPEED_OFFSETS_S: tuple[float, ...] = (-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0)  # [s]
SIGN_HALF_S = 1.5  # [s] half-window of the displacement whose sign orients the features
EDGE_CAP_S = 3.0  # [s] the time to the track's start / end is capped at this
POSITIVE_S = 0.4  # [s] frames this close to a crossing are the positive class
PEAK_SHARE = 0.8  # [-] frames within this share of a stretch's maximum time the event
DEFAULT_THRESHOLD = 0.5  # [-] probability that starts a stretch (overridden by the weights file)
DEFAULT_MERGE_GAP_S = 1.0  # [s] stretches closer than this are one event

FEATURE_NAMES: tuple[str, ...] = (
    *(f"disp_{h:g}s" for h in DISPLACEMENT_HALF_S),
    *(f"asym_{h:g}s" for h in DISPLACEMENT_HALF_S),
    *(f"v_lat_{o:+g}s" for o in SPEED_OFFSETS_S),
    "rel_heading",
    "speed",
    "log_degree",
    "since_start_s",
    "until_end_s",
)


def lane_change_features(
    signals: Signals, smooth_s: float = DEFAULT_SMOOTH_S
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame features of the learned detector (module docstring), rows as in ``signals``.

    Args:
        signals: the per-frame signals (centred, ``causal=False``).
        smooth_s: half-span of the lateral-speed smoothing [s].

    Returns:
        ``(features, sign)``: an ``(n, len(FEATURE_NAMES))`` float array and the ±1 side of each
        frame's move (+1: to the left of the flow).
    """
    f = signals.flow
    n = len(f.x)
    rs, re = f.run_start, f.run_end
    lat = signals.lateral
    v = np.nan_to_num(window_mean(signals.v_lat, rs, re, signals.frames_of(smooth_s), False))
    lo, hi = span_bounds(rs, re, signals.frames_of(SIGN_HALF_S), False)
    sign = np.where(lat[hi] - lat[lo] < 0, -1.0, 1.0)
    cols: list[np.ndarray] = []
    asym: list[np.ndarray] = []
    for h in DISPLACEMENT_HALF_S:
        lo, hi = span_bounds(rs, re, signals.frames_of(h), False)
        cols.append(sign * (lat[hi] - lat[lo]))
        asym.append(sign * ((lat[hi] - lat) - (lat - lat[lo])))
    cols += asym
    i = np.arange(n)
    for o in SPEED_OFFSETS_S:
        k = np.clip(i + np.rint(o / f.dt).astype(np.int64), rs, re - 1) if n else i
        cols.append(sign * v[k])
    t = signals.table["t"].to_numpy() if n else np.zeros(0)
    cols += [
        sign * np.nan_to_num(signals.rel_heading),
        np.nan_to_num(f.speed),
        np.log1p(f.n_flow.astype(np.float64)),
        np.minimum(EDGE_CAP_S, t - t[rs]) if n else t,
        np.minimum(EDGE_CAP_S, t[re - 1] - t) if n else t,
    ]
    return np.column_stack(cols) if n else np.zeros((0, len(FEATURE_NAMES))), sign


@dataclass(frozen=True)
class LearnedModel:
    """A standardised multilayer perceptron with ReLU hidden layers and a logistic output.

    Attributes:
        mean, scale: the feature standardisation (``(x − mean) / scale``).
        weights, biases: per layer, an (inputs, outputs) matrix and its bias vector.
        threshold: the probability that starts an event stretch.
        merge_gap_s: stretches closer than this are one event [s].
        trained_on: a description of the training data.
    """

    mean: np.ndarray
    scale: np.ndarray
    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    threshold: float = DEFAULT_THRESHOLD
    merge_gap_s: float = DEFAULT_MERGE_GAP_S
    trained_on: str = ""

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Per-row probability of a crossing within ± POSITIVE_S."""
        h = (np.asarray(x, dtype=np.float64) - self.mean) / self.scale
        for w, b in zip(self.weights[:-1], self.biases[:-1], strict=True):
            h = np.maximum(h @ w + b, 0.0)
        z = (h @ self.weights[-1] + self.biases[-1])[:, 0]
        return np.asarray(1.0 / (1.0 + np.exp(-np.clip(z, -50.0, 50.0))), dtype=np.float64)

    def to_json(self) -> dict[str, Any]:
        """The model as plain JSON data."""
        return {
            "features": list(FEATURE_NAMES),
            "mean": self.mean.tolist(),
            "scale": self.scale.tolist(),
            "weights": [w.tolist() for w in self.weights],
            "biases": [b.tolist() for b in self.biases],
            "threshold": self.threshold,
            "merge_gap_s": self.merge_gap_s,
            "trained_on": self.trained_on,
        }

    @classmethod
    def from_json(cls, data: Any, source: str = WEIGHTS_FILE) -> LearnedModel:
        """Build the model from JSON data, checking names and shapes.

        Raises:
            ConfigError: a missing field, other feature names or inconsistent shapes.
        """
        try:
            if list(data["features"]) != list(FEATURE_NAMES):
                raise ConfigError(f"{source}: the model's features are not {FEATURE_NAMES}")
            mean = np.asarray(data["mean"], dtype=np.float64)
            scale = np.asarray(data["scale"], dtype=np.float64)
            weights = tuple(np.asarray(w, dtype=np.float64) for w in data["weights"])
            biases = tuple(np.asarray(b, dtype=np.float64) for b in data["biases"])
            threshold = float(data["threshold"])
            merge_gap_s = float(data["merge_gap_s"])
            trained_on = str(data.get("trained_on", ""))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{source}: not a learned-detector model: {exc}") from exc
        width = len(FEATURE_NAMES)
        ok = mean.shape == (width,) and scale.shape == (width,) and bool(np.all(scale > 0))
        ok = ok and len(weights) == len(biases) >= 1
        for w, b in zip(weights, biases, strict=False):
            ok = ok and w.ndim == 2 and w.shape[0] == width and b.shape == (w.shape[1],)
            width = w.shape[1] if w.ndim == 2 else -1
        if not (ok and width == 1 and 0 < threshold < 1 and merge_gap_s >= 0):
            raise ConfigError(f"{source}: inconsistent learned-detector shapes or threshold")
        return cls(mean, scale, weights, biases, threshold, merge_gap_s, trained_on)


def load_model(path: str | Path | None = None) -> LearnedModel:
    """The shipped model (``learned_lane_change.json``), or the one at ``path``.

    Raises:
        ConfigError: the file cannot be read or is not a model.
    """
    try:
        if path is None:
            text = resources.files("stylepredict.detection").joinpath(WEIGHTS_FILE).read_text()
            source = WEIGHTS_FILE
        else:
            text = Path(path).read_text()
            source = str(path)
        data = json.loads(text)
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path or WEIGHTS_FILE}: cannot read the learned model: {exc}") from exc
    return LearnedModel.from_json(data, source)


def learned_events(
    signals: Signals,
    model: LearnedModel | None = None,
    detector: str = "learned",
    sudden_v_lat: float = DEFAULT_SUDDEN_V_LAT,
) -> list[dict[str, Any]]:
    """Lane changes (and the sudden ones among them) found by the learned model.

    Args:
        signals: the per-frame signals (centred).
        model: the model (default: the shipped one).
        detector: the name written in the ``detector`` column.
        sudden_v_lat: peak lateral speed of a sudden lane change [m/s].

    Returns:
        Row dicts of the events schema (see ``lane_change_events``).

    Raises:
        ConfigError: the shipped model cannot be read.
    """
    n = len(signals.flow.x)
    if n == 0:
        return []
    m = model or load_model()
    x, sign = lane_change_features(signals)
    prob = m.predict(x)
    f = signals.flow
    t = signals.table["t"].to_numpy()
    episodes, agents = f.episodes, f.agents
    v = np.nan_to_num(
        window_mean(
            signals.v_lat, f.run_start, f.run_end, signals.frames_of(DEFAULT_SMOOTH_S), False
        )
    )
    veto = TurnVeto(signals)
    idx = np.flatnonzero(prob >= m.threshold)
    stretches: list[list[int]] = []
    for i in idx:
        if (
            stretches
            and f.run_start[i] == f.run_start[stretches[-1][1]]
            and t[i] - t[stretches[-1][1]] <= m.merge_gap_s
            and sign[i] == sign[stretches[-1][1]]
        ):
            stretches[-1][1] = int(i)
        else:
            stretches.append([int(i), int(i)])
    out: list[dict[str, Any]] = []
    for a, b in stretches:
        p = prob[a : b + 1]
        top = np.flatnonzero(p >= PEAK_SHARE * p.max())
        w = p[top]
        t_event = float(np.sum(w * t[a + top]) / np.sum(w))
        k = a + int(top[np.argmax(w)])
        s = sign[k]
        # the move about the event: the frames around k moving to its side at v_on or more
        lo, hi = k, k
        while lo > f.run_start[k] and v[lo - 1] * s > DEFAULT_V_ON:
            lo -= 1
        while hi < f.run_end[k] - 1 and v[hi + 1] * s > DEFAULT_V_ON:
            hi += 1
        lo, hi = min(lo, a), max(hi, b)
        span_t = t[hi] - t[lo]
        along = np.hypot(f.x[hi] - f.x[lo], f.y[hi] - f.y[lo])
        if span_t <= 0 or along / span_t < DEFAULT_MIN_SPEED or veto.rejects(k):
            continue
        row = {
            "episode_id": episodes[k],
            "agent_id": agents[k],
            "t": t_event,
            "t_start": float(t[lo]),
            "t_end": float(t[hi]),
            "score": float(p.max()),
            "direction": "left" if s > 0 else "right",
            "detector": detector,
        }
        out.append({**row, "style": LANE_CHANGE})
        peak = float(np.max(v[lo : hi + 1] * s))
        if peak >= sudden_v_lat:
            out.append({**row, "style": SUDDEN_LANE_CHANGE, "score": peak})
    return out
