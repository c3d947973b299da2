"""A text table's rows against its header: rows with fewer or more fields than it names.

polars reads a row with fewer fields than the header by padding it with empty fields (nulls),
and refuses a row with more with "found more fields than defined in 'Schema'", which names no
row. The readers of the generic CSV (``io.read_csv_raw``) and of the datasets
(``stylepredict.ingest.datasets``) ask these functions which row it is:

* ``cut_last_row``: a last row short of fields after a full one (a file cut short);
* ``short_row``: the first row that lacks a field the other rows fill (a field left out, a
  row broken over two lines), anywhere in the table;
* ``long_row``: the first row with more fields than the header.

Rows are counted as polars counts them (a blank line is a row of nulls), so data row ``i`` is
the file's line ``i + 2``. The field counts come from one vectorised pass over the file's
bytes (a line's separators + 1; a line holding a quote is parsed with ``csv``), made only when
the table holds a row the check must look at: where the last column that any row fills has
no empty cell, no row can lack it, and the cost is one null count.
"""

from __future__ import annotations

import csv
import mmap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl

_TAIL_BYTES = 1 << 16  # the end of a table read to find its last row


@dataclass(frozen=True)
class RowMisfit:
    """A data row whose fields do not fit the header.

    Attributes:
        row: its 0-based index among the data rows (as polars counts them).
        field: the first header field it lacks, if it is short.
        reason: one sentence.
    """

    row: int
    field: str | None
    reason: str

    @property
    def line(self) -> int:
        """The row's line, as an editor numbers it (the header is line 1)."""
        return self.row + 2


def cut_last_row(
    path: str | Path, n_fields: int, n_rows: int, separator: str = ","
) -> tuple[int, str] | None:
    """The last data row (0-based) and why it looks cut short; ``None`` if it does not.

    A copy or download that ended early leaves a last row with fewer fields than the header,
    which a CSV parser pads with empty fields (polars does); the row before it has them all
    (a file whose rows are all short is ragged, not cut). Only the last row is looked at
    (one read of the file's end, whatever its size); ``short_row`` finds a short row
    anywhere. A cut inside the last field cannot be told from a complete row.

    Args:
        path: the table.
        n_fields: the header's field count.
        n_rows: the rows polars read (a blank line is a row of nulls to polars).
        separator: the field separator.

    Returns:
        The row's index among the rows read (its line is that + 2) and a sentence.
    """
    if n_rows == 0 or n_fields < 2:
        return None
    with open(path, "rb") as fh:
        size = fh.seek(0, 2)
        fh.seek(max(0, size - _TAIL_BYTES))
        tail = fh.read()
    lines = tail.splitlines()
    blank_after = 0  # blank lines after the last row: rows of nulls to polars
    while lines and not lines[-1].strip():
        lines.pop()
        blank_after += 1
    if not lines or (len(lines) == 1 and size > len(tail)) or lines[-1].count(b'"') % 2:
        return None  # a last row longer than the window, or inside a quoted field
    fields = _count(lines[-1], separator)
    if fields >= n_fields:
        return None
    # only a short last row after a full one is a cut: in a ragged file (a header with a
    # trailing comma, an optional last column every row leaves out) every row is short
    if len(lines) < 2 or lines[-2].count(b'"') % 2 or _count(lines[-2], separator) < n_fields:
        return None
    return n_rows - blank_after - 1, (
        f"the last row has {fields} of the header's {n_fields} fields: the file looks cut "
        "short (a copy or download that ended early?); remove that row to read the rest"
    )


