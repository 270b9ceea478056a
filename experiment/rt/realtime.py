"""Make the current process fit for a 1 kHz loop, as far as the system permits, and say what could not be done.

Steps (each optional, each reported):

* ``SCHED_FIFO`` at ``priority`` (needs root or CAP_SYS_NICE / an rtprio rlimit). The kernel's RT throttling
  (``/proc/sys/kernel/sched_rt_runtime_us``) still leaves 5 % of each second to other tasks, so a runaway loop
  cannot freeze the machine;
* CPU pinning with ``sched_setaffinity`` (default: the last CPU, away from CPU 0 where most interrupts land);
* ``mlockall(MCL_CURRENT | MCL_FUTURE)`` so page faults cannot stall a tick;
* single-threaded BLAS/OpenMP via ``threadpoolctl`` (and the ``*_NUM_THREADS`` variables for libraries loaded
  later) so a numpy call inside the tick never wakes a thread pool;
* ``gc.collect(); gc.freeze()`` so the start-up objects are never scanned again; :func:`gc_pause` additionally
  disables the collector for the duration of a condition (the loop allocates no containers per tick);
* a CPU wake-up latency request of ``cpu_latency_us`` on ``/dev/cpu_dma_latency`` (the PM QoS request cyclictest
  makes; needs root), held for the life of the process (the kernel drops it when the file closes): the cpuidle
  driver then keeps the CPUs out of the idle states that take longer to leave. Without a cpuidle driver (VMs,
  :func:`experiment.rt.idle_poll.cpuidle_driver`) the request changes nothing; :mod:`experiment.rt.idle_poll`
  is the stand-in there.

:func:`apply_realtime` never raises for a permission problem: the returned :class:`RealtimeReport` lists what was
applied and what failed, and ``str(report)`` is the one-line note printed by the RT process and the benchmark.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os
import struct
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

_MCL_CURRENT, _MCL_FUTURE, _MCL_ONFAULT = 1, 2, 4
_BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")
_keep: list[Any] = []  # keeps the threadpoolctl limiter and the latency request alive for the life of the process
CPU_DMA_LATENCY = "/dev/cpu_dma_latency"


@dataclass
class RealtimeReport:
    """What :func:`apply_realtime` did (``applied``) and could not do (``failed``, with the reason)."""

    applied: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failed

    def __str__(self) -> str:
        s = "real-time: " + (", ".join(self.applied) if self.applied else "nothing applied")
        if self.failed:
            s += "; NOT applied: " + "; ".join(self.failed)
        return s

    def as_dict(self) -> dict[str, list[str]]:
        return {"applied": list(self.applied), "failed": list(self.failed)}


def apply_realtime(
    priority: int | None = 50,
    cpu: int | set[int] | None = -1,
    lock_memory: bool = True,
    blas_threads: int | None = 1,
    freeze_gc: bool = True,
    lock_on_fault: bool = False,
    cpu_latency_us: int | None = None,
) -> RealtimeReport:
    """Apply the steps above to the calling process. ``priority=None``, ``cpu=None`` etc. skip a step;
    ``cpu=-1`` means the last CPU this process may run on; a set of CPUs places it on those (a helper process
    beside the loop: the MPC solver); ``lock_on_fault`` locks only the pages the process touches (``MCL_ONFAULT``,
    Linux >= 4.4) instead of every mapped page: the solver process, whose pipe the OS closes only after unlocking
    its memory on death (measured: 47-58 ms with every mapped page, ~300 MB, locked; 9-11 ms on fault, 8 ms
    unlocked); ``cpu_latency_us`` (us, >= 0): hold that wake-up latency request (None: none)."""
    rep = RealtimeReport()
    if blas_threads is not None:
        for k in _BLAS_ENV:
            os.environ[k] = str(blas_threads)
        try:
            from threadpoolctl import threadpool_limits

            _keep.append(threadpool_limits(limits=blas_threads))
            rep.applied.append(f"BLAS threads={blas_threads}")
        except ImportError:
            rep.failed.append("threadpoolctl not installed (only the *_NUM_THREADS variables were set)")
    if cpu is not None:
        try:
            allowed = sorted(os.sched_getaffinity(0))
            target = set(cpu) if isinstance(cpu, set) else {allowed[-1] if cpu == -1 else cpu}
            os.sched_setaffinity(0, target)
            rep.applied.append(f"pinned to CPU {','.join(map(str, sorted(target)))}")
        except (OSError, ValueError, AttributeError) as exc:
            rep.failed.append(f"CPU pinning ({exc})")
    if priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            rep.applied.append(f"SCHED_FIFO priority {priority}")
        except (OSError, AttributeError) as exc:
            rep.failed.append(f"SCHED_FIFO ({exc}; running SCHED_OTHER)")
    if lock_memory:
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            flags = _MCL_CURRENT | _MCL_FUTURE | (_MCL_ONFAULT if lock_on_fault else 0)
            if libc.mlockall(flags) != 0:
                raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()))
            rep.applied.append("memory locked" + (" (pages as touched)" if lock_on_fault else ""))
        except (OSError, AttributeError) as exc:
            rep.failed.append(f"mlockall ({exc})")
    if cpu_latency_us is not None:
        try:
            fd = os.open(CPU_DMA_LATENCY, os.O_WRONLY | os.O_CLOEXEC)
            try:
                os.write(fd, struct.pack("i", cpu_latency_us))
            except OSError:
                os.close(fd)
                raise
            _keep.append(fd)  # never closed: the process's end drops the request
            rep.applied.append(f"CPU wake-up latency {cpu_latency_us} us requested")
        except OSError as exc:
            rep.failed.append(f"{CPU_DMA_LATENCY} ({exc})")
    if freeze_gc:
        gc.collect()
        gc.freeze()
        rep.applied.append("gc frozen")
    return rep


def drop_realtime() -> None:
    """Return the calling process to SCHED_OTHER (used after a benchmark or before heavy non-RT work)."""
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


@contextlib.contextmanager
def fifo_priority(priority: int = 50) -> Iterator[bool]:
    """``SCHED_FIFO`` at ``priority`` for the calling *thread* (Linux schedules threads; threads it starts inherit
    the policy) for the block, if the system permits; yields whether it was applied and restores the old policy."""
    try:
        old_policy, old_param = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError):
        applied = False
    else:
        applied = True
    try:
        yield applied
    finally:
        if applied:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, old_policy, old_param)


@dataclass
class RtSection:
    """What :func:`rt_section` applied: ``fifo`` (SCHED_FIFO at ``priority`` for the calling thread) and
    ``others``, the CPUs left for helper threads once the calling thread is pinned (empty if it is not)."""

    fifo: bool
    priority: int
    others: set[int]

    def beside(self, thread: Any) -> None:
        """:func:`place_beside` for a helper thread started in the section; what the system refuses is left."""
        with contextlib.suppress(OSError):
            place_beside(thread, self.priority if self.fifo else None, self.others)


def place_beside(thread: Any, loop_priority: int | None, cpus: set[int]) -> list[str]:
    """Place a helper thread that stands in for hardware (the emulated device) beside the loop: SCHED_FIFO just
    below ``loop_priority`` (None: leave its policy) and on ``cpus``, off the loop's CPU (preempted there by the
    loop while holding the GIL, it would block the loop). Returns what was applied; OSError if refused."""
    tid = getattr(thread, "native_id", None)
    if tid is None:
        raise OSError("no thread id")
    done = []
    if loop_priority is not None:
        prio = max(1, loop_priority - 1)
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
        done.append(f"emulator thread SCHED_FIFO priority {prio}")
    if cpus:
        os.sched_setaffinity(tid, cpus)
        done.append(f"emulator thread on CPU {','.join(map(str, sorted(cpus)))}")
    return done


@contextlib.contextmanager
def rt_section(priority: int = 50, switch_interval_s: float = 2e-4) -> Iterator[RtSection]:
    """A real-time section *inside* an ordinary process (the fault matrix's in-process rows, device tests): what
    the RT process does for its loop, scoped to the block and undone after -- :func:`fifo_priority` for the
    calling thread (and the threads it starts), pinned to the last allowed CPU, the cyclic collector off (after
    one collection; a full collection of a big test-process heap takes 0.1-0.5 s), and a short GIL switch
    interval so that a second Python thread hands the GIL over within ``switch_interval_s``. Put a helper
    thread started inside with :meth:`RtSection.beside`."""
    gc.collect()
    gc_was = gc.isenabled()
    gc.disable()
    old_si = sys.getswitchinterval()
    sys.setswitchinterval(switch_interval_s)
    allowed = os.sched_getaffinity(0)
    others: set[int] = set()
    if len(allowed) > 1:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, {max(allowed)})
            others = set(allowed) - {max(allowed)}
    try:
        with fifo_priority(priority) as applied:
            yield RtSection(applied, priority, others)
    finally:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, allowed)
        sys.setswitchinterval(old_si)
        if gc_was:
            gc.enable()


@contextlib.contextmanager
def gc_pause() -> Iterator[None]:
    """Disable the cyclic collector for the block (a condition), then collect and re-freeze between conditions."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()
        gc.collect()
        gc.freeze()
