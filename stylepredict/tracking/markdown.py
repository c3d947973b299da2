"""Tables as GitHub Markdown (what is logged next to each CSV artifact and printed by the CLI)."""

from __future__ import annotations

import math
from typing import Any

DEFAULT_DIGITS = 4  # significant digits of floats


def markdown_table(table: Any, digits: int = DEFAULT_DIGITS) -> str:
    """A polars DataFrame as a GitHub Markdown table."""
    cols = list(table.columns)

    def cell(v: Any) -> str:
        if v is None:
            return ""
        if isinstance(v, float):
            return f"{v:.{digits}g}" if math.isfinite(v) else str(v)
        return str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in table.iter_rows():
        lines.append("| " + " | ".join(cell(v) for v in row) + " |")
    return "\n".join(lines) + "\n"
