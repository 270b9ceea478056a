"""apply_realtime reports what it could not do instead of raising (no process-wide changes made here)."""

from __future__ import annotations

import gc
import os

from experiment.rt.realtime import apply_realtime, gc_pause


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
