"""apply_realtime reports what it could not do instead of raising (no process-wide changes made here)."""

from __future__ import annotations

import gc
import os
import threading

from experiment.rt.realtime import apply_realtime, fifo_priority, gc_pause


def test_fallback_is_reported_not_raised():
    before = os.sched_getscheduler(0)
    rep = apply_realtime(priority=10_000, cpu=None, lock_memory=False, blas_threads=1, freeze_gc=False)
    assert os.sched_getscheduler(0) == before
    assert any(f.startswith("SCHED_FIFO (") for f in rep.failed) and not rep.ok
    assert "NOT applied: SCHED_FIFO" in str(rep)
    assert "BLAS threads=1" in rep.applied and os.environ["OPENBLAS_NUM_THREADS"] == "1"


def test_gc_pause_disables_then_refreezes():
    assert gc.isenabled()
    with gc_pause():
        assert not gc.isenabled()
    assert gc.isenabled() and gc.get_freeze_count() > 0
    gc.unfreeze()


def test_fifo_priority_is_scoped_to_the_block_and_inherited_by_new_threads():
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    seen: list[int] = []
    with fifo_priority(7) as applied:
        if applied:  # root / CAP_SYS_NICE (this machine); elsewhere nothing changes and the block still runs
            assert os.sched_getscheduler(0) == os.SCHED_FIFO and os.sched_getparam(0).sched_priority == 7
        t = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(0)))
        t.start()
        t.join()
    assert seen == [os.SCHED_FIFO if applied else before[0]]
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
    with fifo_priority(10_000) as applied:  # an invalid priority: reported as not applied, never raised
        assert applied is False
    assert os.sched_getscheduler(0) == before[0]
