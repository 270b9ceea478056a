"""Latest loop state in shared memory, for the display and the protocol process (one writer, many readers).

A flat float64 array in :mod:`multiprocessing.shared_memory` guarded by a :class:`~experiment.rt.seqlock.Seqlock`
(field ``seq``): the writer (the real-time loop) never waits for a reader, so no reader can delay a tick.

Blocks are named ``phri_<creator pid>_<random>`` (``/dev/shm/phri_*`` on Linux). The creator (the protocol process)
unlinks its block when it closes; the RT process unlinks it when it outlives its creator
(:meth:`SharedState.unlink`); and every new creator first removes the blocks whose creator is gone
(:func:`experiment.shm.release_stale`), which covers a SIGKILL of the whole process group (nobody left to clean up).
"""

from __future__ import annotations

import numpy as np

from experiment.rt.seqlock import Seqlock
from experiment.shm import PREFIX, SHM_DIR, creator_pid, open_block, pid_alive, release_stale, unlink_block

__all__ = ["FIELDS", "INDEX", "PREFIX", "SHM_DIR", "SharedState", "creator_pid", "pid_alive", "release_stale"]

FIELDS: tuple[str, ...] = (
    "seq",  # seqlock counter
    "t",  # loop time since condition start (s)
    "tick",  # tick index
    "px",
    "py",  # handle position (m)
    "vx",
    "vy",  # velocity (m/s)
    "fx",
    "fy",  # measured interaction force (N)
    "ux",
    "uy",  # force command sent (N)
    "status",  # Status flags of the device sample
    "fault",  # fault code (0 = none), see experiment.rt.supervisor
    "estop",  # 1 while the e-stop is latched
    "running",  # 1 while a condition runs
    "condition",  # condition index in the session order (-1 = none)
    "target",  # exp 2: index of the current target (-1 = none)
    "targets_done",  # exp 2: targets finished (hit or missed)
    "n_targets",  # exp 2: targets in this condition
    "feedback",  # exp 2: 0 none, 1 hit, 2 miss (of the last finished target)
    "feedback_t",  # time of that feedback (s)
    "late",  # late ticks so far in this condition
    "heartbeat",  # wall-clock time of the last write (time.monotonic())
)
INDEX: dict[str, int] = {name: i for i, name in enumerate(FIELDS)}


class SharedState:
    """Create (``create=True``, the loop) or attach to (readers) the named shared block."""

    def __init__(self, name: str | None = None, create: bool = False) -> None:
        size = len(FIELDS) * 8
        if create and name is not None:
            raise ValueError("a new shared state block takes a fresh name (name=None)")
        if create:
            release_stale()
        self.shm = open_block(None if create else name, size)
        self.owner = create
        self.a = np.ndarray((len(FIELDS),), dtype=np.float64, buffer=self.shm.buf)
        if create:
            self.a[:] = 0.0
            self.a[INDEX["condition"]] = -1
            self.a[INDEX["target"]] = -1
        self.lock = Seqlock(self.a)
        self._copy = np.zeros(len(FIELDS))

    @property
    def name(self) -> str:
        return self.shm.name

    def begin(self) -> memoryview:
        """Writer: open a write; returns the slot to fill (a float64 memoryview; use INDEX)."""
        return self.lock.begin()

    def end(self) -> None:
        """Writer: close the write."""
        self.lock.end()

    def snapshot(self, retries: int = 100) -> dict[str, float] | None:
        """Reader: a consistent copy as a dict, or None if the writer kept it busy for ``retries`` tries."""
        got = self.lock.read(self._take, retries)
        return None if got is None else dict(zip(FIELDS, self._copy.tolist(), strict=True))

    def _take(self, a: memoryview) -> None:
        self._copy[:] = a

    def close(self) -> None:
        del self.a, self.lock  # the block's exports, before it closes
        self.shm.close()
        if self.owner:
            self.unlink()

    def unlink(self) -> None:
        """Remove the block's name (mappings stay valid until closed); a block already gone is fine."""
        unlink_block(self.shm.name)
