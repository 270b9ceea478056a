"""Names of the platform's shared-memory blocks: ``phri_<creator pid>_<random>`` (``/dev/shm/phri_*``).

Every block the platform creates (the loop's shared state, the emulated device's status and fault switches) is
named here, so that whoever starts next can release the blocks of a creator that died without cleaning up (a
SIGKILL of the whole process group leaves nobody to do it): :func:`release_stale`.

Every block is opened with :func:`open_block` and unlinked with :func:`unlink_block`: the platform releases its
blocks itself (the owner on close, :func:`release_stale` those of a dead creator), so multiprocessing's resource
tracker is told to forget each one at once. Python 3.11's tracker also records every *attach* (cpython
gh-82300) and, at the end of the program, unlinks whatever a killed process had registered; the blocks
:func:`release_stale` had already removed then came back as "leaked shared_memory objects ... No such file"
warnings at the end of ``phri bench faults``.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from multiprocessing import resource_tracker, shared_memory
from pathlib import Path

PREFIX = "phri_"
SHM_DIR = Path("/dev/shm")


def block_name() -> str:
    """A fresh block name for the calling process: ``phri_<pid>_<8 hex digits>``."""
    return f"{PREFIX}{os.getpid()}_{secrets.token_hex(4)}"


def open_block(name: str | None = None, size: int = 0) -> shared_memory.SharedMemory:
    """A new block of ``size`` bytes under a fresh :func:`block_name` (``name`` None), or the existing block
    ``name``; not tracked by the resource tracker (see the module doc)."""
    create = name is None
    shm = shared_memory.SharedMemory(name=block_name() if create else name, create=create, size=size if create else 0)
    resource_tracker.unregister("/" + shm.name, "shared_memory")  # the tracker's name: the POSIX one, "/" + name
    return shm


def unlink_block(name: str, shm_dir: Path = SHM_DIR) -> None:
    """Remove block ``name`` (its mappings stay valid until closed); one already gone is fine."""
    with contextlib.suppress(FileNotFoundError):
        (shm_dir / name).unlink()


def creator_pid(name: str) -> int | None:
    """The pid encoded in a block name ``phri_<pid>_<random>`` (None for any other name)."""
    parts = name.split("_")
    if len(parts) != 3 or parts[0] + "_" != PREFIX or not parts[1].isdigit():
        return None
    return int(parts[1])


def proc_stat(pid: int) -> list[str] | None:
    """The fields of ``/proc/<pid>/stat`` after the command name, or None when there is no such process: field k
    of proc(5) is index k - 3 (``[0]`` the state, ``[2]`` the process group, ``[11]`` utime in clock ticks)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[-1].split()


def pid_alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie counts as gone)."""
    fields = proc_stat(pid)
    return fields is not None and fields[0] not in ("Z", "X")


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
