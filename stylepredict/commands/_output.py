"""What every command prints, and how: tables, Markdown, JSON, progress bars and log levels.

One place decides how output looks so that every command behaves alike:

- **Tables.** ``print_table(table)`` prints a ``rich.table.Table`` as a rich table on a
  terminal and as an unwrapped Markdown pipe table when stdout is a pipe or a file (no
  wrapping at 80 columns, no truncated ids); ``print_markdown(text)`` does the converse for
  Markdown text (rendered by rich on a terminal, written as it is otherwise).
- **JSON.** ``JSON_OPTION`` is the ``--json`` flag of the commands that produce a result a
  script may want (inspect, ingest, features, score, demo); ``print_json(payload)`` writes one
  JSON document on stdout and nothing else goes there (messages go to stderr).
- **Progress.** ``progress_bar(label, total)`` is a rich bar with count, elapsed time and ETA
  on stderr; it draws nothing when stderr is not a terminal.
- **Verbosity.** ``configure_verbosity(verbose)`` silences third-party INFO lines and warnings
  (mlflow, alembic, sklearn, Prefect telemetry) by default; ``-v`` shows them.

Commands import this module (not the other way round); it imports only rich and typer at
module level so that ``stylepredict --help`` stays fast.
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import warnings
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from datetime import date, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

JSON_OPTION = typer.Option(
    False,
    "--json",
    help="Print the result as one JSON document on stdout (messages go to stderr).",
)
QUIET_LOGGERS = (
    "mlflow",
    "alembic",
    "prefect",
    "httpx",
    "urllib3",
    "git",
    "numexpr",
    "matplotlib",
    "sklearn",
    "torch",
    "stable_baselines3",
)  # loggers whose INFO lines are noise in a command's output
QUIET_ENVIRONMENT = {
    "MLFLOW_LOGGING_LEVEL": "WARNING",
    "PREFECT_LOGGING_LEVEL": "WARNING",
    "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
    "DO_NOT_TRACK": "1",
    "GIT_PYTHON_REFRESH": "quiet",
    "PYTHONWARNINGS": "ignore",
}  # read by the libraries at import time (and by worker processes)
VERBOSE_ENVIRONMENT = {
    "MLFLOW_LOGGING_LEVEL": "INFO",
    "PREFECT_LOGGING_LEVEL": "INFO",
}
WIDE_CONSOLE = 10_000  # [columns] width of a console writing to a pipe: never wrap


def stdout_is_terminal() -> bool:
    """Whether stdout is an interactive terminal (not a pipe, a file or a test's capture)."""
    return sys.stdout.isatty()


def stdout_console() -> Console:
    """A rich console on stdout that never wraps or truncates when stdout is not a terminal."""
    from rich.console import Console

    if stdout_is_terminal():
        return Console()
    return Console(width=WIDE_CONSOLE, soft_wrap=True, no_color=True, highlight=False)


def stderr_console() -> Console:
    """A rich console on stderr, for messages next to a result printed on stdout."""
    from rich.console import Console

    return Console(stderr=True, highlight=False, soft_wrap=not sys.stderr.isatty())


def _cell(value: Any) -> str:
    from rich.text import Text

    text = value.plain if isinstance(value, Text) else str(value)
    return text.replace("|", "\\|").replace("\n", " ")


def table_markdown(table: Table) -> str:
    """A rich table as a Markdown pipe table (title as a heading, rich markup stripped).

    Args:
        table: the table (its columns' cells are read as they were added).

    Returns:
        The Markdown text, one line per row, ending in a blank line.
    """
    from rich.text import Text

    columns = table.columns
    header = [_cell(Text.from_markup(str(c.header))) for c in columns]
    lines = []
    if table.title:
        lines += [f"### {_cell(Text.from_markup(str(table.title)))}", ""]
    if table.show_header:
        lines.append("| " + " | ".join(header) + " |")
        lines.append(
            "|" + "|".join("---:" if c.justify == "right" else "---" for c in columns) + "|"
        )
    cells = [list(c.cells) for c in columns]
    for r in range(table.row_count):
        row = []
        for column in cells:
            value = column[r] if r < len(column) else ""
            row.append(_cell(Text.from_markup(value) if isinstance(value, str) else value))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n\n"


def print_table(table: Table) -> None:
    """Print a table: rich on a terminal, an unwrapped Markdown pipe table otherwise."""
    if stdout_is_terminal():
        stdout_console().print(table)
    else:
        sys.stdout.write(table_markdown(table))
        sys.stdout.flush()


def print_markdown(text: str) -> None:
    """Print Markdown: rendered by rich (tables as rich tables) on a terminal, as is otherwise."""
    if stdout_is_terminal():
        from rich.markdown import Markdown

        stdout_console().print(Markdown(text))
    else:
        sys.stdout.write(text if text.endswith("\n") else text + "\n")
        sys.stdout.flush()


def jsonable(value: Any) -> Any:
    """``value`` with paths, dates, NumPy scalars/arrays, polars frames and NaN made JSON-safe.

    Non-finite floats become ``null`` (strict JSON has no NaN or Infinity).
    """
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [jsonable(v) for v in value]
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, str | int | bool):
        return value
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, datetime | date):
        return value.isoformat()
    if hasattr(value, "to_dicts") and callable(value.to_dicts):  # a polars DataFrame
        return jsonable(value.to_dicts())
    if hasattr(value, "tolist") and callable(value.tolist):  # NumPy arrays and scalars
        return jsonable(value.tolist())
    if hasattr(value, "__dataclass_fields__"):
        from dataclasses import asdict

        return jsonable(asdict(value))
    return str(value)


