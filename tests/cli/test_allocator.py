"""The CLI's process keeps freed memory for reuse (``stylepredict._allocator``).

Observed, not assumed (``malloc_probe``): in a fresh process, 16 MiB are allocated, touched
and freed, and the process's resident memory is read before and after the free. With glibc's
defaults that block is mapped for itself and returned at once; after ``stylepredict.cli.main``
has run (the console script's function) it stays resident for the next array. Where the user
chose malloc settings, or ``STYLEPREDICT_MALLOC=default``, nothing is changed.
"""

from __future__ import annotations

from malloc_probe import glibc, kept_mb

from stylepredict._allocator import tune_allocator

CLI = 'from stylepredict.cli import main\nmain(["--version"])'


@glibc
def test_the_cli_process_keeps_a_freed_array_resident() -> None:
    assert kept_mb("") < 2  # control: glibc returns the block at once
    assert kept_mb(CLI) > 14


@glibc
def test_the_users_choice_is_left_alone() -> None:
    assert kept_mb(CLI, STYLEPREDICT_MALLOC="default") < 2
    assert kept_mb(CLI, MALLOC_ARENA_MAX="2") < 2


def test_the_reasons_it_gives() -> None:
    assert tune_allocator({"STYLEPREDICT_MALLOC": "default"}).startswith("left alone")
    assert "MALLOC_TOP_PAD_" in tune_allocator({"MALLOC_TOP_PAD_": "1"})
    assert "GLIBC_TUNABLES" in tune_allocator({"GLIBC_TUNABLES": "glibc.malloc.tcache_count=0"})
