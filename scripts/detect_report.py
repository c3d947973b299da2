"""Reproduce the detection figures of docs/DETECTION.md (real NGSIM arterial set and simulator).

Usage: python scripts/detect_report.py [--data DIR] [--episodes N] [--seed0 S] [--json OUT]

Real set: every detector (kinematic, lanes, learned, paper over the track, paper argmax inside each
reference window) against the lane-boundary crossings, with Wilson 95 % intervals and the chance
references of the same windows; the default-detector rule applied to those figures; the
detections on labelled lane keepers and the "any lane change" rule against the labels.
Simulator (reporting seeds, never used to choose anything): the plain episodes (all styles,
and with σ = 0.3 m position noise) and the same episodes augmented to look like real traffic
(``stylepredict.detection.devset``, augmentation seed ``AUG_SEED``).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import polars as pl

from stylepredict.detection import DEFAULT_DETECTOR, DetectParams, detect
from stylepredict.detection.devset import augment_episode
from stylepredict.detection.features import event_features
from stylepredict.detection.lane_change import DEFAULT_EDGE_S, DEFAULT_MIN_DISPLACEMENT_M
from stylepredict.detection.overspeeding import OverspeedingParams
from stylepredict.detection.paper import paper_window_events
from stylepredict.detection.reference import (
    crossing_references,
    references_on_tracks_axis,
    simulator_references,
)
from stylepredict.detection.schema import events_frame
from stylepredict.detection.scoring import (
    EventScore,
    direction_cell,
    score_cells,
    score_counts,
    score_events,
    score_intervals,
    wilson_interval,
)
from stylepredict.detection.signals import compute_signals
from stylepredict.engine.noise import add_position_noise
from stylepredict.ingest import read_input

NOISE_SIGMA_M = 0.3  # [m] position noise of the robustness rows
SIM_SPEED_LIMIT = 30.0  # [m/s] the simulator's posted limit (its overspeeding ground truth)
AUG_SEED = 99  # augmentation seed of the reporting scenes (tuning used 7, training 11-15)
PERMUTATIONS = 2000  # label permutations of the rule's p-value (resolution 0.0005)
STYLES = ("lane_change", "overtaking", "weaving", "overspeeding")

SIM_HEADER = (
    "| detector | style | refs | detections | recall ±1 s [95 % CI] | precision ±1.5 s [95 % CI] "
    "| median abs dt "
    "[s] | median abs dt, matched [s] | random frame: recall / median [s] | window centre: "
    "recall / median [s] | direction agrees |\n|---|---|---|---|---|---|---|---|---|---|---|"
)
REAL_HEADER = (
    "| detector | detections | recall ±1 s [95 % CI] | precision ±1.5 s [95 % CI] | median abs "
    "dt [s] | median abs dt, matched [s] | random frame: recall / median [s] | window centre: "
    "recall / median [s] | random precision |\n|---|---|---|---|---|---|---|---|---|"
)


def _f(v: float) -> str:
    """A figure; NaN (nothing to give: no reference with a span for the centre) as a dash."""
    if np.isnan(v):
        return "–"
    return "inf" if not np.isfinite(v) else f"{v:.2f}"


def _sim_row(name: str, s: EventScore) -> str:
    recall, precision = score_cells(s)
    return (
        f"| {name} | {s.style} | {s.n_reference} | {s.n_detected} | {recall} | "
        f"{precision} | {_f(s.median_abs_dt)} | {_f(s.median_abs_dt_matched)} | "
        f"{_f(s.recall_random)} / {_f(s.median_abs_dt_random)} | "
        f"{_f(s.recall_centre)} / {_f(s.median_abs_dt_centre)} | {direction_cell(s)} |"
    )


def _real_row(name: str, s: EventScore) -> tuple[str, dict[str, object]]:
    recall, precision = score_cells(s)
    row = (
        f"| {name} | {s.n_detected} | {recall} | {precision} | {_f(s.median_abs_dt)} | "
        f"{_f(s.median_abs_dt_matched)} | {_f(s.recall_random)} / {_f(s.median_abs_dt_random)} | "
        f"{_f(s.recall_centre)} / {_f(s.median_abs_dt_centre)} | {_f(s.precision_random)} |"
    )
    extra = {**{k: list(v) for k, v in score_intervals(s).items()}, **score_counts(s)}
    return row, extra


def choose_default(scores: dict[str, EventScore]) -> str:
    """The rule for the default detector: on the real dev set, the highest recall ±1 s, then
    the highest precision, then the smallest median |dt| (candidates: kinematic, lanes,
    learned; a tie on all three keeps the first, kinematic)."""
    return min(
        scores,
        key=lambda k: (-scores[k].recall, -scores[k].precision, scores[k].median_abs_dt),
    )


def _label_rule(events: pl.DataFrame, tracks: pl.DataFrame, data: Path) -> dict[str, object]:
    """Event features as a classifier: lane-changer iff the agent has a lane-change event."""
    labels = pl.read_csv(data / "labels_lanechange.csv", schema_overrides={"agent_id": pl.String})
    feats = event_features(events, tracks).join(labels, on=["episode_id", "agent_id"])
    y = (feats["behavior"] == "aggressive").to_numpy()
    pred = feats["lane_change_count"].to_numpy() > 0

    def balanced(truth: np.ndarray) -> float:
        return float(0.5 * (pred[truth].mean() + (~pred[~truth]).mean()))

    score = balanced(y)
    rng = np.random.default_rng(0)
    null = np.array([balanced(rng.permutation(y)) for _ in range(PERMUTATIONS)])
    p = (1 + int(np.sum(null >= score))) / (1 + PERMUTATIONS)
    tp, fn = int((pred & y).sum()), int((~pred & y).sum())
    fp, tn = int((pred & ~y).sum()), int((~pred & ~y).sum())
    print(
        f"\nLane-changer vs keeper from events ({y.sum()} / {(~y).sum()} labelled agents; "
        f"rule: any lane_change event): balanced accuracy {score:.3f} "
        f"(TP {tp}, FN {fn}, FP {fp}, TN {tn}), label-permutation p = {p:.4f} "
        f"({PERMUTATIONS} permutations)"
    )
    return {"balanced_accuracy": score, "tp": tp, "fn": fn, "fp": fp, "tn": tn, "p_value": p}


@dataclass(frozen=True)
class Crossing:
    """One confirmed crossing, how far its vehicle moves across the traffic's flow over the
    reference's own lateral-move interval [t_start, t_end] (the ``lateral`` signal every
    detector reads, ``stylepredict.detection.signals``), and the nearest lane-change detection
    of each detector (its t minus the crossing's; None: no lane change of that vehicle)."""

    episode_id: str
    agent_id: str
    t_cross: float
    t_start: float
    t_end: float
    across_flow_m: float
    nearest: dict[str, float | None]

    def found(self, detector: str) -> bool:
        dt = self.nearest[detector]
        return dt is not None and abs(dt) <= 1.0 + 1e-9  # score_events' recall tolerance


def lateral_signal(tracks: pl.DataFrame) -> pl.DataFrame:
    """Each row's displacement across the flow (``lateral``, ``stylepredict.detection.signals``)."""
    return compute_signals(tracks).to_frame().select("episode_id", "agent_id", "t", "lateral")


def _across_flow(lateral: pl.DataFrame, key: pl.Expr, t0: float, t1: float) -> tuple[float, ...]:
    """How far the vehicle of ``key`` moves across the flow between its frames nearest ``t0``
    and ``t1`` [m], and its track's first and last t [s]."""
    own = lateral.filter(key)
    t, across = own["t"].to_numpy(), own["lateral"].to_numpy()
    a, b = (int(np.argmin(np.abs(t - end))) for end in (t0, t1))
    return float(abs(across[b] - across[a])), float(t[0]), float(t[-1])


def crossings(
    lateral: pl.DataFrame, confirmed: pl.DataFrame, runs: dict[str, pl.DataFrame]
) -> list[Crossing]:
    """The confirmed crossings with their move across the flow (``lateral``: the tracks'
    ``lateral_signal``) and the nearest detections of ``runs``."""
    out = []
    for ref in confirmed.sort("episode_id", "agent_id", "t_ref").iter_rows(named=True):
        key = (pl.col("episode_id") == ref["episode_id"]) & (pl.col("agent_id") == ref["agent_id"])
        moved, _, _ = _across_flow(lateral, key, ref["t_start"], ref["t_end"])
        nearest: dict[str, float | None] = {}
        for name, ev in runs.items():
            dts = ev.filter(key & (pl.col("style") == "lane_change"))["t"].to_numpy() - ref["t_ref"]
            nearest[name] = float(dts[np.argmin(np.abs(dts))]) if dts.size else None
        out.append(
            Crossing(
                ref["episode_id"],
                ref["agent_id"],
                ref["t_ref"],
                ref["t_start"],
                ref["t_end"],
                moved,
                nearest,
            )
        )
    return out


def _print_crossings(
    rows: list[Crossing],
    runs: dict[str, pl.DataFrame],
    real: pl.DataFrame,
    confirmed: pl.DataFrame,
    ambiguous: pl.DataFrame,
) -> None:
    names = tuple(runs)
    print(
        "\nPer confirmed crossing: the move across the flow over the reference's interval, and "
        "each detector's nearest lane change (t - t_cross [s]; - none):\n"
    )
    print(
        "| episode | agent | t_cross [s] | interval [s] | across the flow [m] | "
        + " | ".join(names)
        + " |\n|---|---|---|---|---|"
        + "---|" * len(names)
    )
    for r in rows:
        cells = ["-" if (v := r.nearest[n]) is None else f"{v:+.2f}" for n in names]
        print(
            f"| {r.episode_id} | {r.agent_id} | {r.t_cross:.2f} | {r.t_start:.1f}–{r.t_end:.1f} "
            f"| {r.across_flow_m:.2f} | " + " | ".join(cells) + " |"
        )
    floor = DEFAULT_MIN_DISPLACEMENT_M  # the detectors' own displacement floor, not chosen here
    for n in names:
        for label, small in ((f"< {floor} m", True), (f">= {floor} m", False)):
            part = [r for r in rows if (r.across_flow_m < floor) is small]
            hit = sum(r.found(n) for r in part)
            # the same crossings scored as the table scores them, with its chance reference
            refs = confirmed.join(
                pl.DataFrame(
                    {
                        "episode_id": [r.episode_id for r in part],
                        "agent_id": [r.agent_id for r in part],
                        "t_ref": [r.t_cross for r in part],
                    },
                    schema={"episode_id": pl.String, "agent_id": pl.String, "t_ref": pl.Float64},
                ),
                on=["episode_id", "agent_id", "t_ref"],
            )
            score = score_events(runs[n], refs, real, "lane_change", ambiguous=ambiguous)
            assert round(score.recall * len(part)) == hit, (n, label)
            lo, hi = wilson_interval(hit, len(part))
            print(
                f"- {n}: crossings moving {label} across the flow: {hit}/{len(part)} within 1 s "
                f"[95 % CI {lo:.2f}, {hi:.2f}] (random frame {score.recall_random:.2f})"
            )


@dataclass(frozen=True)
class Counted:
    """A lane-change detection that precision counts (``counted_detections``)."""

    episode_id: str
    agent_id: str
    t: float
    true: bool
    cut: bool
    across_flow_m: float
    track_turn_deg: float | None

    def line(self) -> str:
        turn = self.track_turn_deg
        return (
            f"{self.episode_id} {self.agent_id} t = {self.t:.2f} s: "
            f"{'cut' if self.cut else 'whole'}, {self.across_flow_m:.2f} m across the flow, "
            + ("track too short for its turn" if turn is None else f"the track turns {turn:+.0f}°")
        )


def counted_detections(
    real: pl.DataFrame,
    lateral: pl.DataFrame,
    events: pl.DataFrame,
    confirmed: pl.DataFrame,
    ambiguous: pl.DataFrame,
    tol_s: float = 1.5,
) -> list[Counted]:
    """The lane changes that precision counts, as ``score_events`` does: ``true`` within
    ``tol_s`` of a confirmed crossing of the vehicle, left out within ``tol_s`` of an
    unconfirmed switch only, false otherwise. With each its move across the flow over
    [t_start, t_end], whether the track's start or end cuts it (the interval reaches within
    ``DEFAULT_EDGE_S`` of the track's first or last frame), and how far the whole track turns
    (its first five moving steps' mean heading to its last five's; None with fewer than ten
    moving steps). ``lateral``: the tracks' ``lateral_signal``."""
    rows: list[Counted] = []
    lane_changes = events.filter(pl.col("style") == "lane_change").sort(
        "episode_id", "agent_id", "t"
    )
    for ev in lane_changes.iter_rows(named=True):
        key = (pl.col("episode_id") == ev["episode_id"]) & (pl.col("agent_id") == ev["agent_id"])
        near = key & ((pl.col("t_ref") - ev["t"]).abs() <= tol_s + 1e-9)
        true = confirmed.filter(near).height > 0
        if not true and ambiguous.filter(near).height:
            continue
        moved, first, last = _across_flow(lateral, key, ev["t_start"], ev["t_end"])
        track = real.filter(key).sort("t")
        steps = np.diff(np.c_[track["x"].to_numpy(), track["y"].to_numpy()], axis=0)
        speed = np.hypot(steps[:, 0], steps[:, 1]) / np.diff(track["t"].to_numpy())
        moving = steps[speed > 1.0]  # [m/s]: a queued vehicle's jitter has no heading
        heading = np.unwrap(np.arctan2(moving[:, 1], moving[:, 0]))  # per moving step [rad]
        turn = np.degrees(heading[-5:].mean() - heading[:5].mean()) if heading.size >= 10 else None
        edge = DEFAULT_EDGE_S + 1e-9
        cut = bool(ev["t_start"] - first <= edge or last - ev["t_end"] <= edge)
        rows.append(
            Counted(
                ev["episode_id"],
                ev["agent_id"],
                ev["t"],
                true,
                cut,
                moved,
                None if turn is None else float(turn),
            )
        )
    return rows


def real_section(data: Path, out: dict[str, list[dict[str, object]]]) -> None:
    """The real dev set's table, the default rule, keepers and the label rule."""
    # the tracks as every command reads them; the lane changes are on the file's own clock
    read = read_input(data / "tracks.csv")
    real = read.tracks
    confirmed, ambiguous = (
        references_on_tracks_axis(refs, read.origins)
        for refs in crossing_references(data / "lane_changes.csv")
    )
    print("## Real: NGSIM arterial, lane changes against the boundary crossing\n")
    print(REAL_HEADER)
    labels = pl.read_csv(
        data / "labels_lanechange.csv", schema_overrides={"agent_id": pl.String}
    ).filter(pl.col("behavior") == "conservative")
    keeper_minutes = (
        real.join(labels.select("episode_id", "agent_id"), on=["episode_id", "agent_id"]).height
        / 10.0
        / 60.0
    )
    runs = {
        "kinematic": detect(real, detector="kinematic"),
        "lanes": detect(real, detector="lanes"),
        "learned": detect(real, detector="learned"),
        "paper (argmax over the track)": detect(real, detector="paper"),
        "paper, argmax in each window": events_frame(
            paper_window_events(real, confirmed, radius=20.0)
        ),
    }
    scores: dict[str, EventScore] = {}
    keepers = []
    for name, ev in runs.items():
        s = score_events(ev, confirmed, real, "lane_change", ambiguous=ambiguous)
        scores[name] = s
        row, extra = _real_row(name, s)
        print(row)
        on_keepers = ev.filter(pl.col("style") == "lane_change").join(
            labels.select("episode_id", "agent_id"), on=["episode_id", "agent_id"]
        )
        keepers.append((name, on_keepers.height))
        out["real"].append(
            {"detector": name, **s.as_dict(), **extra, "on_keepers": on_keepers.height}
        )
    best = choose_default({k: scores[k] for k in ("kinematic", "lanes", "learned")})
    print(
        f"\nDefault-detector rule (highest recall, then precision, then median |dt|): {best}; "
        f"stylepredict.detection.DEFAULT_DETECTOR = {DEFAULT_DETECTOR}"
    )
    out["default"] = [{"rule_choice": best, "default_detector": DEFAULT_DETECTOR}]
    print(
        f"\nLane-change detections on the {labels.height} labelled lane keepers "
        f"({keeper_minutes:.1f} min observed):"
    )
    for name, k in keepers:
        print(f"- {name}: {k} ({k / keeper_minutes:.2f} per minute)")
    out["labels"] = [_label_rule(runs[DEFAULT_DETECTOR], real, data)]
    shown = ("lanes", "kinematic", "learned")
    lateral = lateral_signal(real)
    found = crossings(lateral, confirmed, {n: runs[n] for n in shown})
    out["crossings"] = [asdict(c) for c in found]
    _print_crossings(found, {n: runs[n] for n in shown}, real, confirmed, ambiguous)
    counted = counted_detections(real, lateral, runs[DEFAULT_DETECTOR], confirmed, ambiguous)
    out["counted_detections"] = [asdict(c) for c in counted]
    false = [c for c in counted if not c.true]
    for label, cut in (("cut by the track's start or end", True), ("whole", False)):
        part = [c for c in counted if c.cut is cut]
        n_true = sum(c.true for c in part)
        print(f"\n{DEFAULT_DETECTOR}, {label}: {n_true} true of {len(part)} counted", end="")
    print(f"\n\n{DEFAULT_DETECTOR}: the {len(false)} detections counted false:\n")
    for f in false:
        print(f"- {f.line()}")


def sim_section(seed0: int, episodes: int, out: dict[str, list[dict[str, object]]]) -> None:
    """Plain and augmented simulated episodes of the reporting seeds."""
    from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

    seeds = range(seed0, seed0 + episodes)
    eps = [simulate_episode(ScenarioConfig(), seed=k) for k in seeds]
    sim = pl.concat([e.tracks for e in eps])
    refs = simulator_references(sim, pl.concat([e.maneuvers for e in eps]))
    noisy = add_position_noise(sim, NOISE_SIGMA_M, seed=1).with_columns(
        pl.lit(None, dtype=pl.Float64).alias("vx"), pl.lit(None, dtype=pl.Float64).alias("vy")
    )
    print(f"\n## Simulator ({episodes} episodes, seeds {seeds[0]}–{seeds[-1]})\n")
    limit = DetectParams(overspeeding=OverspeedingParams(speed_limit=SIM_SPEED_LIMIT))
    print(SIM_HEADER)
    for name, tracks, det in (
        ("kinematic", sim, "kinematic"),
        (f"kinematic, σ = {NOISE_SIGMA_M} m", noisy, "kinematic"),
        ("lanes", sim, "lanes"),
        (f"lanes, σ = {NOISE_SIGMA_M} m", noisy, "lanes"),
        ("learned", sim, "learned"),
        (f"learned, σ = {NOISE_SIGMA_M} m", noisy, "learned"),
        ("paper", sim, "paper"),
    ):
        ev = detect(tracks, detector=det, params=None if det == "paper" else limit)
        for style in STYLES:
            own = ("lane_change",) if det == "learned" else ("lane_change", "weaving")
            if det in ("learned", "lanes") and style not in own:
                continue  # their other styles are the kinematic detector's
            s = score_events(ev, refs, tracks, style)
            print(_sim_row(name, s))
            out["sim"].append({"detector": name, **s.as_dict()})
    rng = np.random.default_rng(AUG_SEED)
    parts: list[list[pl.DataFrame]] = [[], [], []]
    for e in eps:
        ep_refs = refs.filter(pl.col("episode_id") == e.tracks["episode_id"][0])
        for store, table in zip(parts, augment_episode(e.tracks, ep_refs, rng), strict=True):
            store.append(table)
    aug, aug_refs, aug_amb = (pl.concat(p) for p in parts)
    print(
        f"\n## Augmented simulator (the same seeds, augmentation seed {AUG_SEED}: "
        f"{aug['episode_id'].n_unique()} scenes)\n"
    )
    print(SIM_HEADER)
    for det in ("kinematic", "lanes", "learned", "paper"):
        ev = detect(aug, detector=det, styles=("lane_change",))
        s = score_events(ev, aug_refs, aug, "lane_change", ambiguous=aug_amb)
        print(_sim_row(det, s))
        out["augmented"].append({"detector": det, **s.as_dict()})


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default="/work/shared/data/ngsim_arterial")
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--seed0", type=int, default=200, help="first simulator seed (held out)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--skip-sim", action="store_true", help="only the real set")
    args = ap.parse_args()
    out: dict[str, list[dict[str, object]]] = {"real": [], "sim": [], "augmented": []}
    real_section(Path(args.data), out)
    if not args.skip_sim:
        sim_section(args.seed0, args.episodes, out)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
