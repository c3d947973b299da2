"""Make a module callable, so ``stylepredict.centrality(tracks)`` and
``stylepredict.centrality.centrality`` (or ``from stylepredict.centrality import ...``) both work.

The issue's API asks for functions named like their modules at the package root; binding the
function over the submodule attribute would break ``import stylepredict.features`` for every
other caller, so the module itself answers the call instead.
"""

from __future__ import annotations

import sys
import types
from typing import Any


def make_callable(module_name: str, function_name: str) -> None:
    """Let calling the module ``module_name`` call its function ``function_name``."""
    module = sys.modules[module_name]

    class _CallableModule(types.ModuleType):
        def __call__(self, *args: Any, **kwargs: Any) -> Any:
            return getattr(self, function_name)(*args, **kwargs)

    module.__class__ = _CallableModule
