"""``tracks.csv_rows`` against Python's ``csv`` on generated tables: the row named short or
long is the first record ``csv`` counts so (quoted separators, quoted empty cells, blank
lines, CRLF, a quoted line break that puts rows and lines out of step)."""

from __future__ import annotations

import csv
import io
import tempfile
from pathlib import Path

import polars as pl
from hypothesis import event, given, settings
from hypothesis import strategies as st

from stylepredict.tracks import long_row, short_row

_CELLS = ["1.5", "7", "x", "", '""', '"a,b"', '"q"']
_row = st.tuples(
    st.sampled_from(["row", "row", "row", "row", "blank", "spaces"]),
    st.sampled_from([-3, -2, -1, *[0] * 12, 1]),  # fields against the header: short, whole, long
    st.lists(st.sampled_from(_CELLS), min_size=8, max_size=8),
)


def _text(n: int, rows: list[tuple[str, int, list[str]]], crlf: bool, broken: int) -> str:
    lines = [",".join(f"c{i}" for i in range(n))]
    for kind, delta, cells in rows:
        if kind == "blank":
            lines.append("")
        elif kind == "spaces":
            lines.append("   ")
        else:
            lines.append(",".join(cells[: max(1, n + delta)]))
    if 0 < broken < len(lines):  # a quoted field over two lines: rows and lines out of step
        lines[broken] = '"a\nb",' + lines[broken]
    return ("\r\n" if crlf else "\n").join(lines) + ("\r\n" if crlf else "\n")


def _records(text: str) -> list[list[str]]:
    return list(csv.reader(io.StringIO(text, newline="")))


@settings(max_examples=300, deadline=None)
@given(
    n=st.integers(2, 6),
    rows=st.lists(_row, min_size=1, max_size=12),
    crlf=st.booleans(),
    broken=st.integers(0, 20),
)
def test_short_and_long_rows_are_the_ones_csv_counts(
    n: int, rows: list[tuple[str, int, list[str]]], crlf: bool, broken: int
) -> None:
    text = _text(n, rows, crlf, broken)
    records = _records(text)
    width = len(records[0])
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "t.csv"
        path.write_bytes(text.encode())
        longer = [i - 1 for i, r in enumerate(records) if i and len(r) > width]
        try:
            df = pl.read_csv(path, infer_schema=False)
        except pl.exceptions.ComputeError as exc:
            assert "more fields" in str(exc) and longer
            event("a long row")
            found = long_row(path)
            assert found is not None and found.row == longer[0]
            assert f"the row has {len(records[longer[0] + 1])} fields and the header {width}" in (
                found.reason
            )
            return
        assert not longer
        # the reference: the last column any row fills; the first row (not a blank line or a
        # row of nulls to polars, not a line of spaces: no sample) with fewer fields than
        # its position + 1 (a quoted "" is a value to polars, an empty string)
        filled = [i for i, k in enumerate(df.null_count().row(0)) if k < df.height]
        last = filled[-1] if filled else 0
        blank = df.select(pl.all_horizontal(pl.all().is_null())).to_series().to_list()
        assert len(records) - 1 == df.height
        expected = next(
            (
                i - 1
                for i, r in enumerate(records)
                if i
                and not blank[i - 1]
                and not (len(r) == 1 and r[0] and not r[0].strip())  # a line of spaces
                and len(r) <= last
            ),
            None,
        )
        found_short = short_row(path, df)
        event("a short row" if found_short else "no short row")
        event("lines out of step" if text.count("\n") != len(records) else "lines in step")
        assert (found_short.row if found_short else None) == expected, text
        if found_short is not None:
            k = len(records[found_short.row + 1])
            assert found_short.reason.startswith(f"the row has {k} of the header's {width}")
            assert found_short.field == f"c{k}"
