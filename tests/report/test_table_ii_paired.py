"""Table II's noise rows compared with the noise-free run on the maneuvers both scored, on a
hand-built study whose every number is worked out here."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import polars as pl
import pytest

from stylepredict.pipeline.sim_study import SimData
from stylepredict.report.builders import TABLE_II_PAIRED, table_ii
from stylepredict.report.presets import Preset

SLC = "sudden_lane_change"
CELL = (20, 4)
RATE = 10.0  # [Hz]
N_FRAMES = 100
# per episode: (noise-free peak of "peaked", its noisy peak); "lone" is flat (0) noise-free
# and peaks at frame 70 with noise. Both annotated [45, 55]: reference E[T] = frame 50.
PEAKS = {"e0": (50, 60), "e1": (50, 60), "e2": (50, 65)}
LONE_NOISY_PEAK = 70


def _styles(noisy: bool) -> pl.DataFrame:
    parts = []
    for ep, (clean_peak, noisy_peak) in PEAKS.items():
        for agent in ("peaked", "lone"):
            sle = np.zeros(N_FRAMES)
            if agent == "peaked":
                sle[noisy_peak if noisy else clean_peak] = 1.0
            elif noisy:
                sle[LONE_NOISY_PEAK] = 1.0
            parts.append(
                pl.DataFrame(
                    {
                        "episode_id": [ep] * N_FRAMES,
                        "agent_id": [agent] * N_FRAMES,
                        "frame": np.arange(N_FRAMES, dtype=np.int32),
                        "sle_sudden_lane_change": sle,
                    }
                )
            )
    return pl.concat(parts)


def _result(noisy: bool) -> SimpleNamespace:
    """What Table II reads of an engine result: the per-frame styles and the rates."""
    return SimpleNamespace(styles=_styles(noisy), rates={ep: RATE for ep in PEAKS})


def _data() -> SimData:
    maneuvers = pl.DataFrame(
        {
            "episode_id": [ep for ep in PEAKS for _ in range(2)],
            "agent_id": ["peaked", "lone"] * len(PEAKS),
            "style": [SLC] * (2 * len(PEAKS)),
            "start_frame": [45] * (2 * len(PEAKS)),
            "end_frame": [55] * (2 * len(PEAKS)),
        }
    )
    tracks = pl.DataFrame({"episode_id": list(PEAKS)})
    return SimData(
        tracks={CELL: tracks},
        labels={CELL: pl.DataFrame()},
        maneuvers={CELL: maneuvers},
        results={CELL: _result(False)},  # type: ignore[dict-item]
        noisy={0.1: _result(True)},  # type: ignore[dict-item]
        index=pl.DataFrame(),
    )


PRESET = Preset(
    "hand",
    episodes=3,
    duration=10.0,
    densities=(20,),
    lanes=(4,),
    epsilons=(0.1,),
    n_bootstrap=4000,
)


def test_noise_row_is_compared_on_the_maneuvers_both_runs_scored() -> None:
    table = table_ii(_data(), PRESET, seed=0)
    slc = {r["axis"]: r for r in table.filter(pl.col("style") == SLC).iter_rows(named=True)}
    clean, noisy = slc["density"], slc["noise"]
    # noise-free: the three lone agents are flat (unscored); the peaked ones hit E[T]
    assert (clean["n_scored"], clean["n_unscored"]) == (3, 3)
    assert clean["tde_s"] == pytest.approx(0.0, abs=1e-12)
    assert all(clean[c] is None for c in TABLE_II_PAIRED)
    # with noise every maneuver is scored: |60-50|, |60-50|, |65-50| and 3 × |70-50| frames
    assert (noisy["n_scored"], noisy["n_unscored"]) == (6, 0)
    assert noisy["tde_s"] == pytest.approx((1.0 + 1.0 + 1.5 + 3 * 2.0) / 6)
    # paired: the peaked agents only
    assert (noisy["n_paired"], noisy["n_noisy_only"], noisy["n_clean_only"]) == (3, 3, 0)
    assert noisy["tde_paired_s"] == pytest.approx((1.0 + 1.0 + 1.5) / 3)
    assert noisy["tde_paired_clean_s"] == pytest.approx(0.0, abs=1e-12)
    assert noisy["delta_tde_s"] == pytest.approx(3.5 / 3)
    # resampling the 3 episodes: the mean difference is 1 + k/6 with k ~ Binomial(3, 1/3)
    # draws of e2; P(k = 0) = 8/27 and P(k = 3) = 1/27, both above 2.5 %: interval [1, 1.5]
    assert noisy["delta_tde_ci_low_s"] == pytest.approx(1.0)
    assert noisy["delta_tde_ci_high_s"] == pytest.approx(1.5)
    pooled = table.filter((pl.col("axis") == "noise") & (pl.col("style") == "overall"))
    assert pooled["delta_tde_s"].item() == pytest.approx(3.5 / 3)
    assert pooled["n_paired"].item() == 3
    noise_free = table.filter(pl.col("axis") != "noise")
    assert noise_free.height == 4  # density and lanes rows: SLC and overall each
    assert all(noise_free[c].null_count() == noise_free.height for c in TABLE_II_PAIRED)
