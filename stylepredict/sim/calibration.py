"""The paper's §VI-A calibration loop: random driver parameters → simulate → SLE/SIE → update.

The paper says only "start from random simulator parameters, simulate, measure SLE and SIE,
update the parameters, repeat until the measured likelihoods/intensities match the desired
class". **Decisions** taken here:

- *What is measured.* The Table I measures read off the engine's features
  (``stylepredict.engine.features.compute_features``), averaged over the agents driving with the
  calibrated parameters: SLE_max and SIE_max of overspeeding (degree centrality) and of sudden
  lane change (closeness centrality) — ``CALIBRATION_STATS``.
- *The target.* The same measures in the same scenario and seeds with the paper's parameters of
  the target class in those slots; the paper's parameters of the *other* class give the scale
  (how far apart the two classes are on each measure).
- *The loss.* Mean over the measures of |m − m_target| / scale, scale = max(|m_other −
  m_target|, 10 % of |m_target|, 1e-9): 0 is the target class, 1 is as far as the other class.
  Converged when the loss ≤ ``tolerance`` (default 0.25).
- *The update.* A (1+1) evolution strategy in the unit box of the parameter bounds
  (``PARAMETER_BOUNDS``), Gaussian steps of size σ with the 1/5 success rule (×1.5 on success,
  ×0.9 on failure), the candidate kept only if it lowers the loss. Every evaluation uses the
  same seeds (common random numbers) so that differences come from the parameters, not the
  traffic draw. Derivative-free because the measures are piecewise-constant in the
  parameters (discrete lane-change decisions).
- The background traffic (the other slots) keeps the paper's parameters of the other class.

Every iteration (the random start is iteration 0) is a row of the returned table; flows log it
to MLflow.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import polars as pl

from stylepredict.sim.drivers import DRIVER_CLASSES, DriverParams, Vehicle
from stylepredict.sim.recorder import ScenarioConfig, SimulationError, simulate_episode

CALIBRATION_STATS: tuple[str, ...] = (
    "sle_max_overspeeding",
    "sie_max_overspeeding",
    "sle_max_sudden_lane_change",
    "sie_max_sudden_lane_change",
)

#: Search box per parameter (paper units); spans both classes of the paper's table with room.
PARAMETER_BOUNDS: dict[str, tuple[float, float]] = {
    "time_gap": (0.8, 2.0),  # [s]
    "min_distance": (1.0, 8.0),  # [m]
    "max_acceleration": (1.0, 8.0),  # [m/s²]
    "comfort_deceleration": (3.0, 10.0),  # [m/s²]
    "politeness": (0.0, 1.0),  # [-]
    "min_acc_gain": (1e-3, 0.5),  # [m/s²]
    "safe_deceleration": (2.0, 10.0),  # [m/s²]
    "desired_speed": (18.0, 40.0),  # [m/s] capped at MAX_SPEED / (1 + spread)
}

SCALE_FLOOR_REL = 0.10  # [-] scale ≥ 10 % of the target value
SCALE_FLOOR_ABS = 1e-9


@dataclass
class CalibrationResult:
    """What the loop found.

    Attributes:
        target_class: the class calibrated towards.
        iterations: one row per iteration (see ``calibrate``).
        best_params: the parameters with the lowest loss.
        best_loss: their loss.
        converged: whether the loss reached the tolerance.
        target_stats: the measures with the target class's paper parameters.
        other_stats: the measures with the other class's paper parameters.
    """

    target_class: str
    iterations: pl.DataFrame
    best_params: DriverParams
    best_loss: float
    converged: bool
    target_stats: dict[str, float]
    other_stats: dict[str, float]


def measure(
    config: ScenarioConfig, seeds: list[int], calibrated_class: str, params: DriverParams
) -> dict[str, float]:
    """Mean SLE/SIE measures of the agents of ``calibrated_class`` driving with ``params``.

    Args:
        config: the scenario (its ``aggressive_share`` sets how many slots are calibrated).
        seeds: the episodes' seeds.
        calibrated_class: the slots whose parameters are replaced.
        params: the parameters.

    Returns:
        ``CALIBRATION_STATS`` → mean over those agents and episodes.

    Raises:
        SimulationError: no agent of that class in the scenario.
    """
    from stylepredict.engine.features import compute_features

    overrides = dict(config.driver_params or {})
    overrides[calibrated_class] = params
    scenario = replace(config, driver_params=overrides)
    parts = []
    for seed in seeds:
        ep = simulate_episode(scenario, seed)
        feats = compute_features(ep.tracks.drop("heading"))
        mine = ep.labels.filter(pl.col("behavior") == calibrated_class).select("agent_id")
        parts.append(feats.join(mine, on="agent_id", how="inner"))
    table = pl.concat(parts)
    if table.height == 0:
        raise SimulationError(
            f"no {calibrated_class} agent in the calibration scenario "
            f"(aggressive_share={config.aggressive_share})"
        )
    return {s: float(table[s].mean()) for s in CALIBRATION_STATS}  # type: ignore[arg-type]


def calibration_loss(
    stats: dict[str, float], target: dict[str, float], other: dict[str, float]
) -> float:
    """Mean scaled distance to the target measures (0 = target class, 1 ≈ the other class)."""
    terms = []
    for s in CALIBRATION_STATS:
        scale = max(abs(other[s] - target[s]), SCALE_FLOOR_REL * abs(target[s]), SCALE_FLOOR_ABS)
        terms.append(abs(stats[s] - target[s]) / scale)
    return float(np.mean(terms))


def _bounds(template: DriverParams) -> tuple[list[str], np.ndarray, np.ndarray]:
    names = list(PARAMETER_BOUNDS)
    lo = np.array([PARAMETER_BOUNDS[n][0] for n in names])
    hi = np.array([PARAMETER_BOUNDS[n][1] for n in names])
    k = names.index("desired_speed")
    cap = Vehicle.MAX_SPEED / (1.0 + template.desired_speed_spread)
    while cap * (1.0 + template.desired_speed_spread) > Vehicle.MAX_SPEED:  # rounding
        cap = float(np.nextafter(cap, 0.0))
    hi[k] = min(hi[k], cap)
    return names, lo, hi


def _params(template: DriverParams, names: list[str], values: np.ndarray) -> DriverParams:
    return replace(template, **{n: float(v) for n, v in zip(names, values, strict=True)})


def calibrate(
    target_class: str,
    config: ScenarioConfig | None = None,
    *,
    episodes: int = 2,
    iterations: int = 30,
    tolerance: float = 0.25,
    seed: int = 0,
    sigma0: float = 0.2,
    start: DriverParams | None = None,
) -> CalibrationResult:
    """Calibrate one slot's driver parameters until its SLE/SIE match ``target_class``.

    Args:
        target_class: ``"aggressive"`` or ``"conservative"``.
        config: the scenario (default: 10 vehicles, 3 lanes, 20 s, 40 % calibrated slots).
            The calibrated slots are the ``target_class`` slots.
        episodes: episodes per evaluation (seeds ``seed .. seed + episodes − 1``).
        iterations: proposals after the random start.
        tolerance: loss that counts as matching the class.
        seed: seeds the random start, the proposals and the episodes.
        sigma0: initial step in the unit box.
        start: a given start instead of a random one (tests use the paper's parameters).

    Returns:
        A ``CalibrationResult``; ``iterations`` has ``iteration, accepted, loss, best_loss,
        sigma``, ``param_<name>`` for each calibrated parameter and ``stat_<name>`` for each
        measure. The loop stops early once converged.

    Raises:
        SimulationError: unknown class or bad options.
    """
    if target_class not in DRIVER_CLASSES:
        raise SimulationError(
            f"unknown target class {target_class!r} (expected {sorted(DRIVER_CLASSES)})"
        )
    if episodes < 1 or iterations < 0 or not tolerance > 0 or not sigma0 > 0:
        raise SimulationError("episodes >= 1, iterations >= 0, tolerance > 0, sigma0 > 0 needed")
    other_class = "conservative" if target_class == "aggressive" else "aggressive"
    share = 0.4 if target_class == "aggressive" else 0.6
    config = (
        config or ScenarioConfig(vehicles=10, lanes=3, duration=20.0, aggressive_share=share)
    ).validate()
    seeds = [seed + k for k in range(episodes)]
    template = DRIVER_CLASSES[target_class].default_params()
    target = measure(config, seeds, target_class, template)
    other = measure(config, seeds, target_class, DRIVER_CLASSES[other_class].default_params())
    names, lo, hi = _bounds(template)
    rng = np.random.default_rng(seed)
    if start is None:
        u = rng.uniform(0.0, 1.0, size=len(names))
    else:
        u = np.clip((np.array([getattr(start, n) for n in names]) - lo) / (hi - lo), 0.0, 1.0)
    sigma = sigma0

    rows: list[dict[str, Any]] = []

    def evaluate(u_vec: np.ndarray) -> tuple[DriverParams, dict[str, float], float]:
        p = _params(template, names, lo + u_vec * (hi - lo))
        st = measure(config, seeds, target_class, p)
        return p, st, calibration_loss(st, target, other)

    def record(it: int, accepted: bool, p: DriverParams, st: dict[str, float], loss: float) -> None:
        row: dict[str, Any] = {
            "iteration": it,
            "accepted": accepted,
            "loss": loss,
            "best_loss": best_loss,
            "sigma": sigma,
        }
        row.update({f"param_{n}": float(getattr(p, n)) for n in names})
        row.update({f"stat_{s}": st[s] for s in CALIBRATION_STATS})
        rows.append(row)

    best_p, best_stats, best_loss = evaluate(u)
    record(0, True, best_p, best_stats, best_loss)
    for it in range(1, iterations + 1):
        if best_loss <= tolerance:
            break
        cand_u = np.clip(u + sigma * rng.standard_normal(len(names)), 0.0, 1.0)
        p, st, loss = evaluate(cand_u)
        accepted = loss < best_loss
        if accepted:
            u, best_p, best_stats, best_loss = cand_u, p, st, loss
            sigma *= 1.5
        else:
            sigma *= 0.9
        record(it, accepted, p, st, loss)
    return CalibrationResult(
        target_class=target_class,
        iterations=pl.DataFrame(rows),
        best_params=best_p,
        best_loss=best_loss,
        converged=best_loss <= tolerance,
        target_stats=target,
        other_stats=other,
    )