def short_row(path: str | Path, df: pl.DataFrame, separator: str = ",") -> RowMisfit | None:
    """The first row of ``df`` (polars' read of ``path``) that lacks a field other rows fill.

    polars pads a row with fewer fields than the header with nulls, so a row that left out a
    field (or the first half of a row broken over two lines) reads as a row of empty cells at
    its end: an ``x`` of ``3`` where ``3.5`` was meant to follow, an agent type that is
    silently ``unknown``. A row is short here when it has fewer fields than the position of
    the last column that any row fills: a table whose rows all leave out the same trailing
    columns (a header with a trailing comma, an optional last column no row writes) is
    ragged, not damaged, and reads as before. A blank line (a row of nulls to polars, no
    sample) is no short row.

    Cost: where the last filled column has no empty cell (the usual table) one null count;
    otherwise one vectorised pass over the file's bytes.
    """
    if df.height == 0 or df.width < 2:
        return None
    nulls = df.null_count().row(0)
    filled = [i for i, n in enumerate(nulls) if n < df.height]
    if not filled or filled[-1] == 0:
        return None
    last = filled[-1]  # a row with fewer than last + 1 fields lacks a field others fill
    if nulls[last] == 0:
        return None  # every row fills it: none is short (the usual table)
    cols = df.columns
    # the rows without it, each with its last filled column (none: a blank line, no sample)
    filled_up_to = pl.max_horizontal(
        pl.when(pl.col(c).is_not_null()).then(pl.lit(i)) for i, c in enumerate(cols[:last])
    )
    rows = (
        df.select(
            pl.int_range(pl.len(), dtype=pl.Int64).alias("row"),
            filled_up_to.cast(pl.Int64).alias("j"),
            pl.col(cols[last]).is_null().alias("without"),
        )
        .filter(pl.col("without") & pl.col("j").is_not_null())
        .drop("without")
    )
    if rows.height == 0:
        return None
    found = _first_short(
        Path(path),
        df.height,
        rows.get_column("row").to_numpy(),
        rows.get_column("j").to_numpy(),
        last,
        separator,
    )
    if found is None:
        return None
    row, k = found
    header = df.columns
    missing = [c.strip() or f"field {i + 1} (no name)" for i, c in enumerate(header) if i >= k]
    return RowMisfit(
        row,
        next((c.strip() for c in header[k:] if c.strip()), None),
        f"the row has {k} of the header's {len(header)} fields, without "
        f"{', '.join(missing[:4])}{', …' if len(missing) > 4 else ''} (a field left out, or "
        "a row broken over two lines?): fix or remove the row",
    )


#: polars' error for a row longer than the header (it names no row).
MORE_FIELDS = "more fields"


def row_too_long(exc: BaseException, path: str | Path) -> RowMisfit | None:
    """The row longer than the header that polars' read error ``exc`` is about, or None (not
    that error, or no such row found)."""
    return long_row(path) if MORE_FIELDS in str(exc) else None


def row_too_short(path: str | Path, df: pl.DataFrame, n_fields: int) -> RowMisfit | None:
    """The first row with fewer fields than the header's ``n_fields``, which polars padded
    with nulls in ``df``: a cut last row (``cut_last_row``) or a short one inside
    (``short_row``), whichever comes first; None if there is none."""
    short = short_row(path, df)
    cut = cut_last_row(path, n_fields, df.height)
    if cut is not None and (short is None or short.row >= cut[0]):
        return RowMisfit(cut[0], None, cut[1])
    return short


def long_row(path: str | Path, separator: str = ",") -> RowMisfit | None:
    """The first row with more fields than the header; ``None`` if there is none.

    For the error polars gives such a row ("found more fields than defined in 'Schema'"),
    which names no row: called only once a read has failed with it (one pass over the
    file's bytes, or ``csv``'s parse where the file holds a quote).
    """
    path = Path(path)
    data = path.read_bytes()
    if not data:
        return None
    if b'"' in data:  # quoted fields may hold separators and line breaks: parse them
        counts = _record_field_counts(path, separator)
        n = counts[0]
        longer = [i for i, k in enumerate(counts) if k > n]
        if not longer:
            return None
        row, k = longer[0] - 1, counts[longer[0]]
    else:
        lines = _line_field_counts(data, separator)
        n = int(lines[0])
        longer_at = np.flatnonzero(lines > n)
        if longer_at.size == 0:
            return None
        row, k = int(longer_at[0]) - 1, int(lines[longer_at[0]])
    extra = f"field {n + 1} has" if k == n + 1 else f"fields {n + 1}-{k} have"
    return RowMisfit(
        row,
        None,
        f"the row has {k} fields and the header {n}: {extra} no column (a separator too "
        "many, or two rows run together?): fix or remove the row",
    )


