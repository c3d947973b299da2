"""Integer codes of an id column (agent or episode ids), fast.

Every stage at the tracks boundary groups rows by their string ids: the stamp check of an
ingest, the plausibility check and the validation before resampling. polars' categorical cast
and Arrow's dictionary encoding cost 1.4–1.8 ms per 75,000 rows, each time. Here polars hashes
the strings (0.15 ms), a numba kernel numbers the distinct hashes in order of first appearance
(an open-addressing table), and ``n_unique`` proves that no two distinct strings share a hash
(more distinct strings than hashes would mean they did; then the codes come from polars'
categorical cast instead). A null is a value of its own, as in polars' ``unique``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import polars as pl

from stylepredict._numba import njit

__all__ = ["Codes", "first_appearance_codes", "lex_codes"]


class Codes(NamedTuple):
    """``codes[i]``: the number of row i's value, 0, 1, … in order of first appearance;
    ``first[c]``: the first row holding value c (so ``series.gather(first)`` are the values)."""

    codes: np.ndarray
    first: np.ndarray


@njit(cache=True, nogil=True)
def _slot(v: np.uint64, mask: int) -> np.int64:
    return np.int64(v & np.uint64(mask))  # polars' hashes are well mixed: their low bits will do


@njit(cache=True, nogil=True)
def _number_hashes(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Codes of the distinct values of ``h`` (uint64) in order of first appearance, and the
    first row of each: an open-addressing table (linear probing) that doubles at half load."""
    n = h.size
    size = 1024
    keys = np.zeros(size, np.uint64)
    vals = np.full(size, -1, np.int64)
    codes = np.empty(n, np.int64)
    first = np.empty(n, np.int64)
    k = 0
    for i in range(n):
        if 2 * (k + 1) > size:  # one more value might not fit: double, re-insert
            size *= 2
            keys = np.zeros(size, np.uint64)
            vals = np.full(size, -1, np.int64)
            for c in range(k):
                s = _slot(h[first[c]], size - 1)
                while vals[s] >= 0:
                    s = (s + 1) & (size - 1)
                keys[s] = h[first[c]]
                vals[s] = c
        v = h[i]
        s = _slot(v, size - 1)
        while vals[s] >= 0 and keys[s] != v:
            s = (s + 1) & (size - 1)
        if vals[s] < 0:
            keys[s] = v
            vals[s] = k
            first[k] = i
            k += 1
        codes[i] = vals[s]
    return codes, first[:k]


def first_appearance_codes(s: pl.Series) -> Codes:
    """The codes of ``s``'s values (nulls one value) in order of first appearance."""
    if s.len() == 0:
        return Codes(np.zeros(0, np.int64), np.zeros(0, np.int64))
    codes, first = _number_hashes(s.hash().to_numpy())
    if first.size == s.n_unique():
        return Codes(codes, first)
    # two distinct values share a 64-bit hash (never seen; correct all the same): Arrow's
    # dictionary, which numbers values in order of first appearance too
    import pyarrow.compute as pc

    values = s.cast(pl.String).to_arrow()  # (a categorical's own dictionary would stay)
    index = pc.dictionary_encode(values, null_encoding="encode").indices.to_numpy()
    _values, first = np.unique(index, return_index=True)
    return Codes(index.astype(np.int64), first.astype(np.int64))


def lex_codes(s: pl.Series) -> np.ndarray:
    """Integer codes of a column that sort as polars sorts the column (nulls first, -1):
    the distinct values are sorted (strings in byte order, as polars sorts them; other types
    by polars' own sort) and every row gets its value's rank."""
    import pyarrow.compute as pc

    if s.len() == 0:
        return np.zeros(0, dtype=np.int64)
    codes, first = first_appearance_codes(s)
    values = s.gather(pl.Series(first))
    null = values.is_null().to_numpy()
    rank = np.full(first.size, -1, np.int64)
    valid = np.flatnonzero(~null)
    kept = values.filter(~pl.Series(null))
    if kept.dtype == pl.String:
        order = pc.array_sort_indices(kept.to_arrow()).to_numpy()
    else:
        order = kept.arg_sort().to_numpy()
    rank[valid[order]] = np.arange(valid.size)
    return np.asarray(rank[codes])