def dumps(payload: Any) -> str:
    """``payload`` as strict JSON text (see ``jsonable``), indented by two spaces."""
    return json.dumps(jsonable(payload), indent=2, allow_nan=False)


def print_json(payload: Any) -> None:
    """Write ``payload`` as one JSON document on stdout."""
    sys.stdout.write(dumps(payload) + "\n")
    sys.stdout.flush()


def info(message: str) -> None:
    """Print a one-line message on stderr (so that stdout holds only the result)."""
    stderr_console().print(message, markup=False)


def print_drop_report(report: Any) -> None:
    """What reading an input dropped (a ``tracks.DropReport``), in yellow on stderr."""
    if not report.total:
        return
    console = stderr_console()
    for detail in report.details:
        console.print(detail, style="yellow", markup=False)
    console.print(f"[yellow]dropped:[/] {report.summary()}")


def print_lines(lines: Iterable[str], style: str | None = None) -> None:
    """Lines on stderr as they are: no rich markup read in them (a file named ``x[run].mcap``
    keeps its brackets), no wrapping, in ``style``."""
    console = stderr_console()
    for line in lines:
        console.print(line, style=style, markup=False, highlight=False, soft_wrap=True)


def print_warnings(lines: Iterable[str]) -> None:
    """What a reader assumed or accepted (``InputTracks.warnings``), in yellow on stderr."""
    print_lines(lines, "yellow")


@contextmanager
def progress_bar(label: str, total: float | None) -> Iterator[Callable[..., None]]:
    """A rich progress bar with count, elapsed time and ETA on stderr.

    Args:
        label: the text before the bar.
        total: the number of units of work (``None``: unknown, a spinner).

    Yields:
        ``update(completed, total=None, description=None)``: sets the units done so far
        (and optionally a new total, or a text shown after the bar).
    """
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        SpinnerColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    console = stderr_console()
    with Progress(
        SpinnerColumn(),
        TextColumn(f"[bold]{label}[/]"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("elapsed"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        TextColumn("{task.description}"),
        console=console,
        transient=True,
        disable=not console.is_terminal,
    ) as progress:
        task = progress.add_task("", total=total)

        def update(
            completed: float, total: float | None = None, description: str | None = None
        ) -> None:
            fields: dict[str, Any] = {"completed": completed}
            if total is not None:
                fields["total"] = total
            if description is not None:
                fields["description"] = description
            progress.update(task, **fields)

        yield update


def configure_verbosity(verbose: int) -> None:
    """Set third-party log levels and warning filters for a command's run.

    Args:
        verbose: 0 silences INFO lines and warnings of the libraries in ``QUIET_LOGGERS``
            (and sets the environment variables they read, ``QUIET_ENVIRONMENT``, unless
            already set); 1 or more shows them (INFO and every warning).
    """
    if verbose > 0:
        for key, value in VERBOSE_ENVIRONMENT.items():
            os.environ[key] = value
        os.environ.pop("PYTHONWARNINGS", None)
        for name in QUIET_LOGGERS:
            logging.getLogger(name).setLevel(logging.INFO)
        logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
        warnings.resetwarnings()
        warnings.simplefilter("default")
        return
    for key, value in QUIET_ENVIRONMENT.items():
        os.environ.setdefault(key, value)
    for name in QUIET_LOGGERS:
        logging.getLogger(name).setLevel(logging.WARNING)
    warnings.simplefilter("ignore")
