"""``njit`` for the project's kernels: numba's, with a cache that works in read-only installs.

Every kernel is compiled with ``cache=True``. numba keeps that cache beside the source
(``__pycache__``) or, where the package's folder is read-only, in the user-wide cache
(``$XDG_CACHE_HOME/numba``, else ``~/.cache/numba``). Where both are read-only (a container
with a read-only root file system, a package on a read-only mount) numba raises
``RuntimeError: cannot cache function …: no locator available`` when the kernel is defined,
so the first command that needs a kernel failed. Here, in that case only, numba's cache folder
becomes one of the current user's own in the system's temporary folder
(``tempfile.gettempdir()/stylepredict-numba-<uid>``), for the whole process (numba has one
setting: other libraries' kernels defined later cache there too). Processes started later (Dask
workers) decide the same for themselves; the environment is not touched (numba re-reads all of
its settings when ``NUMBA_*`` variables change, which would undo settings made in code).

The folder is used only if it is a real folder (not a link) owned by the user, readable and
writable by the user and by nobody else, in a temporary folder that others cannot write to or
that has the sticky bit: numba's cache files are pickles, and a folder another user could write
to (or swap for a link) could hand us theirs. Otherwise the import fails with one line that
says what to set (``NUMBA_CACHE_DIR``). An explicit ``NUMBA_CACHE_DIR`` is always left alone.
Tested with read-only bind mounts in ``tests/reliability/test_numba_cache.py``.
"""

from __future__ import annotations

import functools
import inspect
import os
import stat
import tempfile
from collections.abc import Callable
from typing import Any, TypeVar, overload

import numba
from numba.core import caching, config

__all__ = ["cache_folder", "njit"]

F = TypeVar("F", bound=Callable[..., Any])


def _probe() -> None:
    """A function for numba's locators to place (they read only its first line number)."""


def _own_private_folder(path: str) -> bool:
    """``path`` is a folder, not a link, the user's own (read, write, enter), writable by
    nobody else, in a folder that others cannot write to or that has the sticky bit (so that
    nobody else can swap it for a link)."""
    try:
        st = os.lstat(path)
        parent = os.stat(os.path.dirname(path))
    except OSError:
        return False
    others_write = stat.S_IWGRP | stat.S_IWOTH
    return (
        stat.S_ISDIR(st.st_mode)
        and st.st_uid == os.getuid()
        and st.st_mode & stat.S_IRWXU == stat.S_IRWXU
        and not st.st_mode & others_write
        and (not parent.st_mode & others_write or bool(parent.st_mode & stat.S_ISVTX))
    )


@functools.cache
def cache_folder(source: str) -> str | None:
    """Make numba able to cache the kernels defined in ``source`` (a module's file).

    Returns:
        The folder set as numba's cache folder, or None where numba's own locators serve
        (``NUMBA_CACHE_DIR`` given, a writable ``__pycache__`` or user-wide cache, a source
        that is not a file).

    Raises:
        RuntimeError: numba has no place for the cache and no private temporary folder can
            be made (one line, with what to set).
    """
    settings = vars(config)  # numba sets its config's names at run time, from the environment
    if settings.get("CACHE_DIR") or not os.path.isfile(source):
        return None
    for locator in (caching.InTreeCacheLocator, caching.UserWideCacheLocator):
        # numba's own test, in numba's order: the folder can be made and written to
        if locator.from_function(_probe, source) is not None:  # type: ignore[no-untyped-call]
            return None
    folder = f"stylepredict-numba-{os.getuid()}"
    try:
        folder = os.path.join(tempfile.gettempdir(), folder)
        os.makedirs(folder, mode=0o700, exist_ok=True)
    except OSError as exc:
        why = f"it cannot be made ({exc})"
    else:
        why = "it is not a private folder of this user's (or its parent lets others swap it)"
        if _own_private_folder(folder):
            settings["CACHE_DIR"] = folder
            return folder
    raise RuntimeError(
        f"numba cannot cache the kernels of {source}: its folder and the user-wide cache "
        f"are read-only, and the fallback {folder} is refused: {why}; set NUMBA_CACHE_DIR "
        "to a folder only you can write to"
    )


@overload
def njit(func: F, /) -> F: ...


@overload
def njit(**options: Any) -> Callable[[F], F]: ...


def njit(func: F | None = None, /, **options: Any) -> F | Callable[[F], F]:
    """``numba.njit``; with ``cache=True`` it first makes sure the cache has a place
    (:func:`cache_folder`). Used as ``@njit(cache=True, nogil=True)`` or ``@njit``. To the
    type checker a kernel keeps its Python signature."""

    def decorate(f: F) -> F:
        if options.get("cache"):
            cache_folder(inspect.getfile(f))
        compiled: F = numba.njit(**options)(f)
        return compiled

    return decorate if func is None else decorate(func)
