"""The paper's published numbers (SPEC §11), placed beside ours in every table."""

from __future__ import annotations

from stylepredict.engine.styles import STYLES

#: Table II, simulation TDE [s] by axis and value.
PAPER_TABLE_II: dict[str, dict[float, float]] = {
    "density": {5: 0.08, 13: 0.15, 20: 0.56, 25: 0.79},
    "noise": {1e-4: 0.001, 1e-3: 0.001, 1e-2: 0.013, 1e-1: 0.050},
    "lanes": {2: 0.10, 4: 0.27, 6: 0.53, 8: 0.98},
}
#: Table III, real-world TDE [s] per dataset, in OS/OT/SLC/W order.
PAPER_TABLE_III: dict[str, dict[str, float]] = {
    "argoverse": dict(zip(STYLES, (0.25, 0.67, 0.23, 0.26), strict=True)),
    "singapore": dict(zip(STYLES, (0.54, 0.88, 1.21, 1.28), strict=True)),
    "apolloscape": dict(zip(STYLES, (0.74, 0.44, 0.39, 0.23), strict=True)),
    "traf": dict(zip(STYLES, (0.81, 0.38, 0.19, 0.06), strict=True)),
}
#: Table IV, weighted accuracy [%] on Argoverse (no number for the majority baseline).
PAPER_TABLE_IV: dict[str, float] = {
    "dane": 65.50,
    "cheung": 62.50,
    "lr": 69.90,
    "rnn": 70.80,
    "svm": 75.00,
    "mlp": 89.90,
}
#: Table I as the paper states it: (global class, style, centrality, SLE, SIE, paper's claim).
PAPER_TABLE_I: tuple[tuple[str, str, str, str, str, str], ...] = (
    ("aggressive", "overspeeding", "degree", "abs ζ_d′", "abs ζ_d″", "high"),
    ("aggressive", "overtaking", "closeness", "abs ζ_c′", "abs ζ_c″", "high"),
    ("aggressive", "sudden_lane_change", "closeness", "abs ζ_c′", "abs ζ_c″", "high"),
    ("aggressive", "weaving", "closeness", "# sharp critical points", "ε-sharpness", "high"),
    ("conservative", "driving_slowly", "degree", "abs ζ_d′ ≈ 0", "abs ζ_d″ low", "≈ 0"),
    ("conservative", "no_lane_change", "closeness", "abs ζ_c′ ≈ 0", "abs ζ_c″ low", "≈ 0"),
)
#: The conservative rows read the same series as an aggressive style (its low end).
CONSERVATIVE_MIRROR = {"driving_slowly": "overspeeding", "no_lane_change": "sudden_lane_change"}
