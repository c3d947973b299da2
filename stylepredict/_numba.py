"""``njit`` for the project's kernels: numba's, with a cache that works in read-only installs.

Every kernel is compiled with ``cache=True``. numba keeps that cache beside the source
(``__pycache__``) or, where the package's folder is read-only, in the user-wide cache
(``$XDG_CACHE_HOME/numba``, else ``~/.cache/numba``). Where both are read-only (a container
with a read-only root file system, a package on a read-only mount) numba raises
``RuntimeError: cannot cache function …: no locator available`` when the kernel is defined,
so the first command that needs a kernel failed. Here, in that case only, the cache goes to a
folder of the current user's own in the system's temporary folder
(``$TMPDIR/stylepredict-numba-<uid>``), also named in ``NUMBA_CACHE_DIR`` for the processes this
one starts (Dask workers). That folder is used only if
it is a real folder (not a link) owned by the user and writable by nobody else: numba's cache
files are pickles, and a folder another user could write to could hand us theirs. An explicit
``NUMBA_CACHE_DIR`` is always left alone. Tested with read-only bind mounts in
``tests/reliability/test_numba_cache.py``.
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
    """``path`` is a folder, not a link, owned by this user, writable by nobody else."""
    try:
        st = os.lstat(path)
    except OSError:
        return False
    return (
        stat.S_ISDIR(st.st_mode)
        and st.st_uid == os.getuid()
        and not st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)
    )


@functools.cache
def cache_folder(source: str) -> str | None:
    """Make numba able to cache the kernels defined in ``source`` (a module's file).

    Returns:
        The folder set as numba's cache folder, or None where numba's own locators serve
        (``NUMBA_CACHE_DIR`` given, a writable ``__pycache__`` or user-wide cache) or no
        private temporary folder could be made (numba then raises its own error).
    """
    settings = vars(config)  # numba sets its config's names at run time, from the environment
    if settings.get("CACHE_DIR"):
        return None
    for locator in (caching.InTreeCacheLocator, caching.UserWideCacheLocator):
        # numba's own test, in numba's order: the folder can be made and written to
        if locator.from_function(_probe, source) is not None:  # type: ignore[no-untyped-call]
            return None
    folder = os.path.join(tempfile.gettempdir(), f"stylepredict-numba-{os.getuid()}")
    try:
        os.makedirs(folder, mode=0o700, exist_ok=True)
    except OSError:
        return None
    if not _own_private_folder(folder):
        return None
    settings["CACHE_DIR"] = folder
    os.environ["NUMBA_CACHE_DIR"] = folder
    return folder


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
