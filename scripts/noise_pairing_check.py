"""Why does centrality noise change which maneuvers Table II scores, and what does it do to them?

Usage: python scripts/noise_pairing_check.py [--episodes 100] [--duration 40] [--seed 0]

Simulates Table II's default cell (N = 20, L = 4; episode k with seed ``seed + k``, as
``stylepredict tables`` does: 100 episodes of 40 s are the full preset's), runs the engine
noise-free and with each paper ε, and prints per style:

- the noise-free unscored maneuvers by reason, and how many of them had no neighbour in the
  window (closeness and degree exactly 0 on every frame: a flat series);
- the *noisy-only* maneuvers (scored only with noise): their TDE beside the random-frame and
  window-centre references of the same windows, and the share whose argmax is the window's
  first or last frame;
- the paired maneuvers split by whether the noise-free series ties at its maximum in the window
  (several frames share it; the argmax then takes the first), with the mean paired difference
  and the noise-free signed error.

Results in docs/REPORT.md, *Table II — simulation TDE [s] by density, noise and lanes*.
"""

from __future__ import annotations

import argparse

import numpy as np
import polars as pl

from stylepredict.engine.noise import PAPER_EPSILONS
from stylepredict.evaluation.tde import MANEUVER_KEY, paired_maneuvers
from stylepredict.pipeline import maneuvers_as_annotations
from stylepredict.pipeline.sim_study import simulate_data
from stylepredict.report.builders import tde_step_frames
from stylepredict.report.presets import Preset


def window_facts(
    per_maneuver: pl.DataFrame, styles: pl.DataFrame, centrality: pl.DataFrame
) -> pl.DataFrame:
    """Per maneuver with a window: frames at the series' maximum, and whether the agent had
    no neighbour there (closeness and degree 0 on every frame of the window)."""
    series = {k: g.sort("frame") for k, g in styles.group_by(["episode_id", "agent_id"])}
    cent = {k: g.sort("frame") for k, g in centrality.group_by(["episode_id", "agent_id"])}
    at_max: list[int | None] = []
    lone: list[bool | None] = []
    for r in per_maneuver.iter_rows(named=True):
        key = (r["episode_id"], r["agent_id"])
        if r["window_start"] is None or key not in series:
            at_max.append(None)
            lone.append(None)
            continue
        s = series[key].filter(pl.col("frame").is_between(r["window_start"], r["window_end"]))
        v = s[f"sle_{r['style']}"].cast(pl.Float64).to_numpy()
        finite = v[np.isfinite(v)]
        at_max.append(int((finite == finite.max()).sum()) if finite.size else None)
        c = cent[key].filter(pl.col("frame").is_between(r["window_start"], r["window_end"]))
        lone.append(bool((c["closeness"] == 0).all() and (c["degree"] == 0).all()))
    return per_maneuver.with_columns(
        pl.Series("n_at_max", at_max, dtype=pl.Int64), pl.Series("lone", lone, dtype=pl.Boolean)
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="/tmp/noise-pairing-check")
    args = ap.parse_args()
    preset = Preset(
        "noise-check",
        episodes=args.episodes,
        duration=args.duration,
        densities=(20,),
        lanes=(4,),
        epsilons=PAPER_EPSILONS,
    )
    data = simulate_data(args.out, preset, args.seed)
    cell = (preset.default_vehicles, preset.default_lanes)
    ann = maneuvers_as_annotations(data.maneuvers[cell])
    result = data.results[cell]
    clean = tde_step_frames(result, ann)["per_maneuver"]
    clean = window_facts(clean, result.styles, result.centrality)
    pl.Config.set_tbl_rows(40)
    pl.Config.set_tbl_cols(12)
    pl.Config.set_tbl_width_chars(160)
    print("noise-free unscored maneuvers (lone: no neighbour on any frame of the window)")
    print(
        clean.filter(~pl.col("scored"))
        .group_by("style", "reason")
        .agg(pl.len().alias("n"), pl.col("lone").sum().alias("lone"))
        .sort("style", "reason")
    )
    key = list(MANEUVER_KEY)
    for eps in preset.epsilons:
        noisy = tde_step_frames(data.noisy[float(eps)], ann)["per_maneuver"]
        scored_clean = clean.filter(pl.col("scored")).select(key)
        only = noisy.filter(pl.col("scored")).join(scored_clean, on=key, how="anti")
        print(f"\nε = {eps:g}: noisy-only maneuvers against chance on the same windows")
        print(
            only.group_by("style")
            .agg(
                pl.len().alias("n"),
                pl.col("tde_s").mean(),
                pl.col("random_s").mean().alias("chance_random_s"),
                pl.col("centre_s").mean().alias("chance_centre_s"),
                (
                    (pl.col("t_sle_frame") == pl.col("window_start"))
                    | (pl.col("t_sle_frame") == pl.col("window_end"))
                )
                .mean()
                .alias("at_window_edge"),
            )
            .sort("style")
        )
        # the maneuvers both scored (as ``paired_maneuvers`` pairs them: equal keys, if any,
        # told apart by their order), with the noise-free window's facts
        occurrence = pl.int_range(pl.len()).over(key).alias("occurrence")
        pairs = (
            clean.with_columns(occurrence)
            .filter(pl.col("scored"))
            .rename({"tde_s": "tde_clean_s"})
            .join(
                noisy.with_columns(occurrence)
                .filter(pl.col("scored"))
                .select(*key, "occurrence", "tde_s"),
                on=[*key, "occurrence"],
            )
        )
        assert pairs.height == paired_maneuvers(clean, noisy).height
        print(f"ε = {eps:g}: paired maneuvers by a tie at the noise-free maximum")
        print(
            pairs.group_by("style", (pl.col("n_at_max") > 1).alias("tied"))
            .agg(
                pl.len().alias("n"),
                (pl.col("tde_s") - pl.col("tde_clean_s")).mean().alias("delta_tde_s"),
                pl.col("signed_s").mean().alias("clean_signed_s"),
            )
            .sort("style", "tied")
        )


if __name__ == "__main__":
    main()
