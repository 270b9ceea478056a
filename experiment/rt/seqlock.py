"""A seqlock over a float64 array in shared memory: one writer that never waits, readers that retry.

Element 0 is the counter. The writer makes it odd (:meth:`Seqlock.begin`), writes, then makes it even
(:meth:`Seqlock.end`); a reader (:meth:`Seqlock.read`) copies what it needs and keeps the copy only if the
counter was even and did not change meanwhile. No system call, no lock: the 1 kHz loop publishes its state with it
(:class:`~experiment.rt.shared_state.SharedState`) and hands the MPC state over and takes the result back with it
(:mod:`experiment.rt.solver_process`). One writer per seqlock; the counter is a float64, exact up to 2**53.

The slot is handled as a ``memoryview`` of the float64s (format ``d``): an item read or write on it costs about
half of one on the numpy array and runs through far less code, which matters where the 1 kHz loop touches it
after sleeping (cold caches).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import numpy as np

T = TypeVar("T")


class Seqlock:
    """The seqlock whose counter is ``a[0]``; ``a`` is the whole guarded slot (a contiguous float64 view into shared
    memory), kept as a ``memoryview`` (``self.a``)."""

    __slots__ = ("a",)

    def __init__(self, a: np.ndarray) -> None:
        self.a = memoryview(a)
        if self.a.format != "d" or self.a.ndim != 1:
            raise ValueError(f"a seqlock's slot is a 1-D float64 array, got format {self.a.format!r}")

    def begin(self) -> memoryview:
        """Writer: open a write (the counter odd); returns the slot to fill."""
        self.a[0] += 1.0
        return self.a

    def end(self) -> None:
        """Writer: close the write (the counter even)."""
        self.a[0] += 1.0

    @property
    def counter(self) -> float:
        """The counter now (odd while a write is open)."""
        return self.a[0]

    def read(self, copy: Callable[[memoryview], T], retries: int = 100) -> tuple[float, T] | None:
        """Reader: ``copy(slot)`` taken while no write was open and none began meanwhile, with the counter it was
        taken at; None if the writer kept the slot busy for ``retries`` tries. ``copy`` must only read."""
        a = self.a
        for _ in range(retries):
            s1 = a[0]
            if s1 % 2.0:
                continue
            out = copy(a)
            if a[0] == s1:
                return s1, out
        return None
