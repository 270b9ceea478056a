"""A seqlock over a float64 array in shared memory: one writer that never waits, readers that retry.

Element 0 is the counter. The writer makes it odd (:meth:`Seqlock.begin`), writes, then makes it even
(:meth:`Seqlock.end`); a reader (:meth:`Seqlock.read`) copies what it needs and keeps the copy only if the
counter was even and did not change meanwhile. No system call, no lock: the 1 kHz loop publishes its state with it
(:class:`~experiment.rt.shared_state.SharedState`) and hands the MPC state over and takes the result back with it
(:mod:`experiment.rt.solver_process`). One writer per seqlock; the counter is a float64, exact up to 2**53.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import numpy as np

T = TypeVar("T")


class Seqlock:
    """The seqlock whose counter is ``a[0]``; ``a`` is the whole guarded slot (a view into shared memory)."""

    __slots__ = ("a",)

    def __init__(self, a: np.ndarray) -> None:
        self.a = a

    def begin(self) -> np.ndarray:
        """Writer: open a write (the counter odd); returns the slot to fill."""
        self.a[0] += 1.0
        return self.a

    def end(self) -> None:
        """Writer: close the write (the counter even)."""
        self.a[0] += 1.0

    @property
    def counter(self) -> float:
        """The counter now (odd while a write is open)."""
        return float(self.a[0])

    def read(self, copy: Callable[[np.ndarray], T], retries: int = 100) -> tuple[float, T] | None:
        """Reader: ``copy(slot)`` taken while no write was open and none began meanwhile, with the counter it was
        taken at; None if the writer kept the slot busy for ``retries`` tries. ``copy`` must only read."""
        a = self.a
        for _ in range(retries):
            s1 = a[0]
            if int(s1) % 2:
                continue
            out = copy(a)
            if a[0] == s1:
                return float(s1), out
        return None
