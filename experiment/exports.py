"""Lazy public names of a package (PEP 562): a package ``__init__`` lists what it exports and where it lives, and
the module is imported only when a name is first used (no import cycles, no cost for ``import experiment.x``)."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy(package: str, names: dict[str, str]) -> Callable[[str], Any]:
    """A module ``__getattr__`` for ``package`` serving ``names`` (public name -> module that defines it)."""

    def getattr_(name: str) -> Any:
        if name in names:
            return getattr(importlib.import_module(names[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return getattr_
