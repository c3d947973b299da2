"""Lazy re-exports for a package's ``__init__`` (PEP 562).

A package that re-exports names from heavy submodules (numba kernels, scipy, scikit-learn)
would load them on ``import package``; with ``lazy_exports`` it loads each submodule on the
first lookup of one of its names, so a command line that only needs ``__version__``, or the
argument parser's own usage errors, answers at once. Type checkers read the names from an
``if TYPE_CHECKING:`` import block beside the table.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_exports(
    namespace: dict[str, Any], table: dict[str, tuple[str, str]]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of the module whose ``globals()`` is ``namespace``.

    ``table`` maps a public name to (module, attribute); a looked-up value is stored in
    ``namespace``, so later lookups do not come back here.
    """
    package = namespace["__name__"]

    def __getattr__(name: str) -> Any:
        try:
            module, attribute = table[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(module), attribute)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted({*namespace, *table})

    return __getattr__, __dir__
