"""The seqlock of the shared-memory slots: a reader in another process never keeps a half-written slot (a real
writer process, so an integration test)."""

from __future__ import annotations

import multiprocessing as mp
import time
from multiprocessing import shared_memory

import numpy as np

from experiment.rt.seqlock import Seqlock

N = 64  # values per write: one write is many stores, so a torn copy would show


def _writer(name: str, seconds: float) -> None:
    shm = shared_memory.SharedMemory(name=name)
    a = np.ndarray((N + 1,), dtype=np.float64, buffer=shm.buf)
    lock = Seqlock(a)
    end = time.monotonic() + seconds
    k = 0.0
    while time.monotonic() < end:
        k += 1.0
        b = lock.begin()
        for i in range(1, N + 1):  # element by element, as slowly as a tick writes its fields
            b[i] = k
        lock.end()
        time.sleep(2e-5)  # a gap between writes, as between ticks: a reader then also finds closed windows
    del a, b, lock
    shm.close()


def test_a_reader_in_another_process_never_keeps_a_torn_write() -> None:
    shm = shared_memory.SharedMemory(create=True, size=8 * (N + 1))
    try:
        a = np.ndarray((N + 1,), dtype=np.float64, buffer=shm.buf)
        a[:] = 0.0
        lock = Seqlock(a)
        copy = np.zeros(N + 1)

        def take(slot: np.ndarray) -> float:
            copy[:] = slot
            return float(copy[1])

        proc = mp.get_context("spawn").Process(target=_writer, args=(shm.name, 1.5))
        proc.start()
        kept = busy = torn = 0
        seen: set[float] = set()
        end = time.monotonic() + 30.0
        while proc.is_alive() and time.monotonic() < end:
            got = lock.read(take, retries=1)
            if got is None:
                busy += 1
                continue
            counter, first = got
            kept += 1
            torn += int(not np.all(copy[1:] == first))
            assert counter % 2 == 0
            seen.add(first)
        proc.join(10)
        assert proc.exitcode == 0
        assert torn == 0, f"{torn} torn copies kept of {kept}"
        assert kept > 100 and len(seen) > 10, (kept, len(seen), busy)  # the writer really wrote meanwhile
        del a, lock
    finally:
        shm.close()
        shm.unlink()


def test_counter_is_odd_only_while_a_write_is_open() -> None:
    a = np.zeros(3)
    lock = Seqlock(a)
    assert lock.counter == 0.0
    lock.begin()[1] = 5.0
    assert lock.counter == 1.0 and lock.read(lambda s: s[1], retries=3) is None  # open: no copy kept
    lock.end()
    assert lock.read(lambda s: float(s[1])) == (2.0, 5.0)
