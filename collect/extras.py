"""The optional extras (``pip install -e '.[viz]'``, ``'.[hf]'``): imported only by the modules
that need them, and only when called, so the core install and ``make collect`` never need them."""
from __future__ import annotations

import importlib
from types import ModuleType


class MissingExtra(ImportError):
    """An optional dependency is not installed (the message says which extra installs it)."""


def require(module: str, package: str, extra: str) -> ModuleType:
    """Import `module` (from PyPI's `package`) or raise MissingExtra naming the extra."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtra(f"{package} is not installed ({exc}): pip install -e '.[{extra}]'") from None
