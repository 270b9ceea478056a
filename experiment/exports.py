"""Lazy public names of a package (PEP 562): a package ``__init__`` lists what it exports and where it lives, and
the module is imported only when a name is first used (no import cycles, no cost for ``import experiment.x``)."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy(package: str, table: str) -> tuple[list[str], Callable[[str], Any]]:
    """``(__all__, __getattr__)`` for ``package`` from ``table``: one line per submodule, ``module: Name Name ...``
    (``module`` relative to ``package``)."""
    names: dict[str, str] = {}
    for line in filter(None, (ln.strip() for ln in table.splitlines())):
        module, _, listed = line.partition(":")
        for name in listed.split():
            names[name] = f"{package}.{module.strip()}"

    def getattr_(name: str) -> Any:
        if name in names:
            return getattr(importlib.import_module(names[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return list(names), getattr_
