"""Paired TDE of two runs on the same maneuvers (``evaluation.tde.paired_tde_summary``), checked
against hand-made per-maneuver tables whose common set and differences are worked out here."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from stylepredict.evaluation.annotations import validate_annotations
from stylepredict.evaluation.tde import (
    REASON_FLAT,
    TDE_COLUMNS,
    paired_maneuvers,
    paired_tde_summary,
    tde_per_maneuver,
)

SLC, OT = "sudden_lane_change", "overtaking"


def _table(rows: list[tuple[str, str, str, int, float | None]]) -> pl.DataFrame:
    """A ``tde_per_maneuver`` table from (episode, agent, style, start, tde or None: unscored);
    every maneuver spans [start, start + 10]."""
    out = []
    for ep, agent, style, start, tde in rows:
        row = {name: None for name in TDE_COLUMNS}
        row.update(
            episode_id=ep,
            agent_id=agent,
            style=style,
            start_frame=start,
            end_frame=start + 10,
            tde_s=tde,
            scored=tde is not None,
            reason=None if tde is not None else REASON_FLAT,
        )
        out.append(row)
    return pl.DataFrame(out, schema=TDE_COLUMNS)


# Noise-free: m1–m3, m5 scored, m4 flat. Noisy: m2–m5 scored, m1 flat (e.g. noise broke a tie
# it had), m4 newly scored. Common set {m2, m3, m5}; noisy only {m4}; clean only {m1}.
CLEAN = [
    ("e0", "a", SLC, 10, 1.0),  # m1
    ("e0", "b", SLC, 20, 2.0),  # m2
    ("e1", "a", SLC, 30, 0.5),  # m3
    ("e1", "b", SLC, 40, None),  # m4
    ("e1", "a", OT, 50, 3.0),  # m5
]
NOISY = [
    ("e1", "a", OT, 50, 2.0),  # m5, listed first: pairing goes by the maneuver, not the row
    ("e0", "a", SLC, 10, None),  # m1
    ("e0", "b", SLC, 20, 2.5),  # m2
    ("e1", "a", SLC, 30, 1.5),  # m3
    ("e1", "b", SLC, 40, 9.0),  # m4
]


def test_paired_set_is_exactly_the_intersection_of_the_scored_sets() -> None:
    def scored(rows: list[tuple[str, str, str, int, float | None]]) -> set[tuple[str, ...]]:
        return {(ep, ag, st, str(s)) for ep, ag, st, s, tde in rows if tde is not None}

    pairs = paired_maneuvers(_table(CLEAN), _table(NOISY))
    got = {
        (r["episode_id"], r["agent_id"], r["style"], str(r["start_frame"]))
        for r in pairs.iter_rows(named=True)
    }
    assert got == scored(CLEAN) & scored(NOISY)
    assert pairs.height == len(got) == 3  # no duplicates either
    by_start = {
        r["start_frame"]: (r["tde_clean_s"], r["tde_s"]) for r in pairs.iter_rows(named=True)
    }
    assert by_start == {20: (2.0, 2.5), 30: (0.5, 1.5), 50: (3.0, 2.0)}


def test_paired_summary_matches_a_hand_computation() -> None:
    table = paired_tde_summary(_table(CLEAN), _table(NOISY), n_resamples=0)
    rows = {r["style"]: r for r in table.iter_rows(named=True)}
    assert list(rows) == ["overspeeding", "overtaking", SLC, "weaving", "overall"]
    slc = rows[SLC]  # m2 (2.0 → 2.5), m3 (0.5 → 1.5)
    assert (slc["n_paired"], slc["n_noisy_only"], slc["n_clean_only"]) == (2, 1, 1)
    assert slc["n_paired_episodes"] == 2
    assert slc["tde_paired_s"] == pytest.approx((2.5 + 1.5) / 2)
    assert slc["tde_paired_clean_s"] == pytest.approx((2.0 + 0.5) / 2)
    assert slc["delta_tde_s"] == pytest.approx(0.75)
    ot = rows[OT]  # m5 (3.0 → 2.0)
    assert (ot["n_paired"], ot["delta_tde_s"]) == (1, pytest.approx(-1.0))
    overall = rows["overall"]  # m2, m3, m5, pooled over maneuvers
    assert (overall["n_paired"], overall["n_noisy_only"], overall["n_clean_only"]) == (3, 1, 1)
    assert overall["tde_paired_s"] == pytest.approx((2.5 + 1.5 + 2.0) / 3)
    assert overall["tde_paired_clean_s"] == pytest.approx((2.0 + 0.5 + 3.0) / 3)
    assert overall["delta_tde_s"] == pytest.approx((0.5 + 1.0 - 1.0) / 3)
    empty = rows["weaving"]
    assert empty["n_paired"] == 0 and empty["delta_tde_s"] is None
    # two episodes: too few for an interval (and no resamples asked for anyway)
    assert overall["delta_tde_ci_low_s"] is None and overall["delta_tde_ci_high_s"] is None


def test_the_naive_difference_mixes_in_the_newly_scored_maneuver() -> None:
    """The confound: the noisy run's mean over all it scored moves by m4's 9 s, the paired
    difference does not see m4."""
    clean, noisy = _table(CLEAN), _table(NOISY)
    naive = (
        noisy.filter(pl.col("scored"))["tde_s"].mean()
        - clean.filter(pl.col("scored"))["tde_s"].mean()
    )
    paired = paired_tde_summary(clean, noisy, n_resamples=0).filter(pl.col("style") == "overall")
    assert naive == pytest.approx((2.0 + 2.5 + 1.5 + 9.0) / 4 - (1.0 + 2.0 + 0.5 + 3.0) / 4)
    assert paired["delta_tde_s"].item() == pytest.approx(1 / 6)


def test_paired_interval_resamples_episodes_not_maneuvers() -> None:
    """Four episodes of 50 maneuvers; noise adds 1 s to every maneuver of e3 only. Resampling
    episodes, the mean difference is k/4 with k ~ Binomial(4, 1/4) the draws of e3:
    P(k = 0) = 0.32 > 2.5 %, P(k ≥ 3) = 13/256 = 5.1 % > 2.5 % > P(k = 4), so the interval is
    [0, 3/4]. Resampling the 200 maneuvers instead would give about 0.25 ± 0.06."""
    clean_rows, noisy_rows = [], []
    for e in range(4):
        for m in range(50):
            clean_rows.append((f"e{e}", f"a{m}", SLC, 100, 1.0))
            noisy_rows.append((f"e{e}", f"a{m}", SLC, 100, 2.0 if e == 3 else 1.0))
    table = paired_tde_summary(_table(clean_rows), _table(noisy_rows), n_resamples=2000, seed=5)
    overall = table.filter(pl.col("style") == "overall").row(0, named=True)
    assert overall["delta_tde_s"] == pytest.approx(0.25)
    assert overall["n_paired_episodes"] == 4
    assert overall["delta_tde_ci_low_s"] == pytest.approx(0.0)
    assert overall["delta_tde_ci_high_s"] == pytest.approx(0.75)


def test_a_flat_noise_free_series_is_scored_only_with_noise() -> None:
    """End to end through ``tde_per_maneuver``: an agent with a flat series (a lone agent's
    centrality is 0) is unscored without noise and scored where the noise peaks."""
    n = 100
    frames = np.arange(n, dtype=np.int32)
    peak = np.zeros(n)
    peak[50] = 1.0
    rng = np.random.default_rng(0)

    def series(noise: float) -> pl.DataFrame:
        return pl.DataFrame(
            {
                "episode_id": ["e"] * (2 * n),
                "agent_id": ["peaked"] * n + ["lone"] * n,
                "frame": np.concatenate([frames, frames]),
                "sle_sudden_lane_change": np.concatenate(
                    [peak + noise * rng.random(n), np.zeros(n) + noise * rng.random(n)]
                ),
            }
        )

    ann = validate_annotations(
        pl.DataFrame(
            {
                "annotator": ["x", "x"],
                "episode_id": ["e", "e"],
                "agent_id": ["peaked", "lone"],
                "style": [SLC, SLC],
                "start_frame": [45, 45],
                "end_frame": [55, 55],
            }
        )
    )
    clean = tde_per_maneuver(series(0.0), ann, 10.0)
    noisy = tde_per_maneuver(series(1e-6), ann, 10.0)
    assert clean["scored"].to_list() == [False, True]  # sorted by agent: lone, peaked
    assert noisy["scored"].to_list() == [True, True]
    row = paired_tde_summary(clean, noisy, n_resamples=0).filter(pl.col("style") == SLC)
    assert (row["n_paired"].item(), row["n_noisy_only"].item()) == (1, 1)
    assert row["delta_tde_s"].item() == pytest.approx(0.0)  # the peak stays where it was


def test_paired_interval_weights_each_episode_by_its_paired_maneuvers() -> None:
    """e0 and e1 hold one maneuver each (no change), e2 eight (+1 s each): the pooled
    difference is 8/10. A resample drawing e2 once (probability 12/27, from 8/27 to 20/27 of
    the cumulative) pools 2 + 8 maneuvers: 0.8, where an unweighted mean of the episodes'
    differences would say 1/3. The 40 % and 60 % quantiles both fall there."""
    clean_rows = [("e0", "a", SLC, 100, 1.0), ("e1", "a", SLC, 100, 1.0)]
    noisy_rows = list(clean_rows)
    for m in range(8):
        clean_rows.append(("e2", f"a{m}", SLC, 100, 1.0))
        noisy_rows.append(("e2", f"a{m}", SLC, 100, 2.0))
    table = paired_tde_summary(
        _table(clean_rows), _table(noisy_rows), n_resamples=2000, level=0.2, seed=1
    )
    overall = table.filter(pl.col("style") == "overall").row(0, named=True)
    assert overall["delta_tde_s"] == pytest.approx(0.8)
    assert (overall["delta_tde_ci_low_s"], overall["delta_tde_ci_high_s"]) == pytest.approx(
        (0.8, 0.8)
    )
