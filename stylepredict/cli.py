"""The ``stylepredict`` command line: one Typer app, commands registered per area.

Each area keeps its commands in ``stylepredict/commands/<area>.py`` with a ``register(app)``
function, and imports heavy libraries (torch, mlflow, prefect, highway-env) inside the command
bodies so that ``stylepredict --help`` stays fast.

Errors the package raises on purpose (``StylePredictError``) become one line on stderr and exit
status 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import importlib
import sys

import typer

from stylepredict import __version__
from stylepredict.errors import StylePredictError

AREAS = ("engine", "ingest", "sim", "evaluate", "flows", "report", "nav", "detect")

app = typer.Typer(
    name="stylepredict",
    help="Predict human driver behaviour (aggressive / conservative) from vehicle trajectories "
    "with traffic-graph centrality (Chandra, Bera, Manocha 2021).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"stylepredict {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """StylePredict: traffic graphs → centrality → driving styles."""


for _area in AREAS:
    importlib.import_module(f"stylepredict.commands.{_area}").register(app)


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print ``error: message`` (one line) on stderr and return the Exit to raise."""
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script."""
    try:
        code = app(args=argv, standalone_mode=False)
    except StylePredictError as exc:
        typer.echo(f"error: {' '.join(str(exc).split())}", err=True)
        return 2
    except typer.Exit as exc:
        return int(exc.exit_code or 0)
    except typer.Abort:
        typer.echo("aborted", err=True)
        return 130
    except Exception as exc:  # click usage errors come through here in non-standalone mode
        import click

        if isinstance(exc, click.ClickException):
            exc.show()
            return exc.exit_code
        raise
    return code if isinstance(code, int) else 0


if __name__ == "__main__":
    sys.exit(main())
