"""The ``stylepredict`` command line: one Typer app, commands registered per area.

Each area keeps its commands in ``stylepredict/commands/<area>.py`` with a ``register(app)``
function, and imports heavy libraries (torch, mlflow, prefect, highway-env, numba, polars)
inside the command bodies so that ``stylepredict --help`` stays fast; the package's own
``__init__`` loads its re-exports lazily for the same reason (``tests/cli/test_startup.py``).

How it fails: errors the package raises on purpose (``StylePredictError``) and usage errors
(an unknown command, a bad option value, a missing input file) become one line on stderr,
``error: ...``, and exit status 2; Ctrl-C exits 130; anything else is a bug and keeps its
traceback. Typer 0.29 bundles its own copy of click (``typer._click``), whose exceptions are
not the installed ``click``'s: both are caught.

Help texts are plain text: square brackets (``[m]``, ``[s]``, ``[Hz]``) are escaped before
Rich renders them, so units survive. Shell completion is on (``--install-completion``).
"""

from __future__ import annotations

import importlib
import sys
from typing import Any

import typer

from stylepredict import __version__
from stylepredict.commands._output import configure_verbosity
from stylepredict.errors import StylePredictError

AREAS = ("engine", "ingest", "sim", "evaluate", "flows", "score", "report", "nav", "live", "detect")
USAGE_EXIT = 2  # exit status of a usage error or a StylePredictError
INTERRUPT_EXIT = 130  # exit status after Ctrl-C (128 + SIGINT)

app = typer.Typer(
    name="stylepredict",
    help="Predict human driver behaviour (aggressive / conservative) from vehicle trajectories "
    "with traffic-graph centrality (Chandra, Bera, Manocha 2021).",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
    epilog="Example: stylepredict demo --episodes 4 --duration 15. "
    "Run 'stylepredict COMMAND --help' for a command's options, units and an example.",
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
    verbose: int = typer.Option(
        0,
        "--verbose",
        "-v",
        count=True,
        help="Show the INFO lines and Python warnings of mlflow, Prefect, sklearn etc. "
        "(silenced by default; their logged warnings and errors always print).",
    ),
) -> None:
    """StylePredict: traffic graphs → centrality → driving styles."""
    configure_verbosity(verbose)


for _area in AREAS:
    importlib.import_module(f"stylepredict.commands.{_area}").register(app)


def fail(message: str, code: int = USAGE_EXIT) -> typer.Exit:
    """Print ``error: message`` (one line) on stderr and return the Exit to raise."""
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


def _escape_help(command: Any) -> None:
    """Escape Rich markup in every help text, epilog and option help of ``command``'s tree."""
    from rich.markup import escape

    for attr in ("help", "epilog", "short_help"):
        text = getattr(command, attr, None)
        if isinstance(text, str):
            setattr(command, attr, escape(text))
    for param in getattr(command, "params", []):
        text = getattr(param, "help", None)
        if isinstance(text, str):
            param.help = escape(text)
    for sub in getattr(command, "commands", {}).values():
        _escape_help(sub)


def build_command() -> Any:
    """The click command of the app, with help texts escaped for Rich."""
    command = typer.main.get_command(app)
    _escape_help(command)
    return command


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _usage_message(exc: Any) -> str:
    """One line for a click usage error: the message, and where help is."""
    message = _one_line(exc.format_message())
    ctx = getattr(exc, "ctx", None)
    where = ctx.command_path if ctx is not None else "stylepredict"
    return f"{message} (see '{where} --help')"


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script.

    Args:
        argv: the arguments (default ``sys.argv[1:]``).

    Returns:
        The exit status: 0, 2 for a usage error or a ``StylePredictError``, 130 on Ctrl-C,
        or what a command exits with.
    """
    import click
    from typer._click import exceptions as typer_click

    from stylepredict._allocator import tune_allocator

    tune_allocator()  # freed memory kept for reuse: an ingest's arrays cost no page faults
    try:
        code = build_command().main(args=argv, prog_name="stylepredict", standalone_mode=False)
    except StylePredictError as exc:
        typer.echo(f"error: {_one_line(str(exc))}", err=True)
        return USAGE_EXIT
    except (typer.Exit, click.exceptions.Exit) as exc:
        return int(exc.exit_code or 0)
    except (typer.Abort, click.exceptions.Abort, KeyboardInterrupt):
        typer.echo("aborted", err=True)
        return INTERRUPT_EXIT
    except (typer_click.NoArgsIsHelpError, click.exceptions.NoArgsIsHelpError) as exc:
        exc.show()  # the help text, asked for by giving no arguments
        return USAGE_EXIT
    except (typer_click.UsageError, click.UsageError) as exc:
        typer.echo(f"error: {_usage_message(exc)}", err=True)
        return int(exc.exit_code)
    except (typer_click.ClickException, click.ClickException) as exc:
        typer.echo(f"error: {_one_line(exc.format_message())}", err=True)
        return int(exc.exit_code)
    except BrokenPipeError:  # `stylepredict ... | head`: the reader left, nothing to report
        sys.stderr.close()
        return 0
    return code if isinstance(code, int) else 0


if __name__ == "__main__":
    sys.exit(main())
