"""Names of the platform's shared-memory blocks: ``phri_<creator pid>_<random>`` (``/dev/shm/phri_*``).

Every block the platform creates (the loop's shared state, the emulated device's status and fault switches) is
named here, so that whoever starts next can release the blocks of a creator that died without cleaning up (a
SIGKILL of the whole process group leaves nobody to do it): :func:`release_stale`.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

PREFIX = "phri_"
SHM_DIR = Path("/dev/shm")


def block_name() -> str:
    """A fresh block name for the calling process: ``phri_<pid>_<8 hex digits>``."""
    return f"{PREFIX}{os.getpid()}_{secrets.token_hex(4)}"


def creator_pid(name: str) -> int | None:
    """The pid encoded in a block name ``phri_<pid>_<random>`` (None for any other name)."""
    parts = name.split("_")
    if len(parts) != 3 or parts[0] + "_" != PREFIX or not parts[1].isdigit():
        return None
    return int(parts[1])


def pid_alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[-1].split()[0] not in ("Z", "X")


def release_stale(shm_dir: Path = SHM_DIR) -> list[str]:
    """Unlink every ``phri_*`` block whose creator process is gone; returns the names removed."""
    removed = []
    try:
        names = [p.name for p in shm_dir.iterdir() if p.name.startswith(PREFIX)]
    except OSError:
        return removed
    for name in names:
        pid = creator_pid(name)
        if pid is None or pid_alive(pid):
            continue
        try:
            (shm_dir / name).unlink()
            removed.append(name)
        except OSError:
            pass
    return removed
