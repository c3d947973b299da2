"""CLI commands of the engine: ``centrality`` and ``features``."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

if TYPE_CHECKING:
    import polars as pl

    from stylepredict.engine.features import EngineParams, EngineResult

from stylepredict.commands._output import JSON_OPTION

TracksArg = typer.Argument(
    ...,
    help="Tracks as Parquet (tracks schema) or the generic CSV (agent_id|track_id, x, y, t|frame), "
    "or any log/dataset file `ingest` reads.",
    exists=True,
    dir_okay=False,
)
CENTRALITY_EXAMPLE = "Example: stylepredict centrality tracks.parquet -o centrality.parquet -r 20"
FEATURES_EXAMPLE = (
    "Example: stylepredict features tracks.parquet -o features.parquet --radius 20 --window 15"
)


def _read(path: Path, rate: float, drop_invalid: bool) -> pl.DataFrame:
    from stylepredict.commands._output import print_drop_report, print_warnings
    from stylepredict.ingest import read_input

    tracks, report, _, read_warnings = read_input(
        path, rate=rate, on_invalid="drop" if drop_invalid else "raise"
    )
    print_warnings(read_warnings)
    print_drop_report(report)
    return tracks


def _parse_alpha(alpha: str) -> float | str:
    from stylepredict.errors import ConfigError

    if alpha in ("auto", "gcv", "condition"):
        return alpha
    try:
        value = float(alpha)
    except ValueError:
        raise ConfigError(f"--alpha must be a number, 'auto' or 'gcv', got {alpha!r}") from None
    if value < 0:
        raise ConfigError(f"--alpha must be ≥ 0, got {value}")
    return value


def run_by_episode(tracks: pl.DataFrame, params: EngineParams, label: str) -> EngineResult:
    """Run the engine one episode at a time with a progress bar; results concatenated."""
    import polars as pl
    from rich.progress import track

    from stylepredict.engine.features import EngineResult, run_engine

    episodes = tracks.partition_by("episode_id", maintain_order=True)
    results = [
        run_engine(ep, params)
        for ep in track(episodes, description=label, disable=len(episodes) < 2, transient=True)
    ]
    first = results[0]
    return EngineResult(
        params=params,
        centrality=pl.concat([r.centrality for r in results]),
        polynomials=pl.concat([r.polynomials for r in results]),
        styles=pl.concat([r.styles for r in results]),
        summary=pl.concat([r.summary for r in results]),
        features=pl.concat([r.features for r in results]),
        alpha=first.alpha,
        rates={k: v for r in results for k, v in r.rates.items()},
    )


def print_style_table(
    result: EngineResult, labels: pl.DataFrame | None = None, limit: int = 40
) -> None:
    """Print one row per agent: SLE_max (and t_SLE) per style (a rich or Markdown table)."""
    import polars as pl
    from rich.table import Table

    from stylepredict.commands._output import info, print_table
    from stylepredict.engine.styles import STYLE_ABBREVIATIONS, STYLES

    wide = result.features.select(
        "episode_id",
        "agent_id",
        "degree_rate",
        *(f"sle_max_{s}" for s in STYLES),
        "weaving_count",
    )
    t_sle = result.summary.filter(pl.col("style") == "sudden_lane_change").select(
        "episode_id", "agent_id", pl.col("t_sle_s").alias("t_slc")
    )
    wide = wide.join(t_sle, on=["episode_id", "agent_id"], how="left")
    if labels is not None:
        wide = wide.join(
            labels.select("episode_id", "agent_id", "behavior"),
            on=["episode_id", "agent_id"],
            how="left",
        )
    wide = wide.sort("sle_max_overspeeding", "sle_max_sudden_lane_change", descending=True)
    table = Table(title="Driving styles per agent (SLE_max; higher = more likely)")
    table.add_column("episode")
    table.add_column("agent")
    if labels is not None:
        table.add_column("label")
    table.add_column("degree/s", justify="right")
    for s in STYLES:
        table.add_column(STYLE_ABBREVIATIONS[s], justify="right")
    table.add_column(r"t_SLC \[s]", justify="right")  # escaped: [s] is Rich markup
    for row in wide.head(limit).iter_rows(named=True):
        cells = [row["episode_id"], row["agent_id"]]
        if labels is not None:
            cells.append(str(row.get("behavior") or ""))
        cells.append(f"{row['degree_rate']:.3f}")
        cells += [f"{row[f'sle_max_{s}']:.3g}" for s in STYLES]
        cells.append(f"{row['t_slc']:.1f}" if row["t_slc"] is not None else "")
        table.add_row(*cells)
    print_table(table)
    if wide.height > limit:
        info(f"... {wide.height - limit} more agents")
    a = result.alpha
    info(
        f"polynomial window T={a.window}, d={a.degree}, basis={a.basis}, "
        f"alpha={a.alpha:g} ({a.rule}); "
        f"kappa raw={a.kappa_raw:.3g}, scaled={a.kappa_scaled:.3g}, regularised={a.kappa_reg:.3g}"
    )


def register(app: typer.Typer) -> None:
    """Add the engine's commands to the app."""

    @app.command("centrality", epilog=CENTRALITY_EXAMPLE)
    def centrality_cmd(
        tracks: Path = TracksArg,
        output: Path = typer.Option(..., "-o", "--output", help="Output Parquet file."),
        radius: float = typer.Option(20.0, "--radius", "-r", help="Graph radius r [m]; μ = r²."),
        rate: float = typer.Option(10.0, "--rate", help="Grid rate for CSV input [Hz]."),
        drop_invalid: bool = typer.Option(
            False, "--drop-invalid", help="Drop (and count) bad rows instead of failing."
        ),
    ) -> None:
        """Degree and closeness centrality per agent and frame → Parquet."""
        from stylepredict.engine.centrality import centrality
        from stylepredict.engine.graph import check_radius
        from stylepredict.safeio import check_output, write_parquet

        check_radius(radius)
        check_output(output, [tracks])
        df = _read(tracks, rate, drop_invalid)
        out = centrality(df, radius=radius)
        write_parquet(out, output, [tracks])
        agents = out.select("episode_id", "agent_id").n_unique()
        typer.echo(f"wrote {out.height} rows ({agents} agents) to {output}")

    @app.command("features", epilog=FEATURES_EXAMPLE)
    def features_cmd(
        tracks: Path = TracksArg,
        output: Path = typer.Option(
            ..., "-o", "--output", help="Output Parquet (one row per agent)."
        ),
        radius: float = typer.Option(20.0, "--radius", "-r", help="Graph radius r [m]."),
        window: int = typer.Option(15, "--window", "-T", help="Polynomial window T [frames], odd."),
        degree: int = typer.Option(2, "--degree", "-d", help="Polynomial degree d."),
        alpha: str = typer.Option(
            "auto", "--alpha", help="Tikhonov α: a number, 'auto' (target κ) or 'gcv'."
        ),
        basis: str = typer.Option(
            "scaled", "--basis", help="Time basis: 'scaled' ([-1, 1]) or 'raw' (paper)."
        ),
        noise: float = typer.Option(
            0.0,
            "--noise",
            help="ε: standard deviation of the Gaussian noise added to the centrality series "
            "(centrality units, dimensionless).",
        ),
        position_noise: float = typer.Option(
            0.0, "--position-noise", help="σ [m] added to positions."
        ),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of the noise."),
        rate: float = typer.Option(10.0, "--rate", help="Grid rate for CSV input [Hz]."),
        styles_out: Path | None = typer.Option(
            None, "--styles", help="Also write per-frame SLE/SIE Parquet."
        ),
        drop_invalid: bool = typer.Option(
            False, "--drop-invalid", help="Drop (and count) bad rows."
        ),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="Do not print the table."),
        as_json: bool = JSON_OPTION,
    ) -> None:
        """Per-agent centrality-polynomial features (SLE/SIE per style) → Parquet."""
        from stylepredict.engine.features import EngineParams, write_features
        from stylepredict.engine.graph import check_radius

        check_radius(radius)
        params = EngineParams(
            radius=radius,
            window=window,
            degree=degree,
            alpha=_parse_alpha(alpha),
            basis=basis,  # type: ignore[arg-type]
            centrality_noise=noise,
            position_noise=position_noise,
            seed=seed,
        )
        from stylepredict.safeio import check_outputs, write_parquet

        params.validate()  # every option before the tracks are read
        check_outputs((("-o", output), ("--styles", styles_out)), [tracks])
        df = _read(tracks, rate, drop_invalid)
        result = run_by_episode(df, params, "features")
        write_features(result, output, [tracks])
        if styles_out is not None:
            write_parquet(result.styles, styles_out, [tracks])
        if as_json:
            from stylepredict.commands._output import print_json

            a = result.alpha
            print_json(
                {
                    "output": output,
                    "styles": styles_out,
                    "agents": result.features.height,
                    "episodes": result.features["episode_id"].n_unique(),
                    "params": params,
                    "alpha": {
                        "window": a.window,
                        "degree": a.degree,
                        "basis": a.basis,
                        "alpha": a.alpha,
                        "rule": a.rule,
                        "kappa_raw": a.kappa_raw,
                        "kappa_scaled": a.kappa_scaled,
                        "kappa_regularised": a.kappa_reg,
                    },
                    "features": result.features,
                }
            )
            return
        if not quiet:
            print_style_table(result)
        typer.echo(f"wrote {result.features.height} agents to {output}")
