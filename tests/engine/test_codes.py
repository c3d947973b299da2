"""``tracks._codes``: id columns numbered by hashing, against polars' own grouping."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from stylepredict.tracks import _codes
from stylepredict.tracks._codes import first_appearance_codes, lex_codes


def _column(seed: int, n: int, k: int) -> pl.Series:
    rng = np.random.default_rng(seed)
    words = [f"agent_{i}" for i in range(k)] + [" ", "", "é", "agent_1\x00x"]
    values: list[str | None] = [words[i] for i in rng.integers(0, len(words), n)]
    for i in rng.integers(0, n, max(1, n // 50)):
        values[i] = None
    return pl.Series(values, dtype=pl.String)


def _reference(s: pl.Series) -> tuple[list[int], list[int]]:
    """Codes in order of first appearance and the first rows, by polars' group_by."""
    frame = s.to_frame("v").with_row_index("row")
    firsts = frame.group_by("v", maintain_order=True).agg(pl.col("row").first())
    code_of = dict(zip(firsts["v"].to_list(), range(firsts.height), strict=True))
    return [code_of[v] for v in s.to_list()], firsts["row"].to_list()


@pytest.mark.parametrize(("n", "k"), [(1, 1), (7, 3), (5000, 40), (60_000, 3000)])
def test_codes_number_values_in_order_of_first_appearance(n: int, k: int) -> None:
    s = _column(n, n, k)
    codes, first = first_appearance_codes(s)
    ref_codes, ref_first = _reference(s)
    assert codes.tolist() == ref_codes
    assert first.tolist() == ref_first


def test_lex_codes_sort_as_polars_sorts() -> None:
    s = _column(3, 4000, 300)
    ranks = lex_codes(s)
    # equal values share a rank, and ordering by rank is polars' sort (nulls first)
    assert pl.Series(ranks).n_unique() == s.n_unique()
    assert s.gather(pl.Series(np.argsort(ranks, kind="stable"))).to_list() == s.sort().to_list()
    assert (ranks[s.is_null().to_numpy()] == -1).all()


def test_a_hash_collision_falls_back_to_arrow(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every value given one hash: the kernel sees one value, ``n_unique`` more, so the codes
    come from Arrow's dictionary, still right."""
    s = _column(4, 3000, 25)
    monkeypatch.setattr(
        pl.Series, "hash", lambda self, *a, **k: pl.Series(np.zeros(self.len(), np.uint64))
    )
    assert _codes._number_hashes(s.hash().to_numpy())[1].size == 1
    codes, first = first_appearance_codes(s)
    ref_codes, ref_first = _reference(s)
    assert codes.tolist() == ref_codes
    assert first.tolist() == ref_first


def test_an_empty_column() -> None:
    codes, first = first_appearance_codes(pl.Series([], dtype=pl.String))
    assert codes.size == first.size == 0
    assert lex_codes(pl.Series([], dtype=pl.String)).size == 0


def test_the_fallback_takes_categorical_ids_with_nulls(monkeypatch: pytest.MonkeyPatch) -> None:
    s = _column(5, 500, 10).cast(pl.Categorical)
    monkeypatch.setattr(
        pl.Series, "hash", lambda self, *a, **k: pl.Series(np.zeros(self.len(), np.uint64))
    )
    codes, first = first_appearance_codes(s)
    ref_codes, ref_first = _reference(s.cast(pl.String))
    assert codes.tolist() == ref_codes and first.tolist() == ref_first


def test_lex_codes_of_numbers_sort_numerically() -> None:
    s = pl.Series([10, 9, 1, None, 10, 2])
    assert lex_codes(s).tolist() == [3, 2, 0, -1, 3, 1]
