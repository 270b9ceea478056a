"""Where the shipped data folders are: ``protocols/`` and ``questionnaires/`` (YAML, never code).

One resolver, :func:`data_dir`, in this order:

1. the user's own folder: environment ``PHRI_PROTOCOLS_DIR`` / ``PHRI_QUESTIONNAIRES_DIR``;
2. a checkout (a clone, or an editable ``pip install -e .``): the folder beside the imported ``experiment``
   package, when that folder holds ``pyproject.toml``;
3. an installed wheel (``pip install .``): the wheel's data files, ``<prefix>/share/phri-platform/<name>``
   (``[tool.setuptools.data-files]`` in ``pyproject.toml``), under ``sys.prefix`` or the user base.

:func:`shipped_protocol` finds a protocol by a path that does not exist where it is given, relative to the
protocols folder (``exp2.yaml``, ``protocols/exp2.yaml``), so ``phri check protocols/exp2.yaml`` works from any
directory of an installed copy.
"""

from __future__ import annotations

import os
import site
import sys
from pathlib import Path

NAMES = ("protocols", "questionnaires")
SHARE = Path("share") / "phri-platform"
CHECKOUT = Path(__file__).resolve().parent.parent  # the folder the experiment package was imported from


def candidates(name: str) -> list[Path]:
    """The folders :func:`data_dir` tries for ``name`` (``protocols`` | ``questionnaires``), in order."""
    if name not in NAMES:
        raise ValueError(f"unknown data folder {name!r} (one of {', '.join(NAMES)})")
    out = []
    env = os.environ.get(f"PHRI_{name.upper()}_DIR")
    if env:
        out.append(Path(env))
    if (CHECKOUT / "pyproject.toml").is_file():
        out.append(CHECKOUT / name)
    for base in (sys.prefix, sys.base_prefix, site.getuserbase()):
        out.append(Path(base) / SHARE / name)
    return out


def data_dir(name: str) -> Path:
    """The first existing folder of :func:`candidates` (the first candidate if none exists, so that a missing
    file's error names where it was looked for)."""
    cands = candidates(name)
    return next((p for p in cands if p.is_dir()), cands[0])


def shipped_protocol(path: Path | str) -> Path:
    """``path`` itself if it exists or is absolute; else the same relative path inside the protocols folder
    (a leading ``protocols/`` dropped); else ``path`` unchanged (its read error names it)."""
    path = Path(path)
    if path.exists() or path.is_absolute():
        return path
    rel = Path(*path.parts[1:]) if path.parts and path.parts[0] == "protocols" else path
    found = data_dir("protocols") / rel
    return found if found.is_file() else path
