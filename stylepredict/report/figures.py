"""The paper's Figs. 3, 4 and 5, and the detection timing, as PNG files (matplotlib, Agg backend:
no display needed).

- **Fig. 3** (``figure_centrality_curves``): three vehicles side by side — a conservative one,
  the strongest overspeeder and the strongest weaver of the run (chosen by their SLE_max) —
  with the discrete ζ_d and ζ_c as dots and the engine's sliding-window Tikhonov fit as a line.
- **Fig. 4** (``figure_tde``): one annotated maneuver: ζ_c with its fit, the style's SLE
  (|ζ′|, right axis), the annotation distribution P(T) as a shaded band, and E[T] and t_SLE
  as vertical lines with the TDE written between them.
- **Detection timing** (``figure_detection_timing``, ``stylepredict detect --references ...
  --plot``): each detector's offsets from reference events, beside the random frame's.
- **Fig. 5** (``figure_condition``): condition number against window length T, log scale:
  κ(M) on raw time stamps, κ(MᵀM + α²I) regularised on raw time, κ(M) with time centred and
  scaled to [−1, 1], and the regularised scaled basis the engine uses.

Each function takes in-memory engine output and writes one PNG; nothing here runs the engine.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stylepredict.engine.features import EngineParams, EngineResult
from stylepredict.report import ReportError

DPI = 120
CLASS_COLOURS = {"aggressive": "#d62728", "conservative": "#1f77b4"}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str | Path) -> Path:
    plt = _pyplot()
    out = Path(path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        # the format named, so that the path given is the file written: from a name without a
        # suffix matplotlib would write <name>.png, past the checks made on <name>
        fig.savefig(out, format=out.suffix[1:].lower() or "png", dpi=DPI, bbox_inches="tight")
    except (OSError, ValueError) as exc:  # ValueError: a suffix that is no image format
        raise ReportError(f"cannot write figure {out}: {exc}") from exc
    finally:
        plt.close(fig)
    return out


def pick_vehicles(
    result: EngineResult, labels: pl.DataFrame, min_frames: int = 50
) -> list[dict[str, Any]]:
    """The three vehicles of Fig. 3: conservative, overspeeding, weaving.

    Conservative: the conservative agent with the lowest SLE_max of overspeeding plus lane
    change (rank sum) among tracks of at least ``min_frames`` frames; overspeeding: the agent
    with the highest overspeeding SLE_max; weaving: the highest weaving count, another agent.

    Returns:
        Dicts with ``role, episode_id, agent_id, behavior``.

    Raises:
        ReportError: no labelled agent with a long enough track.
    """
    feats = result.features.join(
        labels.select("episode_id", "agent_id", "behavior"), on=["episode_id", "agent_id"]
    ).filter(pl.col("n_frames") >= min_frames)
    if feats.height == 0:
        feats = result.features.join(
            labels.select("episode_id", "agent_id", "behavior"), on=["episode_id", "agent_id"]
        )
    if feats.height == 0:
        raise ReportError("Fig. 3: no labelled agent to draw")
    picked: list[dict[str, Any]] = []

    def take(role: str, frame: pl.DataFrame) -> None:
        used = {(p["episode_id"], p["agent_id"]) for p in picked}
        for row in frame.iter_rows(named=True):
            if (row["episode_id"], row["agent_id"]) not in used:
                picked.append(
                    {
                        "role": role,
                        "episode_id": row["episode_id"],
                        "agent_id": row["agent_id"],
                        "behavior": row["behavior"],
                    }
                )
                return

    cons = feats.filter(pl.col("behavior") == "conservative")
    if cons.height == 0:
        cons = feats
    # an isolated car (ζ_c ≡ 0) says nothing: draw one that drives among others
    among = cons.filter(pl.col("closeness_min") > 0)
    if among.height == 0:
        among = cons.filter(pl.col("closeness_max") > 0)
    cons = among if among.height else cons
    cons = cons.with_columns(
        (pl.col("sle_max_overspeeding").rank() + pl.col("sle_max_sudden_lane_change").rank()).alias(
            "_calm"
        )
    ).sort("_calm", "episode_id", "agent_id")
    take("conservative", cons)
    take("overspeeding", feats.sort(["sle_max_overspeeding", "agent_id"], descending=[True, False]))
    take("weaving", feats.sort(["weaving_count", "sle_max_weaving"], descending=True))
    return picked


def figure_centrality_curves(
    result: EngineResult, labels: pl.DataFrame, path: str | Path
) -> tuple[Path, list[dict[str, Any]]]:
    """Fig. 3: ζ_d and ζ_c (dots) with their fitted polynomials (lines) for three vehicles.

    Returns:
        The PNG path and the vehicles drawn (``pick_vehicles``).

    Raises:
        ReportError: nothing to draw, or the file cannot be written.
    """
    plt = _pyplot()
    picked = pick_vehicles(result, labels)
    fig, axes = plt.subplots(
        2, len(picked), figsize=(4.6 * len(picked), 6.4), squeeze=False, sharey="row"
    )
    for k, vehicle in enumerate(picked):
        poly = result.polynomials.filter(
            (pl.col("episode_id") == vehicle["episode_id"])
            & (pl.col("agent_id") == vehicle["agent_id"])
        ).sort("frame")
        t = poly["t"].to_numpy()
        colour = CLASS_COLOURS.get(vehicle["behavior"], "black")
        for row, (raw, fit, name) in enumerate(
            (
                ("degree", "degree_fit", "degree ζ_d"),
                ("closeness", "closeness_fit", "closeness ζ_c"),
            )
        ):
            ax = axes[row][k]
            ax.plot(t, poly[raw].to_numpy(), ".", ms=3, color="0.55", label="ζ[t] (per frame)")
            ax.plot(t, poly[fit].to_numpy(), "-", lw=2, color=colour, label="fitted polynomial")
            ax.set_ylabel(name)
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(
                    f"{vehicle['role']}\n{vehicle['episode_id']} / agent {vehicle['agent_id']}"
                    f" ({vehicle['behavior']})",
                    fontsize=10,
                )
            else:
                ax.set_xlabel("time [s]")
            if row == 0 and k == 0:
                ax.legend(loc="upper left", fontsize=8)
    fig.suptitle(
        "Fig. 3 — centrality of three vehicles with their regularised polynomial fits "
        "(shared y-axis per row)"
    )
    fig.tight_layout()
    return _save(fig, path), picked


def pick_maneuver(
    per_maneuver: pl.DataFrame,
    styles: Sequence[str] = ("sudden_lane_change", "overtaking"),
    min_start: int = 30,
) -> dict[str, Any]:
    """The maneuver of Fig. 4: the scored one of ``styles`` whose TDE is nearest the median.

    Maneuvers starting before frame ``min_start`` (whose window the track start clips) are
    passed over when others exist.

    Raises:
        ReportError: no scored maneuver of those styles.
    """
    scored = per_maneuver.filter(pl.col("scored") & pl.col("style").is_in(list(styles)))
    inside = scored.filter(pl.col("start_frame") >= min_start)  # not clipped by the track start
    scored = inside if inside.height else scored
    if scored.height == 0:
        scored = per_maneuver.filter(pl.col("scored"))
    if scored.height == 0:
        raise ReportError("Fig. 4: no scored maneuver to draw")
    median = float(scored["tde_s"].median())  # type: ignore[arg-type]
    return dict(
        scored.with_columns((pl.col("tde_s") - median).abs().alias("_d"))
        .sort("_d", "episode_id", "agent_id", "start_frame")
        .row(0, named=True)
    )


def figure_tde(
    result: EngineResult,
    annotations: pl.DataFrame,
    maneuver: dict[str, Any],
    path: str | Path,
    pad_s: float = 2.0,
) -> Path:
    """Fig. 4: centrality, SLE, the annotation distribution P(T), E[T] and t_SLE of a maneuver.

    Args:
        result: the engine result holding the agent.
        annotations: the reference intervals (annotation schema).
        maneuver: one row of ``tde_per_maneuver`` (``pick_maneuver``).
        path: the PNG to write.
        pad_s: padding [s] drawn around the maneuver (the TDE window's).

    Raises:
        ReportError: the agent is not in the result, or the file cannot be written.
    """
    from stylepredict.evaluation.annotations import annotation_distribution

    plt = _pyplot()
    ep, agent, style = maneuver["episode_id"], maneuver["agent_id"], maneuver["style"]
    rate = float(result.rates.get(ep, 10.0))
    key = (pl.col("episode_id") == ep) & (pl.col("agent_id") == agent)
    poly = result.polynomials.filter(key).sort("frame")
    sty = result.styles.filter(key).sort("frame")
    if poly.height == 0:
        raise ReportError(f"Fig. 4: agent {agent!r} of episode {ep!r} is not in the result")
    pad = round(pad_s * rate)
    lo, hi = int(maneuver["start_frame"]) - pad, int(maneuver["end_frame"]) + pad
    poly = poly.filter(pl.col("frame").is_between(lo, hi))
    sty = sty.filter(pl.col("frame").is_between(lo, hi))
    intervals = [
        (int(s), int(e))
        for s, e in annotations.filter(
            (pl.col("episode_id") == ep)
            & (pl.col("agent_id") == agent)
            & (pl.col("style") == style)
            & (pl.col("end_frame") >= int(maneuver["start_frame"]))
            & (pl.col("start_frame") <= int(maneuver["end_frame"]))
        )
        .select("start_frame", "end_frame")
        .iter_rows()
    ] or [(int(maneuver["start_frame"]), int(maneuver["end_frame"]))]
    frames, prob = annotation_distribution(intervals)
    centrality = "degree" if style == "overspeeding" else "closeness"

    fig, ax = plt.subplots(figsize=(8.5, 4.6))
    t = poly["frame"].to_numpy() / rate
    ax.plot(t, poly[centrality].to_numpy(), ".", ms=4, color="0.55", label=f"{centrality} ζ[t]")
    ax.plot(t, poly[f"{centrality}_fit"].to_numpy(), "-", lw=2, color="#1f77b4", label="fit ζ(t)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{centrality} centrality")
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(
        sty["frame"].to_numpy() / rate,
        sty[f"sle_{style}"].to_numpy(),
        "-",
        lw=1.5,
        color="#2ca02c",
        label=f"SLE {style} (|ζ′|)",
    )
    scale = float(np.nanmax(sty[f"sle_{style}"].to_numpy())) if sty.height else 1.0
    scale = scale if np.isfinite(scale) and scale > 0 else 1.0
    ax2.fill_between(
        frames / rate,
        0.0,
        prob / prob.max() * scale,
        step="mid",
        color="#ff7f0e",
        alpha=0.18,
        lw=0,
        label="P(T) (annotations, scaled)",
        zorder=0,
    )
    ax.set_zorder(ax2.get_zorder() + 1)  # centrality above the band and the SLE
    ax.patch.set_visible(False)
    ax2.set_ylabel("SLE  /  P(T) (scaled to the SLE peak)")
    ax2.set_ylim(bottom=0.0)
    e_t = float(maneuver["expected_frame"]) / rate
    t_sle = float(maneuver["t_sle_frame"]) / rate
    ax.axvline(e_t, color="#ff7f0e", lw=2, ls="--", label=f"E[T] = {e_t:.1f} s")
    ax.axvline(t_sle, color="#d62728", lw=2, ls="-.", label=f"t_SLE = {t_sle:.1f} s")
    handles = ax.get_legend_handles_labels()
    handles2 = ax2.get_legend_handles_labels()
    fig.legend(
        handles[0] + handles2[0],
        handles[1] + handles2[1],
        loc="lower center",
        ncol=3,
        fontsize=8,
        bbox_to_anchor=(0.5, -0.02),
    )
    ax.set_title(
        f"Fig. 4 — {style.replace('_', ' ')} of agent {agent} ({ep}): "
        f"TDE = |t_SLE − E[T]| = {abs(t_sle - e_t):.2f} s",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    return _save(fig, path)


def figure_condition(table: pl.DataFrame, path: str | Path, target: float | None = None) -> Path:
    """Fig. 5: condition number against window length (``regression.condition_table``).

    κ(MᵀM) = κ(M)², so the regularised curves (of MᵀM + α²I) sit on a squared scale; the
    target δ of the condition rule is drawn when given.

    Raises:
        ReportError: an empty table, or the file cannot be written.
    """
    if table.height == 0:
        raise ReportError("Fig. 5: no window lengths")
    plt = _pyplot()
    tbl = table.sort("window")
    w = tbl["window"].to_numpy()
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    ax.semilogy(w, tbl["kappa_raw"].to_numpy(), "o-", label="raw time: κ(M)")
    ax.semilogy(
        w, tbl["kappa_reg_raw"].to_numpy(), "s-", label="raw time, regularised: κ(MᵀM + α²I)"
    )
    ax.semilogy(w, tbl["kappa_scaled"].to_numpy(), "^-", label="time scaled to [−1, 1]: κ(M)")
    if "kappa_reg" in tbl.columns:
        ax.semilogy(
            w, tbl["kappa_reg"].to_numpy(), "v--", label="scaled, regularised: κ(MᵀM + α²I)"
        )
    if target is not None:
        ax.axhline(target, color="0.4", lw=1, ls=":", label=f"target δ = {target:g}")
    ax.set_xlabel("window length T [frames]")
    ax.set_ylabel("condition number (log scale)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title("Fig. 5 — condition number vs window length (degree 2)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def figure_detection_timing(
    offsets: dict[str, dict[str, np.ndarray]],
    random_median: dict[str, float],
    path: str | Path,
    title: str = "",
    recall_tol_s: float = 1.0,
    reach_s: float = 4.0,
) -> Path:
    """Detection timing against reference events: one panel per style, one row per detector.

    Each matched reference is a dot at its ``t_detect − t_ref`` (``scoring.nearest_offsets``;
    beyond ± ``reach_s`` drawn at the edge), the recall tolerance ± ``recall_tol_s`` is shaded,
    the random frame's median |dt| of the same windows is drawn as dashed lines, and each row
    says how many references fall within the tolerance and how many have no detection.

    Args:
        offsets: per style, per detector, the signed offsets (NaN: no detection).
        random_median: per style, the random frame's median expected |dt| [s].
        path: the PNG to write.
        title: the figure's title.
        recall_tol_s: the recall tolerance [s].
        reach_s: the x-axis half-width [s].

    Raises:
        ReportError: nothing to draw, or the file cannot be written.
    """
    styles = [s for s, by in offsets.items() if by]
    if not styles:
        raise ReportError("detection timing: no reference events to draw")
    plt = _pyplot()
    rng = np.random.default_rng(0)  # the vertical jitter only
    heights = [max(1.2, 0.55 * len(offsets[s]) + 0.9) for s in styles]
    fig, axes = plt.subplots(
        len(styles),
        1,
        figsize=(8.5, sum(heights)),
        squeeze=False,
        gridspec_kw={"height_ratios": heights},
    )
    for ax, style in zip(axes[:, 0], styles, strict=True):
        by = offsets[style]
        names = list(by)
        ax.axvspan(-recall_tol_s, recall_tol_s, color="#2ca02c", alpha=0.12, lw=0)
        ax.axvline(0.0, color="0.3", lw=1)
        rand = random_median.get(style, math.nan)
        if math.isfinite(rand):
            for sign in (-1, 1):
                ax.axvline(
                    sign * rand,
                    color="black",
                    lw=1,
                    ls="--",
                    label="random frame: median |dt|" if sign > 0 else None,
                )
        for row, name in enumerate(names):
            dt = np.asarray(by[name], dtype=np.float64)
            found = dt[np.isfinite(dt)]
            jitter = row + rng.uniform(-0.18, 0.18, found.size)
            ax.plot(np.clip(found, -reach_s, reach_s), jitter, "o", ms=4, alpha=0.6)
            within = int(np.sum(np.abs(found) <= recall_tol_s + 1e-9))
            ax.text(
                1.01,
                row,
                f"{within}/{dt.size} within ±{recall_tol_s:g} s, {dt.size - found.size} none",
                transform=ax.get_yaxis_transform(),
                va="center",
                fontsize=8,
            )
        ax.set_yticks(range(len(names)), names)
        ax.set_ylim(len(names) - 0.5, -0.5)
        ax.set_xlim(-reach_s, reach_s)
        ax.set_xlabel("t_detect − t_ref [s]")
        ax.set_title(style.replace("_", " "), fontsize=9, loc="left")
        ax.grid(alpha=0.3, axis="x")
        if math.isfinite(rand):
            ax.legend(fontsize=7, loc="lower left")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


#: Window lengths of Fig. 5 [frames] (odd, from the shortest quadratic window to 10 s at 10 Hz).
FIG5_WINDOWS: tuple[int, ...] = (5, 9, 15, 21, 31, 45, 61, 81, 101)


def make_figures(tables: Any, out_dir: str | Path) -> dict[str, Path]:
    """Figs. 3, 4 and 5 of one ``paper_tables`` run (a ``TableSet``) as PNG under ``out_dir``.

    Returns:
        ``fig3``, ``fig4``, ``fig5`` → path, and ``fig5_data``: the condition numbers behind
        Fig. 5 as CSV.

    Raises:
        ReportError: the run holds nothing to draw, or a file cannot be written.
    """
    from stylepredict.engine.regression import condition_table

    result = tables.sim_result
    if result is None or tables.sim_annotations is None:
        raise ReportError("the run holds no engine result to draw")
    out = Path(out_dir)
    fig3, _ = figure_centrality_curves(
        result, tables.data.all_labels(), out / "fig3_centrality.png"
    )
    maneuver = pick_maneuver(tables.sim_tde["per_maneuver"])
    fig4 = figure_tde(result, tables.sim_annotations, maneuver, out / "fig4_tde.png")
    p = result.params
    rule = p.alpha_rule()
    rule = "condition" if rule == "gcv" else rule  # GCV needs series; Fig. 5 is about κ alone
    kappa = condition_table(FIG5_WINDOWS, p.degree, "scaled", rule, p.target_kappa)
    target = p.target_kappa if rule == "condition" else None
    fig5 = figure_condition(kappa, out / "fig5_condition.png", target)
    try:  # the numbers behind Fig. 5 beside it (logged with the figures)
        kappa.write_csv(out / "fig5_condition.csv")
    except OSError as exc:
        raise ReportError(f"cannot write {out / 'fig5_condition.csv'}: {exc}") from exc
    return {"fig3": fig3, "fig4": fig4, "fig5": fig5, "fig5_data": out / "fig5_condition.csv"}


def study_files(
    root: str | Path, table: pl.DataFrame, params: EngineParams, feature_paths: list[str]
) -> dict[str, str]:
    """Fig. 5 (κ against window length) and the feature schema, as artifact folder → file."""
    from stylepredict.pipeline.study import feature_schema

    root = Path(root)
    files: dict[str, Any] = {
        "figures": str(
            figure_condition(table, root / "figures" / "fig5_condition.png", params.target_kappa)
        )
    }
    if feature_paths:
        files["schema"] = str(
            feature_schema(feature_paths[0], params, root / "features_schema.json")
        )
    return files