def _count(line: bytes, separator: str) -> int:
    """A line's fields (0 for a blank line), as ``csv`` parses them."""
    text = line.decode("utf-8", errors="replace").rstrip("\r\n")
    if not text.strip():
        return 0
    return len(next(csv.reader([text], delimiter=separator), []))


def _line_field_counts(data: bytes, separator: str) -> np.ndarray:
    """Each line's field count: its separators + 1 (quotes not minded)."""
    buf = np.frombuffer(data, np.uint8)
    starts = np.concatenate(([0], np.flatnonzero(buf == 10) + 1))
    if starts[-1] == buf.size:  # a final line break ends the last line: no line after it
        starts = starts[:-1]
    # every line holds at least one byte (its line break, or the last line's text), so the
    # segments of reduceat are never empty
    return np.add.reduceat(buf == ord(separator), starts, dtype=np.int64) + 1


def _first_short(
    path: Path, n_rows: int, rows: np.ndarray, j: np.ndarray, last: int, separator: str
) -> tuple[int, int] | None:
    """The first of data rows ``rows`` with fewer than ``last + 1`` fields, and its count.

    ``j`` is each row's last filled column (polars'). The fields after it are empty (polars
    reads an empty field as null, a quoted ``""`` as an empty string), so a line ends in as
    many separators as it has fields after ``j``, and its count is ``j + 1`` + that run, read
    at each line's end: one pass over the file for its line breaks (mapped, not copied),
    then a look at the last bytes of each row's line. A line found short is parsed with
    ``csv`` to be sure (a line of spaces is no row). Where the lines are not in step with
    polars' rows (a quoted field over several lines), ``csv`` parses the whole file.
    """
    if path.stat().st_size == 0:
        return None
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        spans = _short_looking_lines(mm, n_rows, rows, j, last, ord(separator))
        if spans is not None:
            for i, a, b in spans:
                if 0 < (k := _count(mm[a:b], separator)) <= last:
                    return int(rows[i]), k
            return None
    records = _record_field_counts(path, separator)
    if len(records) - 1 != n_rows:
        return None  # polars and csv disagree on the records: no row to name
    for r in rows:
        if 0 < (k := records[r + 1]) <= last:
            return int(r), k
    return None


def _short_looking_lines(
    mm: mmap.mmap, n_rows: int, rows: np.ndarray, j: np.ndarray, last: int, sep: int
) -> list[tuple[int, int, int]] | None:
    """``(index into rows, start, end)`` of each line that looks short by its trailing
    separators, in order; ``None`` where the file's lines are not in step with the rows."""
    buf = np.frombuffer(mm, np.uint8)
    try:
        ends = np.flatnonzero(buf == 10)  # each line's line break
        if buf[-1] != 10:
            ends = np.append(ends, buf.size)  # a last line without one
        if ends.size - 1 != n_rows:
            return None
        end = ends[rows + 1]  # the header is line 0
        end = end - (buf[end - 1] == 13)  # a CRLF line's text ends before its CR
        # the run of separators at each line's end, as far as the row needs it (the line
        # break before the line stops it)
        run = np.zeros(rows.size, np.int64)
        alive = np.ones(rows.size, bool)
        for back in range(1, int((last - j).max()) + 1):
            alive &= buf[end - back] == sep
            run += alive
        start = ends[rows] + 1
        return [(int(i), int(start[i]), int(end[i])) for i in np.flatnonzero(j + 1 + run <= last)]
    finally:
        del buf  # (the map cannot close while an array looks at it)


def _record_field_counts(path: Path, separator: str) -> list[int]:
    """Each record's field count as ``csv`` parses the file (header first; 0 for a blank
    line): the slow path, for quoted fields that hold line breaks."""
    with open(path, encoding="utf-8", errors="replace", newline="") as fh:
        return [
            0 if len(rec) == 1 and rec[0] and not rec[0].strip() else len(rec)  # (spaces: blank)
            for rec in csv.reader(fh, delimiter=separator)
        ]
