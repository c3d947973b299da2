"""CLI commands of the evaluate area (registered into ``stylepredict.cli.app``)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    del app
