"""Optional compiled (numba) kernel modules, imported once on first use.

Every compiled path in the package has a numpy/torch twin that runs where numba is not installed; the environment
variable ``INTERPRIOR_NO_NUMBA`` (any non-empty value) turns the compiled paths that honour it off, e.g. to compare
the two in tests.
"""

from __future__ import annotations

import importlib
import os
from functools import cache
from types import ModuleType

NO_NUMBA_ENV = "INTERPRIOR_NO_NUMBA"


@cache
def _import(name: str) -> ModuleType | None:
    try:
        return importlib.import_module(name)
    except ImportError:  # numba missing: the caller's fallback path
        return None


def optional_module(name: str, honour_env: bool = True) -> ModuleType | None:
    """The compiled module ``name`` (dotted), or None when numba is not installed or (``honour_env``) the
    ``INTERPRIOR_NO_NUMBA`` environment variable is set (read on every call; the import happens once)."""
    if honour_env and os.environ.get(NO_NUMBA_ENV):
        return None
    return _import(name)
